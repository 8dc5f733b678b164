"""The batch engine: every run of a batch in one compiled call (``run_batch``).

Contract::

    run_batch(cfg, params, in_axes, keys, reducers=METRICS, hold=False, checkpoint=None)
        -> (outputs, records | None)     # jitted; equals vmap of auvjax.core.rollout

It does not literally ``vmap``: it runs the per-run loop of :mod:`auvjax.core` once on
batch-minor arrays (the batch is the innermost axis, :mod:`auvjax.layout`), in cache-sized
chunks (``lax.map``), split over the local devices (``shard_map``), compiled once per
platform (with :data:`XLA_TUNING` on CPU), which gives the same results many times faster
on CPU. Outputs come back batch-leading.
"""

from __future__ import annotations

import functools
import math
import os
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.sharding import Mesh, PartitionSpec

from . import executables
from .core import METRICS, RunConfig, _init, _raw_key, _rollout
from .layout import batch_leading, on_cpu, to_batch_minor
from .params import Params
from .sharding import warn_if_one_core


def _batched_runs(
    cfg: RunConfig, params: Params, keys: Array, chunk: int, reducers=METRICS, hold=False, checkpoint=None
):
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
        metrics, records = _rollout(cfg, part, key, (chunk,), reducers, hold, checkpoint)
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


#: Most runs stepped together per chunk in :func:`run_batch` (the innermost array dimension).
#: Measured on 2 CPU cores with 512-bit vectors (A/B in one process, B = 4096): 224-320
#: are 6-9 % faster than 96 and 192, 1024 is 20 % slower (the chunk's state leaves L2);
#: large enough to amortise the ~60 kernel launches of a step, small enough to stay in cache.
CHUNK = 256
#: Bytes of loop state a chunk may hold (:func:`chunk_size`). Measured (A/B in one process,
#: 2 cores): the paper's 5 followers (about 1.1 KiB per run) are fastest at 224-320 runs;
#: 100 followers (about 24 KiB per run) at 32 runs, 1.5x faster than 256 (16: as 256).
CHUNK_BYTES = 768 * 1024
#: Fewest runs per chunk however large a run: at 1000 followers (about 280 KiB per run) 24
#: runs per chunk are 1.8x faster than 8 (a chunk narrower than a few vectors of 512 bits
#: leaves the vector units idle and pays a step's kernel launches for few runs).
MIN_CHUNK = 32


def chunk_size(cfg: RunConfig, params: Params, reducers=METRICS) -> int:
    """Runs per chunk on CPU: :data:`CHUNK`, or fewer (a multiple of 8, at least
    :data:`MIN_CHUNK`) where a run's loop state (:class:`~auvjax.core.SimState` and the
    reducers' accumulators) is so large that :data:`CHUNK_BYTES` holds fewer."""
    one = jax.tree.map(lambda x: x[..., :1], params)

    def carry(p):
        state = _init(cfg, p, jnp.zeros((2, 1), jnp.uint32), (1,))
        return state, tuple(r.init(cfg, p, state) for r in reducers)

    per_run = sum(math.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(jax.eval_shape(carry, one)))
    return int(min(CHUNK, max(MIN_CHUNK, CHUNK_BYTES // max(per_run, 1) // 8 * 8)))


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


def _run_batch(cfg, params, in_axes, keys, reducers=METRICS, hold=False, checkpoint=None):
    """All runs of a batch in one compiled call; the same as ``vmap(rollout)`` over ``in_axes`` and ``keys``
    (with the same ``reducers``, ``hold`` and ``checkpoint``, typed as :func:`~auvjax.core.rollout`'s;
    ``in_axes`` a :class:`~auvjax.params.Params` of ``0``/``None`` leaves, ``keys`` ``(B, 2)`` uint32).

    The runs are computed batch-minor (:mod:`auvjax.layout`), split evenly over the visible
    devices (``shard_map``; on CPU see :func:`auvjax.sharding.use_host_devices`) and, on each
    CPU device, in chunks of :func:`chunk_size` runs (a GPU takes its share at once); results come back batch-leading: metrics ``(B, ...)``,
    records ``(B, T, ...)``.
    """
    keys = _raw_key(keys)  # (B, 2)
    batch = keys.shape[0]
    warn_if_one_core(batch)
    params = to_batch_minor(params, in_axes)
    keys = jnp.moveaxis(keys, 0, -1)
    devices = _devices_for(batch)
    chunk = chunk_size(cfg, params, reducers) if devices[0].platform == "cpu" else batch
    run = partial(_batched_runs, cfg, chunk=chunk, reducers=reducers, hold=hold, checkpoint=checkpoint)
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
        self._fn, self._static, self._options = fn, static_argnames, _compiler_options()
        self._cpu = jax.jit(fn, static_argnames=static_argnames, compiler_options=self._options)
        self._other = jax.jit(fn, static_argnames=static_argnames)
        functools.update_wrapper(self, fn)

    def _jitted(self):
        return self._cpu if on_cpu() else self._other

    def __call__(self, *args, **kwargs):
        if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((args, kwargs))):
            return self._other(*args, **kwargs)  # inside another jit: options belong to the outer one
        options = self._options if on_cpu() else {}  # the ones the program is compiled with
        out = executables.call(self._jitted(), self._fn, self._static, options, args, kwargs)  # stored programs
        return self._jitted()(*args, **kwargs) if out is executables.MISS else out

    def lower(self, *args, **kwargs):
        return self._jitted().lower(*args, **kwargs)

    def _cache_size(self) -> int:
        """Compiled variants: ``jax.jit``'s and those from stored programs (:mod:`auvjax.executables`)."""
        return self._jitted()._cache_size() + executables.programs(self._fn)


run_batch = _PerPlatform(_run_batch, ("cfg", "in_axes", "reducers", "hold", "checkpoint"))
