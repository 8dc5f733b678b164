"""The closed-loop run: one sampled-data step and the one loop over it (docs/model.md §10).

Contract::

    init_state(cfg, params, key) -> SimState
    step(cfg, params, graph, state) -> (state, StepOut)     # one sampled-data step
    rollout(cfg, params, key, reducers=..., hold=False, checkpoint=None)
        -> (outputs, records | None)                        # a whole run, the one loop over step

A *reducer* folds every step into a running accumulator and reports named outputs at the
end (init / update / finalize, :class:`Reducer`): the docs/model.md §11 metrics
(:class:`MetricsReducer`, the default), the gain tuner's cost sums and the ultimate-bound
study's suprema are reducers over this same loop, which :mod:`auvjax.engine` runs on
batch-minor arrays for a whole batch. ``hold=True`` stops a run where it diverges (its state
and accumulators keep their last good values, so gradients stay finite: the tuner's
double-``where``); ``checkpoint=C`` nests the scan in ``jax.checkpoint``-ed blocks of ``C``
steps (reverse-mode memory ``O(T / C + C)``; on CPU chunks of :data:`REMAT_WIDTH` runs or
more, each step is also rematerialised in the backward pass).

``cfg`` (:class:`RunConfig`) is static Python structure: the law, step count, dt, save
stride, integrator. ``params`` (:class:`~auvjax.params.Params`) is traced, so a sweep is
``vmap`` over its leaves. Saving is strided with a nested scan: only the record at the
start of every ``save_every``-th step is kept; metrics are running reductions, so no full
trajectory is ever held in memory. The same code runs per run and on batch-minor arrays
(trailing batch axes, :mod:`auvjax.layout`).
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
from functools import partial
from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.ad_checkpoint import checkpoint_name

from .actuator import IdealActuator
from .channel import Messages, PerfectChannel, StateMessage, neighbour_sums
from .disturbance import disturbance_step
from .graph import EdgeLists, Graph, make_graph
from .initial import InitialParams
from .initial import draw as draw_initial
from .laws import Law
from .laws.base import nn_outputs
from .layout import mix, on_cpu, reduce_leading
from .leaders import leader_states_batched
from .metrics import MetricsState, Sample, Windows, finalize_metrics, init_metrics, sample_diverged, update_metrics
from .params import Params
from .vehicle import lumped_dynamics, plant_step

#: Transient window of ``nn_err_transient_max`` in seconds (docs/model.md §11).
TRANSIENT_WINDOW = 5.0


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """Static structure of a run (hashable; changing it recompiles).

    Attributes:
      law: the containment law (:mod:`auvjax.laws`).
      n_steps: number of steps ``N``; the run covers ``[0, N dt]``.
      dt: step in seconds.
      save_every: keep the record of every K-th step (0 keeps nothing).
      integrator: ``"rk4"`` (default) or ``"euler"`` for the plant.
      disturbance: whether the Gauss-Markov disturbance is on.
      tail_window: tail length in seconds for the ``*_tail_*`` metrics.
      settle_eps: threshold of ``settle_time`` in metres.
      actuator: what the thrusters deliver of the law's command (:mod:`auvjax.actuator`).
      channel: what each follower receives of its neighbours' states (:mod:`auvjax.channel`).
      edges: ``0``: the neighbour sums are dense products; ``K > 0``: sums over each
        follower's at most ``K`` in-edges from followers (:func:`auvjax.graph.make_graph`;
        :func:`auvjax.graph.edge_capacity` chooses).
    """

    law: Law
    n_steps: int
    dt: float
    save_every: int = 0
    integrator: str = "rk4"
    disturbance: bool = True
    tail_window: float = 20.0
    settle_eps: float = 0.1
    actuator: Any = dataclasses.field(default_factory=IdealActuator)
    channel: Any = dataclasses.field(default_factory=PerfectChannel)
    edges: int = 0

    def __post_init__(self) -> None:
        if self.n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {self.n_steps}")
        if self.save_every < 0:
            raise ValueError(f"save_every must be >= 0, got {self.save_every}")
        if self.integrator not in ("rk4", "euler"):
            raise ValueError(f"integrator must be 'rk4' or 'euler', got {self.integrator!r}")
        if self.edges < 0:
            raise ValueError(f"edges must be >= 0, got {self.edges}")

    @property
    def windows(self) -> Windows:
        duration = self.n_steps * self.dt
        tail_start = max(0, math.ceil((duration - self.tail_window) / self.dt - 1e-9))
        transient_end = math.floor(TRANSIENT_WINDOW / self.dt + 1e-9)
        return Windows(tail_start, transient_end, self.n_steps, self.dt, self.settle_eps)

    @property
    def n_saved(self) -> int:
        return self.n_steps // self.save_every if self.save_every else 0


def n_steps_for(duration: float, dt: float) -> int:
    """Steps covering ``duration`` with step ``dt`` (rounded to the nearest integer)."""
    return max(1, round(duration / dt))


class SimState(NamedTuple):
    """Everything that changes over a run: step index, plant, law state, disturbance, key.

    Per run (``rollout``) the arrays have their per-run shapes (``eta`` ``(M, 3)``, ``key``
    ``(2,)``); inside ``run_batch`` the same fields carry a trailing batch axis
    (:mod:`auvjax.layout`). ``k`` is always a shared scalar: the runs of a batch step in lockstep.
    """

    k: Array
    eta: Array
    nu: Array
    ctrl: Any
    tau_w: Array
    key: Array
    actuator: Any
    channel: Any


class StepOut(NamedTuple):
    """What one step reports at ``t_k``: the metrics' :class:`~auvjax.metrics.Sample`, the record
    and the law's diagnostics (``{}`` when it declares none)."""

    sample: Sample
    record: dict[str, Array]
    diagnostics: dict[str, Array]


