"""The batch-minor array convention of the engine.

Every engine function is written for one run's arrays in their per-run shape (followers
first: ``eta`` is ``(M, 3)``, the weights ``(M, s, 3)``, a per-follower gain ``(M,)``) *and*
accepts any number of trailing batch axes: ``(M, 3, B)``, ``(M, s, 3, B)``, ``(M, B)``. A
leaf that does not vary over the batch carries a trailing axis of size 1, so that NumPy
broadcasting (which aligns shapes on the right) pairs batch with batch. Hence the rules the
engine's code follows:

- per-run axes are addressed from the left (``x[:, 2]``, ``axis=1``), never with ``...`` or
  negative axes;
- reductions name their per-run axes (``sum(x, axis=(0, 1))``), never reduce everything;
- new axes are inserted right after the per-run axes they extend (``kappa[:, None, None]``).

With no trailing axes this is the plain per-run code (what :func:`~auvjax.core.rollout`
runs and what ``vmap`` or ``grad`` see); :func:`~auvjax.engine.run_batch` runs the same code
once on batch-minor arrays, so the innermost, contiguous dimension of every array is the
batch: XLA then emits one vectorised loop per fused step over the runs, instead of loops
over the 3 components of a follower.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
from jax import Array

#: Up to this many terms a contraction is unrolled into elementwise multiply-adds.
_UNROLL = 16
#: Up to this many rows a reduction over per-run axes is unrolled into a pairwise tree.
_TREE = 64

_COMBINE = {"sum": jnp.add, "max": jnp.maximum, "min": jnp.minimum, "all": jnp.logical_and, "any": jnp.logical_or}
_REDUCE = {"sum": jnp.sum, "max": jnp.max, "min": jnp.min, "all": jnp.all, "any": jnp.any}


def on_cpu() -> bool:
    """Whether the computation being traced targets the CPU (JAX's default backend).

    The CPU-specific shaping of a step (stored intermediates, skipped branches, chunks) only
    pays on CPU: on a GPU a ``lax.cond`` costs a device-to-host round trip and XLA's fusion
    recomputes cheaply, so there the plain dataflow is kept.
    """
    return jax.default_backend() == "cpu"


def materialize(x):
    """``x`` itself, computed once and stored before its consumers read it.

    XLA fuses a cheap value into every consumer, recomputing it there; for the values a step
    uses in many places (the rotation's sine and cosine, the NN output, the control) that
    recomputation costs more than reading them back. XLA's CPU pipeline drops
    ``lax.optimization_barrier`` before fusion, but the operands and results of a
    ``lax.cond`` on a runtime predicate are always stored; so this is such a ``cond``, whose
    second branch (``x + 0``, taken only when the first element of ``x`` is NaN) differs
    from ``x`` at most in the sign of a zero. Works under ``grad`` and ``vmap``; the identity
    off the CPU (:func:`on_cpu`).
    """
    leaves = jax.tree.leaves(x)
    if not leaves or not on_cpu():
        return x
    first = jnp.ravel(leaves[0])[0]
    return jax.lax.cond(
        jnp.isnan(first), lambda v: jax.tree.map(lambda a: a + jnp.zeros((), a.dtype), v), lambda v: v, x
    )


def mix(weights: Array, x: Array) -> Array:
    """``y_i = sum_j w_ij x_j`` for ``weights`` ``(I, J, *b)`` and ``x`` ``(J, C, *b)``: ``(I, C, *b)``.

    The graph products of docs/model.md §2, §7 (``A x``, ``H phi``) on batch-minor arrays; unrolled for
    small ``J`` so that it fuses with its neighbours into one elementwise loop; past
    :data:`_UNROLL` terms a halving tree (:func:`_halving`), whose order, unlike an XLA
    reduction's, does not depend on the batch's width.
    """
    n = x.shape[0]
    if n == 0:
        return jnp.zeros(weights.shape[:1] + x.shape[1:], x.dtype)
    if n > _UNROLL:
        return _halving(jnp.moveaxis(weights[:, :, None] * x[None], 1, 0))
    out = weights[:, 0, None] * x[0][None]
    for j in range(1, n):
        out = out + weights[:, j, None] * x[j][None]
    return out


def gather_mix(index: Array, weight: Array, x: Array) -> Array:
    """``y_i = sum_k w_ik x_{index_ik}`` for ``index``, ``weight`` ``(I, K, *b)`` and ``x`` ``(J, C, *b)``: ``(I, C, *b)``.

    The sparse form of :func:`mix` (a row gather per ``k``, added left to right): ``O(I K)``
    work for a graph given as in-edge lists. ``index`` and ``weight`` may carry a size-1
    batch axis (a graph shared by the batch) or the batch's.
    """
    out = None
    for k in range(index.shape[1]):
        rows = jnp.take_along_axis(x, index[:, k, None], axis=0)
        term = weight[:, k, None] * rows
        out = term if out is None else out + term
    return out


def sum_terms(n: int, term: Callable[[int], Array]) -> Array:
    """``term(0) + term(1) + ... + term(n - 1)``, added left to right.

    The small contractions of a step (``V xi``, ``W^T phi``, ``|phi|^2``) written as sums of
    per-index products: unrolled, they fuse with their producers into one elementwise loop
    over the batch instead of an XLA reduction or dot per follower (and each product is
    formed from slices, which keeps XLA from rewriting the sum into a dot).
    """
    out = term(0)
    for j in range(1, n):
        out = out + term(j)
    return out


def _halving(rows: Array, combine: Callable[[Array, Array], Array] = jnp.add) -> Array:
    """``rows[0] + rows[1] + ...`` as ``log2 n`` elementwise levels of ``combine`` (addition by
    default, ``jnp.logical_and`` for ``all``): the first half of the rows with the second (an
    odd last row carried to the next level), the same order in every vector lane."""
    while rows.shape[0] > 1:
        half = rows.shape[0] // 2
        head = combine(rows[:half], rows[half : 2 * half])
        rows = jnp.concatenate([head, rows[2 * half :]]) if rows.shape[0] % 2 else head
    return rows[0]


def reduce_leading(x: Array, n_axes: int, op: str = "sum") -> Array:
    """Reduce the first ``n_axes`` (per-run) axes of ``x`` with ``op`` (``sum``, ``max``, ``min``, ``all``, ``any``).

    An elementwise pairwise tree over the rows rather than an XLA reduction: on batch-minor
    arrays it fuses with its producers into one vectorised loop over the batch. Past
    :data:`_TREE` rows a ``sum`` is a halving tree (row ``i`` plus row ``i + n // 2``,
    ``log2 n`` elementwise levels): XLA's reduction over the leading axis adds in an order
    that depends on the batch's width (a run's sum then changed with the size of its batch,
    chunk or device share), elementwise additions never do. ``all`` and ``any`` are halving
    trees there too (XLA's reduction of booleans over the leading axis is slow: the weights'
    finiteness check of a held run, 165 rows, cost a fifth of its step). ``max`` and ``min``
    are exact in any order and stay XLA reductions there.
    """
    rows = x.reshape((math.prod(x.shape[:n_axes]),) + x.shape[n_axes:])
    if rows.shape[0] == 0:  # no rows: the reduction's identity (0, True, False), as jnp gives it
        return _REDUCE[op](rows, axis=0)
    if rows.shape[0] > _TREE:
        return _halving(rows, _COMBINE[op]) if op in ("sum", "all", "any") else _REDUCE[op](rows, axis=0)
    combine = _COMBINE[op]
    parts = [rows[i] for i in range(rows.shape[0])]
    while len(parts) > 1:
        pairs = [combine(parts[i], parts[i + 1]) for i in range(0, len(parts) - 1, 2)]
        parts = pairs + ([parts[-1]] if len(parts) % 2 else [])
    return parts[0]


def to_batch_minor(tree, in_axes):
    """Batch-leading leaves (``in_axes`` 0) to batch-minor; shared leaves (``None``) get a size-1 axis."""
    return jax.tree.map(
        lambda leaf, ax: jnp.moveaxis(leaf, 0, -1) if ax == 0 else jnp.asarray(leaf)[..., None],
        tree,
        in_axes,
        is_leaf=lambda x: x is None,
    )


def batch_leading(x: Array, size: int) -> Array:
    """A batch-minor ``x`` (trailing batch axis of ``size`` or 1) as ``(size, ...)``."""
    x = jnp.broadcast_to(x, x.shape[:-1] + (size,))
    return jnp.moveaxis(x, -1, 0)
