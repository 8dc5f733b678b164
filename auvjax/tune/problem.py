"""From a checked :class:`~auvjax.tune.config.TuneConfig` to the arrays and static structure
of a tuning problem: scenario, run config, one run's params, the training batch.

The training batch is every training seed x every topology x every combination of the
``perturb`` factors (in that order, seed major). Seed ``s`` means the disturbance key
``run_key(0, s)``: replicate ``s`` of a sweep with sweep seed 0 and ``common_disturbance``
(:mod:`auvjax.sweep`), which is how the validation runs the held-out seeds, so training and
held-out realisations are distinct exactly when the seed lists are disjoint.

With ``[train] minibatch = K`` the batch holds ``K`` seeds drawn from the pool for each
iteration (:meth:`Problem.keys_at`); its shape, and so the compiled gradient, stays the same.

A ``dt`` key of ``perturb`` (factors of the training step) is one more factor of the
combinations, in the same layout, but no traced multiplier: the runs of each factor are a
sub-batch with their own run config (:func:`dt_config`, :class:`~auvjax.tune.objective.DtSplit`,
``Problem.dt_split``), the horizon in seconds the same.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..core import RunConfig, n_steps_for
from ..disturbance import run_key
from ..params import Params, params_from_scenario
from ..scenario import apply_overrides, load_scenario, validate
from ..simulation import enable_x64, make_config, validate_batch
from ..thrusters import Thrusters
from .config import DT_KEY, ConfigError, TuneConfig
from .cost import CostSpec
from .diffrollout import default_chunk
from .gains import ANTI_WINDUP, initial_theta
from .objective import DtSplit
from .smooth import smoothed


@dataclasses.dataclass(frozen=True)
class Problem:
    """Everything a tuning run needs besides the optimiser.

    Attributes:
      data: the scenario (overrides applied, validated).
      cfg: static run config of the training runs; spec: the cost's static structure.
      chunk: checkpoint chunk length, or ``None`` for the plain scan.
      params: one run's :class:`~auvjax.params.Params` (the scenario's gains).
      keys: ``(B, 2)`` training keys; adjacency: ``(B, N, N)``; seeds: ``(B,)`` their seeds;
      multipliers: gain -> ``(B,)`` perturbation factors (``train.perturb``).
      theta0: unconstrained initial (scenario) gains, host arrays.
      pool: the training pool's seeds; minibatch: seeds per iteration (0: the whole pool,
      always the same batch); draw_seed: the draws' seed.
      objective: the static reduction of the per-run costs (:func:`auvjax.tune.cost.reduce_costs`).
      n_groups: runs per seed (topologies x perturbations) of the batch layout.
      dt_split: the sub-batches of a ``dt`` perturbation (``None``: every run has step ``cfg.dt``).
    """

    data: dict[str, Any]
    cfg: RunConfig
    spec: CostSpec
    chunk: int | None
    params: Params
    keys: Array
    adjacency: Array
    seeds: np.ndarray
    multipliers: dict[str, Array]
    theta0: dict[str, np.ndarray]
    pool: np.ndarray | None = None
    minibatch: int = 0
    draw_seed: int = 0
    objective: tuple = ("mean",)
    n_groups: int = 1
    dt_split: DtSplit | None = None

    @property
    def batch_size(self) -> int:
        return int(self.keys.shape[0])

    def seeds_at(self, iteration: int) -> np.ndarray:
        """The seeds of each run of iteration ``iteration``'s batch, ``(B,)`` (seed major)."""
        if not self.minibatch:
            return self.seeds
        return np.repeat(draw_seeds(self.pool, self.minibatch, self.draw_seed, iteration), self.n_groups)

    def keys_at(self, iteration: int) -> Array:
        """The disturbance keys of iteration ``iteration``'s batch (the fixed batch without a minibatch)."""
        return self.keys if not self.minibatch else seed_keys(self.seeds_at(iteration))