class StepData(NamedTuple):
    """What a reducer's ``update`` sees of step ``k``.

    Attributes:
      k: the shared step index; prev, new: the state at ``t_k`` and ``t_{k+1}``;
      sample, record, diagnostics: values at ``t_k`` (:class:`StepOut`); dead: with ``hold``,
        the runs stopped at or before this step (their update is discarded), else ``None``.
    """

    k: Array
    prev: SimState
    new: SimState
    sample: Sample
    record: dict[str, Array]
    diagnostics: dict[str, Array]
    dead: Array | None


class Reducer(Protocol):
    """A running reduction over the steps of a run (frozen, hashable: it is static)::

        init(cfg, params, state) -> acc           # at t = 0, per run (trailing batch axes allowed)
        update(cfg, params, acc, data: StepData) -> acc
        finalize(cfg, params, acc, dead) -> dict[str, Array]   # named per-run outputs

    ``dead`` is the ``hold`` flag at the end (``None`` without ``hold``).
    """

    def init(self, cfg: RunConfig, params: Params, state: SimState) -> Any: ...

    def update(self, cfg: RunConfig, params: Params, acc: Any, data: StepData) -> Any: ...

    def finalize(self, cfg: RunConfig, params: Params, acc: Any, dead: Array | None) -> dict[str, Array]: ...


@dataclasses.dataclass(frozen=True)
class MetricsReducer:
    """The per-run metrics of docs/model.md §11 (:mod:`auvjax.metrics`) and the components' declared
    diagnostics (:class:`auvjax.registry.Diagnostic` of the law, the channel and the actuator).

    Attributes:
      stop_gradient: fold the samples in under ``lax.stop_gradient`` (the metrics are max-type
        and not differentiated; the tuner's cost is its own reducer).
    """

    stop_gradient: bool = False

    def init(self, cfg: RunConfig, params: Params, state: SimState) -> MetricsState:
        m = params.eta_init.shape[0]
        batch = state.eta.shape[2:]
        metrics = init_metrics(
            m, state.eta.dtype, observer=cfg.law.observes, batch_shape=batch, nn_outputs=nn_outputs(cfg.law)
        )
        diagnostics = {d.name: _diagnostic_init(d, batch, state.eta.dtype) for d in _diagnostics(cfg)}
        return metrics if not diagnostics else (metrics, diagnostics)

    def update(self, cfg: RunConfig, params: Params, acc: MetricsState, data: StepData) -> MetricsState:
        sample = jax.lax.stop_gradient(data.sample) if self.stop_gradient else data.sample
        if not _diagnostics(cfg):
            return update_metrics(acc, sample, data.k, cfg.windows)
        metrics, diagnostics = acc
        return update_metrics(metrics, sample, data.k, cfg.windows), _fold_diagnostics(cfg, diagnostics, data)

    def finalize(self, cfg: RunConfig, params: Params, acc: MetricsState, dead: Array | None) -> dict[str, Array]:
        diagnostics = {}
        if _diagnostics(cfg):
            acc, diagnostics = acc
            diagnostics = {d.name: _diagnostic_value(cfg, d, diagnostics[d.name]) for d in _diagnostics(cfg)}
        out = finalize_metrics(acc, cfg.windows, params.eta_init.shape[0])
        out.update({k: jnp.where(acc.diverged, jnp.nan, v) for k, v in diagnostics.items()})
        if dead is not None:  # a held run may stop on a non-finite state that its samples never showed
            out = {
                k: jnp.where(dead, jnp.nan, v) if jnp.issubdtype(v.dtype, jnp.inexact) else v for k, v in out.items()
            }
            out["diverged"] = dead
        return out


