"""The closed-loop rollout: one ``lax.scan`` over time, batched over runs (SPEC §10).

Contract::

    init_state(cfg, params, key) -> SimState
    step(cfg, params, graph, state) -> (state, record)      # one sampled-data step
    rollout(cfg, params, key) -> (metrics, records | None)  # a whole run
    run_batch(cfg, params, in_axes, keys)                   # jitted; equals vmap of rollout

``cfg`` (:class:`RunConfig`) is static Python structure: the law, step count, dt, save
stride, integrator. ``params`` (:class:`~auvjax.params.Params`) is traced, so a sweep is
``vmap`` over its leaves. Saving is strided with a nested scan: only the record at the
start of every ``save_every``-th step is kept; metrics are running reductions, so no full
trajectory is ever held in memory. ``run_batch`` does not literally ``vmap``: it runs the
same per-run code once on batch-minor arrays (:mod:`auvjax.layout`), in cache-sized chunks,
split over the local devices, which gives the same results many times faster on CPU.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.sharding import Mesh, PartitionSpec

from .disturbance import disturbance_step
from .graph import Graph, make_graph
from .laws import Law
from .layout import batch_leading, mix, on_cpu, to_batch_minor
from .leaders import leader_states
from .metrics import MetricsState, Sample, Windows, finalize_metrics, init_metrics, update_metrics
from .params import Params
from .vehicle import lumped_dynamics, plant_step

#: Transient window of ``nn_err_transient_max`` in seconds (SPEC §11).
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
    """

    law: Law
    n_steps: int
    dt: float
    save_every: int = 0
    integrator: str = "rk4"
    disturbance: bool = True
    tail_window: float = 20.0
    settle_eps: float = 0.1

    def __post_init__(self) -> None:
        if self.n_steps < 1:
            raise ValueError(f"n_steps must be >= 1, got {self.n_steps}")
        if self.save_every < 0:
            raise ValueError(f"save_every must be >= 0, got {self.save_every}")
        if self.integrator not in ("rk4", "euler"):
            raise ValueError(f"integrator must be 'rk4' or 'euler', got {self.integrator!r}")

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
    """Everything that changes over a run: step index, plant, law state, disturbance, key, metrics.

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
    metrics: MetricsState


def _over_batch(fn, n_batch: int):
    """``fn`` mapped over ``n_batch`` trailing axes of its argument (for the per-run-only helpers)."""
    for _ in range(n_batch):
        fn = jax.vmap(fn, in_axes=-1, out_axes=-1)
    return fn


def run_graph(params: Params) -> Graph:
    """The :class:`~auvjax.graph.Graph` of ``params`` (per run, or batch-minor)."""
    m = params.eta_init.shape[0]
    return _over_batch(lambda a: make_graph(a, m), params.adjacency.ndim - 2)(params.adjacency)


def _leaders(t: Array, offsets: Array) -> tuple[Array, Array]:
    return _over_batch(lambda o: leader_states(t, o), offsets.ndim - 2)(offsets)


def _raw_key(key: Array) -> Array:
    """Raw ``(2, *b)`` uint32 key data (typed key arrays are unwrapped)."""
    key = jnp.asarray(key)
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jnp.moveaxis(jax.random.key_data(key), -1, 0)
    return key


def _init(cfg: RunConfig, params: Params, key: Array, batch: tuple[int, ...]) -> SimState:
    m = params.eta_init.shape[0]
    eta = jnp.broadcast_to(params.eta_init, (m, 3) + batch)
    nu = jnp.broadcast_to(params.nu_init, (m, 3) + batch)
    graph = run_graph(params)
    leaders = _leaders(jnp.zeros((), eta.dtype), params.leader_offsets)
    ctrl = cfg.law.init(params, graph, eta, nu, leaders)
    metrics = init_metrics(m, eta.dtype, observer=cfg.law.feedback == "output", batch_shape=batch)
    return SimState(jnp.zeros((), jnp.int32), eta, nu, ctrl, jnp.zeros_like(eta), key, metrics)


def init_state(cfg: RunConfig, params: Params, key: Array) -> SimState:
    """State at ``t = 0`` (SPEC §7, §9 initial values; ``tau_w(0) = 0``)."""
    return _init(cfg, params, _raw_key(key), ())


def step(cfg: RunConfig, params: Params, graph: Graph, s: SimState) -> tuple[SimState, dict[str, Array]]:
    """One sampled-data step, in the order of SPEC §10; the record holds values at ``t_k``.

    Works per run and, unchanged, on batch-minor states (:mod:`auvjax.layout`).
    """
    dt = cfg.dt
    t = s.k.astype(s.eta.dtype) * dt
    pos, vel = _leaders(t, params.leader_offsets)  # step 1
    tau, ctrl, out = cfg.law.step(params, graph, s.ctrl, s.eta, s.nu, (pos, vel), s.k, dt)  # steps 2-8, 10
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
    metrics = update_metrics(s.metrics, sample, s.k, cfg.windows)
    eta, nu = plant_step(params.model, s.eta, s.nu, tau, s.tau_w, dt, cfg.integrator, axis=1)  # step 9
    tau_w = s.tau_w
    if cfg.disturbance:  # step 11
        tau_w = disturbance_step(s.tau_w, params.dist_rate, params.dist_std, dt, s.key, s.k)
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
    if observer:
        record["eta_hat"] = out.eta_hat
    return SimState(s.k + 1, eta, nu, ctrl, tau_w, s.key, metrics), record


def _rollout(cfg: RunConfig, params: Params, key: Array, batch: tuple[int, ...]):
    state = _init(cfg, params, key, batch)
    graph = run_graph(params)
    one = partial(step, cfg, params, graph)

    def silent(s: SimState, _: None) -> tuple[SimState, None]:
        return one(s)[0], None

    records = None
    if cfg.save_every:

        def block(s: SimState, _: None) -> tuple[SimState, dict[str, Array]]:
            s, rec = one(s)
            if cfg.save_every > 1:  # no zero-length scan: disable_jit() rejects those
                s, _ = jax.lax.scan(silent, s, None, length=cfg.save_every - 1)
            return s, rec

        state, records = jax.lax.scan(block, state, None, length=cfg.n_saved)
        remainder = cfg.n_steps - cfg.n_saved * cfg.save_every
    else:
        remainder = cfg.n_steps
    if remainder:
        state, _ = jax.lax.scan(silent, state, None, length=remainder)
    return finalize_metrics(state.metrics, cfg.windows, params.eta_init.shape[0]), records


def rollout(cfg: RunConfig, params: Params, key: Array) -> tuple[dict[str, Array], dict[str, Array] | None]:
    """One whole run: ``(metrics, records)``; records are strided by ``cfg.save_every``."""
    return _rollout(cfg, params, _raw_key(key), ())


def _batched_runs(cfg: RunConfig, params: Params, keys: Array, chunk: int):
    """Batch-minor runs (trailing axis ``b``; shared leaves size 1) in chunks of ``chunk``.

    The chunks go one after another through ``lax.map``, each a whole rollout, so that the
    state of the runs being stepped stays in cache: ``ceil(b / chunk)`` chunks of equal size
    (at most ``chunk``, a multiple of 8), ``b`` padded with copies of the last run. Returns
    batch-minor ``(metrics, records)`` of ``b`` runs; the records leave out the shared ``t``.
    A record that depends on shared leaves only (``leaders`` unless ``leader_offsets`` is
    batched) keeps its size-1 batch axis, however many chunks: the shape of every output is
    ``(..., b)`` or ``(..., 1)`` by the same rule as the inputs', which is what lets
    :func:`_run_batch` shard the outputs with the inputs' partition rule.
    """
    b = keys.shape[-1]
    n = -(-b // chunk)
    # Even chunks, a whole number of 8-wide vectors each, so that little is padded.
    chunk = min(b, 8 * -(-b // (8 * n)))
    n = -(-b // chunk)
    pad = n * chunk - b

    def rollout_chunk(part: Params, key: Array):
        metrics, records = _rollout(cfg, part, key, (chunk,))
        if records is not None:
            records = {k: v for k, v in records.items() if k != "t"}
        return metrics, records

    if n == 1:
        return rollout_chunk(params, keys)

    def split(x: Array) -> Array:
        if pad:
            x = jnp.concatenate([x, jnp.repeat(x[..., -1:], pad, axis=-1)], axis=-1)
        return jnp.moveaxis(x.reshape(x.shape[:-1] + (n, chunk)), -2, 0)

    def merge(x: Array) -> Array:
        if x.shape[-1] == 1:  # shared (a chunk here has chunk >= 8 runs): the same in every chunk
            return x[0]
        x = jnp.moveaxis(x, 0, -2)
        return x.reshape(x.shape[:-2] + (n * chunk,))[..., :b]

    is_batched = jax.tree.map(lambda x: x.shape[-1] != 1, params)
    batched = jax.tree.map(lambda x, on: split(x) if on else None, params, is_batched)

    def one_chunk(args):
        part, key = args
        part = jax.tree.map(lambda x, y, on: x if on else y, part, params, is_batched, is_leaf=lambda x: x is None)
        return rollout_chunk(part, key)

    out = jax.lax.map(one_chunk, (batched, split(keys)))
    return jax.tree.map(merge, out)


#: Runs stepped together per chunk in :func:`run_batch` (the innermost array dimension).
#: Measured on 2 CPU cores with 512-bit vectors (A/B in one process, B = 4096): 224-320
#: are 6-9 % faster than 96 and 192, 1024 is 20 % slower (the chunk's state leaves L2);
#: large enough to amortise the ~60 kernel launches of a step, small enough to stay in cache.
CHUNK = 256


def _devices_for(batch: int) -> list:
    devices = jax.local_devices()  # a multi-process run calls run_batch with each process's own runs
    return devices if len(devices) > 1 and batch % len(devices) == 0 else devices[:1]


#: XLA options :func:`run_batch` compiles with, measured on the 2-core AVX-512 Xeon of
#: ``benchmarks/`` (A/B in one process, B = 4096): 512-bit vectors instead of XLA's preferred
#: 256 (the batch-minor step is elementwise arithmetic that keeps the vector units busy),
#: 1.16x; region analysis in copy insertion (fewer copies of the loop state per step), 1.02x.
#: Both leave the results bit for bit as they are; CPUs without AVX-512 ignore the first.
#: They are CPU options, given to CPU compilations only; ``AUVJAX_XLA_TUNING=off`` compiles
#: with XLA's defaults everywhere.
XLA_TUNING = {"xla_cpu_prefer_vector_width": 512, "xla_cpu_copy_insertion_use_region_analysis": True}


def _compiler_options() -> dict[str, Any]:
    """:data:`XLA_TUNING` unless ``AUVJAX_XLA_TUNING`` is ``off`` (read once, at import)."""
    mode = os.environ.get("AUVJAX_XLA_TUNING", "on").strip().lower()
    if mode not in ("on", "off"):
        raise ValueError(f"AUVJAX_XLA_TUNING must be 'on' or 'off', got {mode!r}")
    return dict(XLA_TUNING) if mode == "on" else {}


def _run_batch(cfg: RunConfig, params: Params, in_axes: Params, keys: Array):
    """All runs of a batch in one compiled call; the same as ``vmap(rollout)`` over ``in_axes`` and ``keys``.

    The runs are computed batch-minor (:mod:`auvjax.layout`), split evenly over the visible
    devices (``shard_map``; on CPU see :func:`auvjax.sharding.use_host_devices`) and, on each
    CPU device, in chunks of :data:`CHUNK` runs (a GPU takes its share at once); results come back batch-leading: metrics ``(B, ...)``,
    records ``(B, T, ...)``.
    """
    keys = _raw_key(keys)  # (B, 2)
    batch = keys.shape[0]
    params = to_batch_minor(params, in_axes)
    keys = jnp.moveaxis(keys, 0, -1)
    devices = _devices_for(batch)
    run = partial(_batched_runs, cfg, chunk=CHUNK if devices[0].platform == "cpu" else batch)
    if len(devices) > 1:
        mesh = Mesh(np.array(devices), ("batch",))
        # Batched leaves (trailing axis B >= 2) are split, shared ones (size 1) replicated: in
        # and out alike, e.g. the ``leaders`` record of shared offsets, the same on every device.
        spec = lambda x: PartitionSpec(*([None] * (x.ndim - 1)), "batch" if x.shape[-1] != 1 else None)
        out_shape = jax.eval_shape(run, params, keys)
        run = jax.shard_map(
            run,
            mesh=mesh,
            in_specs=(jax.tree.map(spec, params), spec(keys)),
            out_specs=jax.tree.map(spec, out_shape),
            check_vma=False,  # every device runs the whole per-run program on its own runs
        )
    metrics, records = run(params, keys)
    metrics = {k: batch_leading(v, batch) for k, v in metrics.items()}
    if records is not None:
        records = {k: batch_leading(v, batch) for k, v in records.items()}
        k = jnp.arange(cfg.n_saved, dtype=jnp.int32) * cfg.save_every
        t = k.astype(params.eta_init.dtype) * cfg.dt  # as step() computes t_k
        records["t"] = jnp.broadcast_to(t, (batch,) + t.shape)
    return metrics, records


class _PerPlatform:
    """A function jitted twice: with :data:`XLA_TUNING` when JAX's default backend is the CPU,
    with XLA's defaults otherwise (``__call__``, ``lower`` and ``_cache_size`` as ``jax.jit``'s)."""

    def __init__(self, fn, static_argnames: tuple[str, ...]):
        self._cpu = jax.jit(fn, static_argnames=static_argnames, compiler_options=_compiler_options())
        self._other = jax.jit(fn, static_argnames=static_argnames)
        functools.update_wrapper(self, fn)

    def _jitted(self):
        return self._cpu if on_cpu() else self._other

    def __call__(self, *args, **kwargs):
        return self._jitted()(*args, **kwargs)

    def lower(self, *args, **kwargs):
        return self._jitted().lower(*args, **kwargs)

    def _cache_size(self) -> int:
        return self._jitted()._cache_size()


run_batch = _PerPlatform(_run_batch, ("cfg", "in_axes"))