def draw_seeds(pool: np.ndarray, k: int, draw_seed: int, iteration: int) -> np.ndarray:
    """``k`` distinct seeds of ``pool`` for ``iteration``: ``default_rng([draw_seed, iteration])``, sorted."""
    rng = np.random.default_rng([draw_seed, iteration])
    return np.sort(np.asarray(pool)[rng.choice(len(pool), size=k, replace=False)])


def seed_keys(seeds: np.ndarray) -> Array:
    """``run_key(0, seed)`` per seed, ``(B, 2)`` (the sweep engine's common-disturbance keys)."""
    seeds = jnp.asarray(np.asarray(seeds), jnp.uint32)
    return jax.vmap(run_key)(jnp.zeros_like(seeds), seeds)


def perturbation_grid(perturb: dict[str, list[float]]) -> list[dict[str, float]]:
    """Every combination of the ``perturb`` factors (C order; ``[{}]`` when there are none)."""
    names = list(perturb)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*(perturb[n] for n in names))]


def scenario_of(config: TuneConfig) -> dict[str, Any]:
    """The scenario named by the config with its ``set`` overrides applied, validated."""
    top = config[""]
    data = apply_overrides(load_scenario(top["scenario"]), top["set"])
    validate(data)
    return data


def anti_windup_on(data: dict[str, Any]) -> bool:
    """Whether the scenario's thruster limits run the anti-windup (``gains.anti_windup``, ``on`` 1)."""
    aw = data["gains"].get("anti_windup")
    return isinstance(aw, dict) and float(aw.get("on", 1)) == 1.0


def dt_config(cfg: RunConfig, factor: float) -> RunConfig:
    """``cfg`` with step ``factor * cfg.dt`` over the same horizon in seconds (steps as
    :func:`auvjax.core.n_steps_for` rounds them; the config refuses a factor that is not whole steps)."""
    if factor == 1.0:
        return cfg
    dt = factor * cfg.dt
    return dataclasses.replace(cfg, dt=dt, n_steps=n_steps_for(cfg.n_steps * cfg.dt, dt))


def run_config(config: TuneConfig, data: dict[str, Any], duration: float | None) -> RunConfig:
    """Static config of runs lasting ``duration`` (default the scenario's), tail = the cost's."""
    top = config[""]
    cfg = make_config(
        data,
        law=top["law"],
        feedback=top["feedback"],
        duration=duration,
        dt=config["train"]["dt"],
        integrator=top["integrator"],
    )
    return dataclasses.replace(cfg, tail_window=float(config["cost"]["tail_window"]))