#: The reducers of a plain run: the docs/model.md §11 metrics (and the components' declared diagnostics).
METRICS = (MetricsReducer(),)


def _diagnostics(cfg: RunConfig) -> tuple:
    """The diagnostics the run's components declare: the law's, the channel's, the actuator's."""
    parts = (cfg.law, cfg.channel, cfg.actuator)
    return tuple(d for part in parts for d in getattr(part, "DIAGNOSTICS", ()))


def _diagnostic_init(d, batch: tuple[int, ...], dtype) -> Any:
    if d.reduce == "ratio":
        return (jnp.zeros(batch, dtype), jnp.zeros(batch, dtype))
    if d.reduce == "max_per_axis":
        return jnp.zeros((3,) + batch, dtype)
    return jnp.full(batch, jnp.inf if d.reduce == "min" else 0.0, dtype)


def _diagnostic_value(cfg: RunConfig, d, acc: Any) -> Array:
    """The metric of a folded diagnostic (``rate`` per second of the run, ``ratio`` of its sums,
    ``min`` NaN when nothing was seen)."""
    if d.reduce == "rate":
        return acc * (1.0 / (cfg.n_steps * cfg.dt))
    if d.reduce == "mean":
        return acc * (1.0 / cfg.n_steps)
    if d.reduce == "ratio":
        num, den = acc
        return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), jnp.nan)
    if d.reduce == "min":
        return jnp.where(jnp.isinf(acc), jnp.nan, acc)
    return acc


def _fold_diagnostics(cfg: RunConfig, acc: dict[str, Any], data: StepData) -> dict[str, Any]:
    """Fold the declared diagnostics (:class:`auvjax.registry.Diagnostic`) of step ``k``."""
    out = {}
    batch = data.prev.eta.shape[2:]
    for d in _diagnostics(cfg):
        value = data.diagnostics[d.name]
        if d.reduce == "ratio":
            out[d.name] = tuple(a + v for a, v in zip(acc[d.name], value))
            continue
        per_run = value.ndim - len(batch)
        if d.reduce == "max_per_axis":  # (M, 3, *b): over the followers, each axis kept
            out[d.name] = jnp.maximum(acc[d.name], reduce_leading(value, 1, "max"))
            continue
        if d.reduce in ("integral", "sum", "rate", "mean"):
            total = reduce_leading(value, per_run) if per_run else value
            out[d.name] = acc[d.name] + (cfg.dt * total if d.reduce == "integral" else total)
            continue
        op = "min" if d.reduce == "min" else "max"
        peak = reduce_leading(value, per_run, op) if per_run else value
        new = (jnp.minimum if op == "min" else jnp.maximum)(acc[d.name], peak)
        out[d.name] = jnp.where(data.k >= cfg.windows.tail_start, new, acc[d.name]) if d.reduce == "tail_max" else new
    return out


def _over_batch(fn, n_batch: int):
    """``fn`` mapped over ``n_batch`` trailing axes of its argument (for the per-run-only helpers)."""
    for _ in range(n_batch):
        fn = jax.vmap(fn, in_axes=-1, out_axes=-1)
    return fn


def run_graph(params: Params, edges: int = 0) -> Graph:
    """The :class:`~auvjax.graph.Graph` of ``params`` (per run, or batch-minor), with in-edge lists of ``edges``
    (``params.adjacency`` may hold them already: :class:`~auvjax.graph.EdgeLists`)."""
    if isinstance(params.adjacency, EdgeLists):
        if params.adjacency.ff_index.shape[1] != edges:
            raise ValueError(
                f"the parameters' edge lists hold {params.adjacency.ff_index.shape[1]} edges; the run {edges}"
            )
        return params.adjacency.graph()
    m = params.eta_init.shape[0]
    return _over_batch(lambda a: make_graph(a, m, edges), params.adjacency.ndim - 2)(params.adjacency)


