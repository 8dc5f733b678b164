"""User-facing entry points: :func:`simulate` (one run) and :func:`simulate_batch`.

Both validate the scenario and the batch before anything is traced, then call the one
compiled :func:`~auvjax.engine.run_batch`. A second call with the same static structure
and shapes reuses the compiled computation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import registry
from .comm_scenario import FIELDS as COMM_FIELDS
from .comm_scenario import channel_options, max_delay_steps, uses_comm, value_problems
from .core import METRICS, RunConfig, n_steps_for
from .disturbance import run_key
from .engine import run_batch
from .experiment import SEED_MAX
from .graph import EdgeLists, edge_capacity, edge_lists, unreachable_followers
from .laws import make_law
from .params import Params, batch_params, params_from_scenario
from .scenario import ScenarioError, check_horizon, load_scenario, validate
from .sharding import shard_batch
from .thrusters import FIELDS as THRUSTER_FIELDS
from .thrusters import actuator_options as thruster_options
from .thrusters import uses_thrusters
from .thrusters import value_problems as thruster_value_problems
from .transient import from_scenario as windows_from_scenario
from .transient import uses_windows


@dataclasses.dataclass
class Result:
    """Outputs of a batch of runs (NumPy arrays with a leading batch axis).

    Attributes:
      metrics: metric name -> ``(B,)`` or ``(B, ...)`` array (docs/model.md §11).
      records: saved samples name -> ``(B, T, ...)`` (``t`` is ``(T,)``), or ``None``.
      config: the static :class:`~auvjax.core.RunConfig` of the runs.
    """

    metrics: dict[str, np.ndarray]
    records: dict[str, np.ndarray] | None
    config: RunConfig

    def run(self, i: int) -> Result:
        """Run ``i`` alone, batch axis dropped."""
        recs = None
        if self.records is not None:
            recs = {k: (v if k == "t" else v[i]) for k, v in self.records.items()}
        return Result({k: v[i] for k, v in self.metrics.items()}, recs, self.config)


def enable_x64(on: bool = True) -> None:
    """Switch JAX to float64 (global; do it before building arrays)."""
    jax.config.update("jax_enable_x64", on)


def _dtype(x64: bool) -> Any:
    if x64:
        if not jax.config.jax_enable_x64:
            enable_x64()
        return jnp.float64
    return jnp.float32


def make_config(
    scenario: Mapping[str, Any],
    *,
    law: str = "pndsc",
    feedback: str = "state",
    duration: float | None = None,
    dt: float | None = None,
    save_every: int = 0,
    integrator: str = "rk4",
    disturbance: bool = True,
    buffer_capacity: int | None = None,
    law_options: Mapping[str, Any] | None = None,
    actuator: str | None = None,
    actuator_options: Mapping[str, Any] | None = None,
    channel: str | None = None,
    channel_options: Mapping[str, Any] | None = None,
    min_period: int | None = None,
    edges: int = 0,
) -> RunConfig:
    """The static :class:`RunConfig` for a scenario (``duration``/``dt`` default to its ``time``;
    ``actuator`` and ``channel`` registered components, :mod:`auvjax.actuator`,
    :mod:`auvjax.channel`). The actuator defaults to the scenario's: docs/model.md §16's thruster
    limits (:class:`~auvjax.thrusters.Thrusters`) with an ``actuators`` table or
    ``gains.anti_windup``, the ideal one otherwise. The channel defaults to the scenario's: docs/model.md §15's
    (:class:`~auvjax.comm.CommChannel`) when it has a ``comm`` or ``switching`` table, the
    perfect one otherwise; ``min_period`` is the least ``comm.period_steps`` of a batch that
    varies it (it sizes the channel's buffer). ``edges``: :attr:`RunConfig.edges` (dense
    neighbour sums at 0; :func:`simulate_batch` chooses by :func:`auvjax.graph.edge_capacity`)."""
    time = scenario["time"]
    dt = float(time["dt"] if dt is None else dt)
    duration = float(time["duration"] if duration is None else duration)
    if not dt > 0 or not duration > 0:
        raise ScenarioError(f"dt and duration must be > 0 (got dt={dt}, duration={duration})")
    capacity = int(buffer_capacity or scenario["gains"]["td_steps"])
    law_obj = make_law(law, feedback, buffer_capacity=capacity, **dict(law_options or {}))
    return RunConfig(
        law=law_obj,
        n_steps=n_steps_for(duration, dt),
        dt=dt,
        save_every=save_every,
        integrator=integrator,
        disturbance=disturbance,
        tail_window=float(time.get("tail_window", 20.0)),
        actuator=registry.component("actuator", actuator, **dict(actuator_options or {}))
        if actuator is not None
        else _scenario_actuator(scenario),
        channel=registry.component("channel", channel, **dict(channel_options or {}))
        if channel is not None
        else _scenario_channel(scenario, min_period),
        edges=edges,
    )


def _scenario_actuator(scenario: Mapping[str, Any]) -> Any:
    if not uses_thrusters(scenario):
        return registry.component("actuator", "ideal")
    return registry.component("actuator", "thrusters", **thruster_options(scenario))


def channel_is_perfect(scenario: Mapping[str, Any], config: Mapping[str, Any]) -> bool:
    """Whether :func:`make_config` with ``config`` gives the perfect channel (the one whose
    neighbour sums may use in-edge lists)."""
    name = config.get("channel")
    return name == "perfect" if name is not None else not uses_comm(scenario)


def edge_choice(scenario: Mapping[str, Any], graphs: list, config: Mapping[str, Any]) -> int:
    """The in-edge capacity :func:`simulate_batch` sums with (``RunConfig.edges``) for a
    scenario and the batch's other ``graphs`` (``(N, N)`` or ``(B, N, N)``): 0 (dense) but with
    the perfect channel, where :func:`auvjax.graph.edge_capacity` chooses."""
    if not channel_is_perfect(scenario, config):
        return 0
    return edge_capacity([scenario["adjacency"], *graphs], int(scenario["n_followers"]))


def _scenario_channel(scenario: Mapping[str, Any], min_period: int | None) -> Any:
    if not uses_comm(scenario):
        return registry.component("channel", "perfect")
    return registry.component("channel", "comm", **channel_options(scenario, min_period))


def inert_field(data: Mapping[str, Any], name: str) -> str | None:
    """Why varying the field ``name`` would change nothing in runs of scenario ``data`` (its part of
    the model is switched off), naming the table that switches it on; ``None`` when it acts."""
    comm = data.get("comm") if isinstance(data.get("comm"), Mapping) else {}
    loss = comm.get("loss") if isinstance(comm.get("loss"), Mapping) else {}
    gains = data.get("gains") if isinstance(data.get("gains"), Mapping) else {}
    model = loss.get("model", "none")
    if name == "comm.loss.p" and model != "bernoulli":
        return (
            f"comm.loss.p is the Bernoulli loss probability, and the scenario's loss model is {model!r}: "
            'give it one, e.g. set = [\'comm.loss={"model": "bernoulli", "p": 0.1}\']'
        )
    if name.startswith("comm.loss.") and name != "comm.loss.p" and model != "gilbert_elliott":
        return (
            f"{name} is a parameter of the Gilbert-Elliott loss chain, and the scenario's loss model is {model!r}: "
            'give it one, e.g. set = [\'comm.loss={"model": "gilbert_elliott", "p_gb": 0.05, "p_bg": 0.5, '
            '"loss_good": 0.0, "loss_bad": 1.0}\']'
        )
    if name.startswith("comm.trigger.") and not comm.get("trigger"):
        return (
            f"{name} is a parameter of the event trigger, which is off: give the scenario a comm.trigger table, "
            "e.g. set = ['comm.trigger={\"c0\": 0.03}']"
        )
    if name.startswith("comm.acoustic.") and not comm.get("acoustic"):
        return (
            f"{name} is a parameter of the acoustic delays, which are off: give the scenario a comm.acoustic table, "
            "e.g. set = ['comm.acoustic={\"sound_speed\": 1500}', 'comm.max_delay_steps=1000']"
        )
    if name == "switching.dwell_s" and "switching" not in data:
        return (
            "switching.dwell_s is the dwell time of switching topologies, which are off: give the scenario a "
            "switching table (modes, dwell_s, kind)"
        )
    if name.startswith("gains.anti_windup.") and not isinstance(gains.get("anti_windup"), Mapping):
        return (
            f"{name} is a gain of the thrusters' anti-windup, which is off: give the scenario one, "
            "e.g. set = ['gains.anti_windup={\"K_zeta\": 2.0}']"
        )
    return None


_POSITIVE = ("k1", "k2", "xi_gain", "Gamma", "gamma_filter", "K1_observer", "K2_observer", "model.mass", "dist_rate")


def validate_batch(overrides: Mapping[str, Any], n_followers: int, capacity: int, max_delay: int = 0) -> None:
    """Check batched values with the rules of :func:`~auvjax.scenario.validate`; one error lists all
    (``max_delay``: the scenario's ``comm.max_delay_steps``, the bound of ``comm.delay_steps``)."""
    from .registry import param_fields

    positive = _POSITIVE + tuple(name for name, f in param_fields().items() if f.positive)
    problems = []
    for name, value in overrides.items():
        arr = np.asarray(value)
        if not np.all(np.isfinite(arr)):
            problems.append(f"{name}: values must be finite")
        elif name in positive and np.any(arr <= 0):
            problems.append(
                f"{name}: values must be > 0 (runs {np.nonzero((arr <= 0).reshape(len(arr), -1).any(1))[0].tolist()[:10]})"
            )
    if "kappa" in overrides:
        k = np.asarray(overrides["kappa"])
        if np.any((k < 0) | (k >= 1)):
            problems.append("kappa: values must lie in [0, 1)")
    if "td_steps" in overrides:
        td = np.asarray(overrides["td_steps"])
        if np.any(td < 1) or np.any(td != np.round(td)) or np.any(td > capacity):
            problems.append(f"td_steps: values must be integers in [1, {capacity}] (buffer_capacity)")
    for name in set(overrides) & set(COMM_FIELDS):
        problems += value_problems(name, overrides[name], max_delay)
    for name in set(overrides) & set(THRUSTER_FIELDS):
        problems += thruster_value_problems(name, overrides[name])
    if "adjacency" in overrides:
        adj = np.asarray(overrides["adjacency"], float)
        for b in range(adj.shape[0]):
            a = adj[b]
            if np.any(a < 0) or np.any(np.diag(a) != 0) or np.any(a[n_followers:] != 0):
                problems.append(f"adjacency of run {b}: negative entry, self-loop or non-zero leader row")
                break
            lost = unreachable_followers(a, n_followers)
            if lost or np.any(a[:n_followers].sum(1) <= 0):
                names = ", ".join(f"F{i + 1}" for i in lost) or "a follower with no neighbour"
                problems.append(f"adjacency of run {b}: Assumption 1 violated ({names})")
                break
    if problems:
        raise ScenarioError("invalid batch: " + "; ".join(problems))


def simulate_batch(
    scenario: Mapping[str, Any] | str = "paper",
    batch: Mapping[str, Any] | None = None,
    *,
    seeds: Any = None,
    keys: Any = None,
    seed: int = 0,
    x64: bool = False,
    reducers: tuple = (),
    **config: Any,
) -> Result:
    """Run a batch in one compiled call.

    Args:
      scenario: a scenario dict or ``"paper"``/a JSON path.
      batch: field name (see :data:`auvjax.params.SWEEPABLE`) -> array with a leading
        batch axis; fields not named keep the scenario's value. ``adjacency`` may also be
        :class:`~auvjax.graph.EdgeLists` (:func:`auvjax.graph.edge_lists` of adjacency
        matrices already checked, as a sweep's topology axis passes large sparse fleets'
        graphs; leading batch axis), with the perfect channel.
      seeds: ``(B,)`` integer disturbance seeds: run ``i`` uses ``run_key(0, seeds[i])``, the key
        of replicate ``seeds[i]`` of a sweep with seed 0 and of tune's seed ``seeds[i]``;
        or ``keys``: ``(B, 2)`` PRNG keys. Default: run ``i`` of the batch uses
        ``run_key(seed, i)`` (docs/model.md §4: from the sweep seed and the run's index).
      seed: the sweep seed used when neither ``seeds`` nor ``keys`` is given.
      x64: float64 instead of float32.
      reducers: extra reducers (:class:`auvjax.core.Reducer`) run beside the metrics in the
        same loop; their outputs join ``Result.metrics`` (e.g. the study's
        :class:`~auvjax.study.supremum.Suprema`).
      **config: passed to :func:`make_config` (``law``, ``feedback``, ``duration``, ``dt``,
        ``save_every``, ``integrator``, ``disturbance``, ``buffer_capacity``, ``law_options``).
    """
    data = load_scenario(scenario) if isinstance(scenario, str) else scenario
    validate(data)
    _check_arguments(data, config, seed=seed, seeds=seeds, keys=keys)
    batch = dict(batch or {})
    if "td_steps" in batch and config.get("buffer_capacity") is None:
        config["buffer_capacity"] = int(np.max(batch["td_steps"]))
    if "td_steps" in batch and (len(batch) > 1 or seeds is not None or keys is not None):
        td = np.asarray(batch["td_steps"])
        if td.size and np.all(td == td.flat[0]) and td.flat[0] == np.round(td.flat[0]) and td.flat[0] >= 1:
            # One delay for the whole batch: shared, so the ring buffer is read at one slot
            # (not selected per run); the same results.
            data = {**data, "gains": {**data["gains"], "td_steps": int(td.flat[0])}}
            del batch["td_steps"]
    m = int(data["n_followers"])
    if set(batch) & set(COMM_FIELDS) and not uses_comm(data):
        raise ScenarioError(
            f"batch over {sorted(set(batch) & set(COMM_FIELDS))} needs the channel of docs/model.md §15: give the scenario a "
            "comm table (e.g. --set comm.max_delay_steps=500)"
        )
    if set(batch) & set(THRUSTER_FIELDS) and not uses_thrusters(data):
        raise ScenarioError(
            f"batch over {sorted(set(batch) & set(THRUSTER_FIELDS))} needs the thruster limits of docs/model.md §16: give the "
            "scenario an actuators table (e.g. --set actuators.tau_max=500)"
        )
    inert = [why for name in batch if (why := inert_field(data, name))]
    if inert:
        raise ScenarioError(f"batch over a field that changes nothing: {inert[0]}")
    if "comm.period_steps" in batch and config.get("min_period") is None:
        config["min_period"] = max(1, int(np.min(batch["comm.period_steps"])))
    lists = batch.pop("adjacency") if isinstance(batch.get("adjacency"), EdgeLists) else None
    if lists is not None:  # the graphs already as edge lists (a sweep's topology axis)
        k = int(lists.ff_index.shape[-1])
        if not channel_is_perfect(data, config) or config.setdefault("edges", k) != k:
            raise ScenarioError(f"adjacency given as edge lists of {k} edges needs the perfect channel and edges={k}")
    if "edges" not in config:
        config["edges"] = edge_choice(data, [batch["adjacency"]] if "adjacency" in batch else [], config)
    cfg = make_config(data, **config)
    validate_batch(batch, m, cfg.law.buffer_capacity, max_delay_steps(data) if uses_comm(data) else 0)
    if hasattr(cfg.law, "check"):  # the law's own conditions on the scenario and the batch (docs/model.md §17)
        try:
            cfg.law.check(data, batch, cfg.dt)
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
    if int(data["gains"]["td_steps"]) > cfg.law.buffer_capacity and "td_steps" not in batch:
        raise ScenarioError(f"gains.td_steps exceeds buffer_capacity {cfg.law.buffer_capacity}")
    dtype = _dtype(x64)
    base = params_from_scenario(data, dtype)
    if cfg.edges and channel_is_perfect(data, config):  # the graph as edge lists, O(M K) per run (auvjax.graph)
        if "adjacency" in batch:
            batch["adjacency"] = edge_lists(batch["adjacency"], m, cfg.edges, dtype)
        elif lists is None:
            base = base._replace(adjacency=edge_lists(data["adjacency"], m, cfg.edges, dtype))
    if lists is not None:
        batch["adjacency"] = lists
    params, in_axes, size = batch_params(base, batch)
    if keys is None:
        if seeds is None:
            index = jnp.arange(size, dtype=jnp.uint32)
            keys = jax.vmap(run_key, in_axes=(None, 0))(jnp.uint32(seed), index)
        else:
            seeds = np.asarray(seeds)
            if seeds.shape != (size,) and size == 1 and seeds.ndim == 1:
                size = seeds.shape[0]
            if seeds.shape != (size,):
                raise ScenarioError(f"seeds has shape {seeds.shape}; expected ({size},)")
            keys = jax.vmap(run_key)(jnp.zeros(size, jnp.uint32), jnp.asarray(seeds, jnp.uint32))  # run_key(0, s)
    else:
        keys = jnp.asarray(keys)
        if batch and keys.shape[0] != size:
            raise ScenarioError(f"keys has {keys.shape[0]} rows; the batch has {size} runs")
    params, keys = shard_batch(params, in_axes, keys)
    if uses_windows(data):  # the time-resolved transient metrics of auvjax.transient
        reducers = (*reducers, windows_from_scenario(data))
    metrics, records = run_batch(cfg, params, in_axes, keys, reducers=METRICS + tuple(reducers))
    metrics = {k: np.asarray(v) for k, v in metrics.items()}
    if records is not None:
        records = {k: np.asarray(v) for k, v in records.items()}
        records["t"] = records["t"][0]
    return Result(metrics, records, cfg)


def simulate(scenario: Mapping[str, Any] | str = "paper", *, seed: int = 0, x64: bool = False, **config: Any) -> Result:
    """One run (a batch of one, batch axis dropped); see :func:`simulate_batch`. Disturbance seed
    ``seed`` is the key ``run_key(0, seed)``: replicate ``seed`` of a sweep with seed 0, tune's seed ``seed``."""
    _check_seeds(seed, "seed")
    return simulate_batch(scenario, None, seeds=np.array([seed]), x64=x64, **config).run(0)


def _check_seeds(values: Any, name: str) -> None:
    """Refuse seeds that are not integers in ``0..SEED_MAX`` (ValueError naming ``name``)."""
    arr = np.asarray(values)
    if arr.dtype == object:
        ok = all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in arr.ravel().tolist())
    else:
        ok = arr.dtype.kind in "iu"
    if not ok:
        raise ValueError(f"{name} must be integers in 0..{SEED_MAX} (got dtype {arr.dtype})")
    ints = [int(v) for v in arr.ravel().tolist()]
    bad = [v for v in ints if not 0 <= v <= SEED_MAX]
    if bad:
        raise ValueError(f"{name} must lie in 0..{SEED_MAX} (got {bad[0]}): seeds are 32-bit and wrap modulo 2**32")


def _check_arguments(data: Mapping[str, Any], config: Mapping[str, Any], *, seed: Any, seeds: Any, keys: Any) -> None:
    """Argument checks of :func:`simulate_batch` (seeds, horizon) before anything is traced."""
    if keys is None:
        _check_seeds(seed, "seed") if seeds is None else _check_seeds(seeds, "seeds")
    duration, dt = config.get("duration"), config.get("dt")
    check_horizon(
        data["time"]["duration"] if duration is None else duration,
        data["time"]["dt"] if dt is None else dt,
        "time.duration" if duration is None else "duration",
        "time.dt" if dt is None else "dt",
    )


__all__ = ["Params", "Result", "enable_x64", "make_config", "simulate", "simulate_batch", "validate_batch"]