def make_problem(config: TuneConfig) -> Problem:
    """Build the :class:`Problem`; raises :class:`ConfigError` or ``ScenarioError``.

    With ``[train] smooth_limits`` the training runs' actuator is the smooth surrogate of the
    thruster limits (:mod:`auvjax.tune.smooth`); :func:`run_config` (validation) keeps the exact one.
    """
    data = scenario_of(config)
    train, cost = config["train"], config["cost"]
    cfg = run_config(config, data, train["duration"])
    if train["smooth_limits"]:
        if not isinstance(cfg.actuator, Thrusters):
            raise ConfigError(
                "[train] smooth_limits smooths the thruster limits (docs/model.md §16), and the scenario has none: "
                'use a scenario with an actuators table (scenario = "thrust_limited") or drop the key'
            )
        cfg = dataclasses.replace(cfg, actuator=smoothed(cfg.actuator))
    duration = cfg.n_steps * cfg.dt
    val_duration = config["validation"]["duration"] or float(data["time"]["duration"])
    for name, d in (("[train] duration", duration), ("[validation] duration", val_duration)):
        if cost["tail_window"] > d:
            raise ConfigError(f"[cost] tail_window ({cost['tail_window']} s) is longer than {name} ({d:g} s)")
    spec = CostSpec(tail_window=float(cost["tail_window"]), transient_power=float(cost["transient_power"]))
    chunk = {0: default_chunk(cfg.n_steps), -1: None}.get(train["chunk"], train["chunk"])
    if config[""]["x64"] and not jax.config.jax_enable_x64:
        enable_x64()
    dtype = jnp.float64 if config[""]["x64"] else jnp.float32
    params = params_from_scenario(data, dtype)
    m = int(data["n_followers"])
    n = params.adjacency.shape[0]
    if train["topologies"] is None:
        topologies = np.asarray(data["adjacency"], float)[None]
    else:
        topologies = np.asarray(train["topologies"], float)
        if topologies.shape[1:] != (n, n):
            raise ConfigError(
                f"[train] topologies are {topologies.shape[1]}x{topologies.shape[2]}; the scenario has {n} nodes"
            )
        validate_batch({"adjacency": topologies}, m, cfg.law.buffer_capacity)
    pool = np.asarray(config.pool_seeds(), np.int64)
    minibatch = int(train["minibatch"])
    seeds = draw_seeds(pool, minibatch, int(train["draw_seed"]), 0) if minibatch else pool
    model_names = [n for n in train["perturb"] if n.startswith("model.")]
    bad = [n for n in model_names if n[len("model.") :] not in params.model._fields]
    if bad:
        raise ConfigError(
            f"[train] perturb: {bad} are not coefficients of the vehicle model; use model.<field> with a field of "
            f"{list(params.model._fields)}"
        )
    combos = perturbation_grid(train["perturb"])
    runs = list(itertools.product(range(len(seeds)), range(len(topologies)), range(len(combos))))
    seeds_b = np.array([seeds[i] for i, _, _ in runs])
    adjacency = jnp.asarray(np.stack([topologies[j] for _, j, _ in runs]), dtype)
    multipliers = {n: jnp.asarray([combos[c][n] for _, _, c in runs], dtype) for n in train["perturb"] if n != DT_KEY}
    dt_split = None
    if DT_KEY in train["perturb"]:  # the step: one sub-batch per factor (a static, no multiplier)
        factors = tuple(float(f) for f in train["perturb"][DT_KEY])
        group = [factors.index(combos[c][DT_KEY]) for _, _, c in runs[: len(topologies) * len(combos)]]
        dt_split = DtSplit(factors, tuple(dt_config(cfg, f) for f in factors), tuple(group))
    aw = [n for n in config["gains"]["tune"] if n in ANTI_WINDUP]
    if aw and not anti_windup_on(data):
        raise ConfigError(
            f"[gains] {aw} act only with anti-windup on (docs/model.md §16): the scenario needs gains.anti_windup with on = 1, "
            """e.g. set = ['gains.anti_windup={"K_zeta": 2, "on": 1}']"""
        )
    try:
        theta0 = initial_theta(params, config["gains"]["tune"], config["gains"]["share"])
    except ValueError as exc:
        raise ConfigError(f"[gains] {exc}") from None
    objective = {
        "mean": ("mean",),
        "cvar": ("cvar", float(train["alpha"])),
        "worst": ("worst", len(combos)),
    }[train["objective"]]
    return Problem(
        data,
        cfg,
        spec,
        chunk,
        params,
        seed_keys(seeds_b),
        adjacency,
        seeds_b,
        multipliers,
        theta0,
        pool,
        minibatch,
        int(train["draw_seed"]),
        objective,
        len(topologies) * len(combos),
        dt_split,
    )


def monitor_batch(problem: Problem, seeds: list[int]) -> tuple[Array, Array, dict[str, Array]]:
    """Keys, adjacency and multipliers of the monitor seeds (``[stop] seeds``) in the training layout."""
    per_seed = problem.n_groups  # seed major: the first seed's runs are the first n_groups
    s = np.asarray(seeds, np.int64)
    keys = seed_keys(np.repeat(s, per_seed))
    adjacency = jnp.tile(problem.adjacency[:per_seed], (len(s), 1, 1))
    multipliers = {n: jnp.tile(m[:per_seed], len(s)) for n, m in problem.multipliers.items()}
    return keys, adjacency, multipliers