def _leaders(t: Array, offsets: Array) -> tuple[Array, Array]:
    return leader_states_batched(t, offsets)


def _raw_key(key: Array) -> Array:
    """Raw ``(2, *b)`` uint32 key data (typed key arrays are unwrapped)."""
    key = jnp.asarray(key)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jnp.moveaxis(jax.random.key_data(key), -1, 0)
    return key


def law_message(law: Law, ctrl: Any, eta: Array, nu: Array) -> Any:
    """The followers' message pytree of ``law`` at ``(eta, nu)`` (:meth:`~auvjax.laws.base.Law.message`);
    a bare array is the velocity of a :class:`~auvjax.channel.StateMessage` (the protocol of auvjax 0.2.0)."""
    return _as_message(law.message(ctrl, eta, nu), eta)


def _as_message(message: Any, eta: Array) -> Any:
    return StateMessage(eta, message) if isinstance(message, (jax.Array, np.ndarray)) else message


@functools.cache
def _takes_thrust(step: Any) -> bool:
    """Whether a law's ``step`` takes the actuator's ``thrust`` (a law of auvjax 0.2.0 may not)."""
    params = inspect.signature(step).parameters
    return "thrust" in params or any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


def law_step(law: Law, params: Params, graph: Graph, ctrl: Any, eta, nu, neighbours, k, dt, thrust=None):
    """``law.step`` with the actuator's ``thrust`` where the law takes it, its :class:`~auvjax.laws.LawOutput`
    checked against the NN outputs it declares (:func:`auvjax.laws.base.nn_outputs`)."""
    more = {"thrust": thrust} if thrust is not None and _takes_thrust(type(law).step) else {}
    tau, ctrl, out = law.step(params, graph, ctrl, eta, nu, neighbours, k, dt, **more)
    declared = nn_outputs(law)
    given = tuple(name for name in ("f_hat", "w_step_sq") if getattr(out, name) is not None)
    if given != declared:
        raise ValueError(
            f"law {law.name!r} returns the NN outputs {given} but declares NN_OUTPUTS = {declared}: "
            "make them agree (docs/extending.md)"
        )
    if out.z1 is None or out.nu_hat is None:
        raise ValueError(f"law {law.name!r}: its step must return LawOutput.z1 and LawOutput.nu_hat")
    return tau, ctrl, out


def _init(cfg: RunConfig, params: Params, key: Array, batch: tuple[int, ...]) -> SimState:
    m = params.eta_init.shape[0]
    eta = jnp.broadcast_to(params.eta_init, (m, 3) + batch)
    nu = jnp.broadcast_to(params.nu_init, (m, 3) + batch)
    graph = run_graph(params, cfg.edges)
    pos, vel = _leaders(jnp.zeros((), eta.dtype), params.leader_offsets)
    if isinstance(params.initial, InitialParams):  # the random initial state (auvjax.initial)
        eta, nu = draw_initial(params.initial, key, eta, nu, mix(graph.hull_weights, pos))

    def view(message: Any):  # every follower holds m_j(0) at t = 0 (docs/model.md §15)
        return neighbour_sums(graph, Messages(_as_message(message, eta), pos, vel, eta))

    ctrl = cfg.law.init(params, graph, eta, nu, view)
    messages = Messages(law_message(cfg.law, ctrl, eta, nu), pos, vel, eta)
    chan = cfg.channel.init(params.channel, graph, messages, key, cfg.dt)
    act = cfg.actuator.init(params.actuator, eta.shape, eta.dtype, cfg.dt)
    return SimState(jnp.zeros((), jnp.int32), eta, nu, ctrl, jnp.zeros_like(eta), key, act, chan)


def init_state(cfg: RunConfig, params: Params, key: Array) -> SimState:
    """State at ``t = 0`` (docs/model.md §7, §9 initial values; ``tau_w(0) = 0``; with
    ``params.initial``, the plant's drawn from ``key`` as :mod:`auvjax.initial` defines)."""
    return _init(cfg, params, _raw_key(key), ())


def step(
    cfg: RunConfig, params: Params, graph: Graph, s: SimState, rotations: str = "direct"
) -> tuple[SimState, StepOut]:
    """One sampled-data step, in the order of docs/model.md §10; the sample and record hold values at ``t_k``.

    Works per run and, unchanged, on batch-minor states (:mod:`auvjax.layout`).
    """
    dt = cfg.dt
    t = s.k.astype(s.eta.dtype) * dt
    pos, vel = _leaders(t, params.leader_offsets)  # step 1
    messages = Messages(law_message(cfg.law, s.ctrl, s.eta, s.nu), pos, vel, s.eta)
    chan, neighbours, graph, chan_diag = cfg.channel.step(params.channel, s.channel, graph, messages, s.k, dt, s.key)
    # thruster limits: the law sees tau_a and zeta
    thrust = cfg.actuator.thrust(params.actuator, s.actuator, dt) if hasattr(cfg.actuator, "thrust") else None
    tau_cmd, ctrl, out = law_step(cfg.law, params, graph, s.ctrl, s.eta, s.nu, neighbours, s.k, dt, thrust)  # 2-8, 10
    act, tau, act_diag = cfg.actuator.step(params.actuator, s.actuator, tau_cmd, dt, params.model.mass)
    f = lumped_dynamics(params.model, s.nu, s.tau_w, axis=1)
    e = s.eta - mix(graph.hull_weights, pos)  # containment error (7)
    observer = out.eta_hat is not None
    sample = Sample(
        t=t,
        e=e,
        z1=out.z1,
        eta=s.eta,
        nu=s.nu,
        f=f,
        f_hat=out.f_hat,
        tau=tau,
        leader_pos=pos,
        w_step_sq=out.w_step_sq,
        nu_obs_err=out.nu_hat - s.nu if observer else None,
        eta_obs_err=out.eta_hat - s.eta if observer else None,
    )
    eta, nu = plant_step(params.model, s.eta, s.nu, tau, s.tau_w, dt, cfg.integrator, axis=1, rotations=rotations)
    tau_w = s.tau_w
    if cfg.disturbance:  # step 11
        tau_w = disturbance_step(s.tau_w, params.disturbance.rate, params.disturbance.std, dt, s.key, s.k)
    record = {
        "t": t,
        "eta": s.eta,
        "nu": s.nu,
        "e": e,
        "z1": out.z1,
        "f": f,
        "f_hat": out.f_hat,
        "tau": tau,
        "nu_hat": out.nu_hat,
        "leaders": pos,
    }
    if out.f_hat is None:  # a law without an estimate of f (NN_OUTPUTS): no record of it
        del record["f_hat"]
    if observer:
        record["eta_hat"] = out.eta_hat
    record.update({name: out.diagnostics[name] for name in getattr(cfg.law, "RECORDS", ())})
    record.update({name: chan_diag[name] for name in getattr(cfg.channel, "RECORDS", ())})
    record.update({name: act_diag[name] for name in getattr(cfg.actuator, "RECORDS", ())})
    diagnostics = {**(out.diagnostics or {}), **chan_diag, **act_diag}  # folded: the declared DIAGNOSTICS
    return SimState(s.k + 1, eta, nu, ctrl, tau_w, s.key, act, chan), StepOut(sample, record, diagnostics)


def _all_finite(tree: Any, batch: tuple[int, ...]) -> Array:
    """Per run: every inexact leaf finite (the trailing batch axes kept, the per-run axes reduced,
    as elementwise trees: :func:`~auvjax.layout.reduce_leading`)."""
    ok = jnp.ones(batch, bool)
    for x in jax.tree.leaves(tree):
        if jnp.issubdtype(x.dtype, jnp.inexact):
            ok = ok & reduce_leading(jnp.isfinite(x), max(0, x.ndim - len(batch)), "all")
    return ok


def _keep(dead: Array, old: Array, new: Array) -> Array:
    """``old`` where the run is ``dead`` (per-run leaves); shared leaves (the step index) go on."""
    if new.ndim < dead.ndim or new.shape[new.ndim - dead.ndim :] != dead.shape:
        return new
    return jnp.where(jnp.reshape(dead, (1,) * (new.ndim - dead.ndim) + dead.shape), old, new)


class _Carry(NamedTuple):
    state: SimState
    accs: tuple
    dead: Array | None


#: Fewest runs side by side (a CPU chunk's width) for which a checkpointed loop also
#: rematerialises each step in the backward pass, from its carry (stored per step of the
#: block) and the run's ``dead`` flag (``checkpoint_name``), instead of storing the step's
#: intermediates (about 300 arrays per step): faster and smaller from 128 runs on, slower on
#: 64 (``python -m benchmarks.remat``; the figures are in CHANGELOG.md).
REMAT_WIDTH = 128
_SAVE_DEAD = jax.checkpoint_policies.save_only_these_names("dead")


def _scan(body, carry, length: int):
    return jax.lax.scan(body, carry, None, length=length)[0] if length else carry


def _rollout(
    cfg: RunConfig,
    params: Params,
    key: Array,
    batch: tuple[int, ...],
    reducers: tuple[Reducer, ...] = METRICS,
    hold: bool = False,
    checkpoint: int | None = None,
):
    """The one loop over :func:`step` (module docstring): ``(outputs, records | None)``."""
    state = _init(cfg, params, key, batch)
    graph = run_graph(params, cfg.edges)
    rotations = "shifted" if batch and on_cpu() else "direct"  # the RK4 variant of batch-minor CPU arrays
    remat = checkpoint is not None and bool(batch) and batch[-1] >= REMAT_WIDTH and on_cpu()
    accs = tuple(r.init(cfg, params, state) for r in reducers)
    carry = _Carry(state, accs, jnp.zeros(batch, bool) if hold else None)

    def one(c: _Carry) -> tuple[_Carry, dict[str, Array]]:
        new, out = step(cfg, params, graph, c.state, rotations)
        dead = None
        if hold:  # docs/model.md §11 divergence of the sample at t_k, or a non-finite state at t_{k+1}
            dead = (
                c.dead
                | sample_diverged(out.sample)
                | ~_all_finite((new.eta, new.nu, new.ctrl, new.tau_w, new.actuator, new.channel), batch)
            )
        if dead is not None and remat:
            dead = checkpoint_name(dead, "dead")  # kept for the backward pass, not recomputed
        data = StepData(c.state.k, c.state, new, out.sample, out.record, out.diagnostics, dead)
        accs = tuple(r.update(cfg, params, a, data) for r, a in zip(reducers, c.accs))
        if hold:  # double where, part 1: a stopped run keeps its last good state and sums
            new, accs = jax.tree.map(partial(_keep, dead), (c.state, c.accs), (new, accs))
        return _Carry(new, accs, dead), out.record

    def silent(c: _Carry, _: None) -> tuple[_Carry, None]:
        return one(c)[0], None

    records = None
    if cfg.save_every:
        if checkpoint is not None:
            raise ValueError("checkpoint and save_every cannot be combined: records are not differentiated")

        def block(c: _Carry, _: None) -> tuple[_Carry, dict[str, Array]]:
            c, rec = one(c)
            if cfg.save_every > 1:  # no zero-length scan: disable_jit() rejects those
                c, _ = jax.lax.scan(silent, c, None, length=cfg.save_every - 1)
            return c, rec

        carry, records = jax.lax.scan(block, carry, None, length=cfg.n_saved)
        remainder = cfg.n_steps - cfg.n_saved * cfg.save_every
    else:
        remainder = cfg.n_steps
    if checkpoint is None:
        carry = _scan(silent, carry, remainder)
    else:
        if checkpoint < 1:
            raise ValueError(f"checkpoint must be >= 1, got {checkpoint}")
        n_blocks, rest = divmod(remainder, checkpoint)
        if remat:
            silent = jax.checkpoint(silent, prevent_cse=False, policy=_SAVE_DEAD)

        @jax.checkpoint
        def blocks(c: _Carry, _: None) -> tuple[_Carry, None]:
            return _scan(silent, c, checkpoint), None

        carry = _scan(blocks, carry, n_blocks)
        if rest:
            carry = jax.checkpoint(lambda c: _scan(silent, c, rest))(carry)
    outputs: dict[str, Array] = {}
    for r, a in zip(reducers, carry.accs):
        outputs.update(r.finalize(cfg, params, a, carry.dead))
    return outputs, records


def rollout(
    cfg: RunConfig,
    params: Params,
    key: Array,
    reducers: tuple[Reducer, ...] = METRICS,
    hold: bool = False,
    checkpoint: int | None = None,
) -> tuple[dict[str, Array], dict[str, Array] | None]:
    """One whole run: ``(outputs, records)``; the outputs of ``reducers`` (by default the docs/model.md §11
    metrics), records strided by ``cfg.save_every`` (module docstring for ``hold``, ``checkpoint``)."""
    return _rollout(cfg, params, _raw_key(key), (), reducers, hold, checkpoint)
