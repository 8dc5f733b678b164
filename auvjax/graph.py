"""Communication graph of the fleet (docs/model.md §2).

Nodes ``0..M-1`` are followers, ``M..N-1`` leaders. ``a[i, j] > 0`` when node ``i``
receives node ``j``'s state. The Laplacian is ``L = D - A = [[L1, L2], [0, 0]]`` (5) and
the containment matrix ``H = -L1^{-1} L2`` (Lemma 1) maps leader states to each
follower's target ``phi_d = H phi_leaders``.

The traced functions here work on one run's adjacency; :func:`reached_from_leaders` (and
:func:`unreachable_followers`) is the one host-side check of Assumption 1, used by
validation and by the graph builders of :mod:`auvjax.graph_build`, before anything is traced.

Neighbour sums ``sum_j a_ij x_j`` over the followers (:func:`follower_sum`) are dense
products for small fleets and, for large sparse ones, sums over each follower's in-edges: a
static number ``K`` of ``(index, weight)`` pairs per follower (zero weights pad a follower
with fewer), gathered from the run's adjacency once per run, so the work per step is
``O(M K)`` instead of ``O(M^2)``. :func:`edge_capacity` makes the choice from the batch's
adjacency matrices before tracing (dense up to :data:`DENSE_MAX` followers).

With edge lists a run's graph needs ``O(M (K + L))`` numbers, but its adjacency ``O(N^2)``:
:func:`auvjax.simulate_batch` passes :class:`EdgeLists` (made by :func:`edge_lists`, the same
:func:`make_graph` once per distinct adjacency, before the call) in place of the adjacency,
so that per-run topologies of large fleets cost memory linear in ``M`` plus edges.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .layout import gather_mix, mix, on_cpu

#: Fleets up to this size use dense neighbour products (unrolled, :func:`auvjax.layout.mix`).
DENSE_MAX = 16


class Graph(NamedTuple):
    """Quantities derived once per run from the adjacency (traced).

    Attributes:
      a_ff: ``(M, M)`` follower-to-follower weights.
      a_fl: ``(M, L)`` leader-to-follower weights.
      degree: ``(M,)`` in-degree ``d_i`` (leaders included).
      hull_weights: ``(M, L)`` ``H = -L1^{-1} L2``, rows are convex weights.
      ff_index, ff_weight: ``(M, K)`` follower i's in-edges from followers (source index,
        weight ``a_ij``; padded with weight 0), or ``None`` for dense products.

    ``a_ff`` is ``None`` in a graph made from :class:`EdgeLists` (the docs/model.md §15 channel, which
    needs it, is given the adjacency).
    """

    a_ff: Array | None
    a_fl: Array
    degree: Array
    hull_weights: Array
    ff_index: Array | None = None
    ff_weight: Array | None = None


@jax.custom_batching.sequential_vmap
def _solve_each(l1: Array, a_fl: Array) -> Array:
    """``jnp.linalg.solve``, one system at a time under ``vmap`` (a loop over the batch).

    On CPU a batched LAPACK solve inside a program split over several host devices
    (:func:`auvjax.sharding.use_host_devices`) can stall every device for good (all threads
    idle, seen from 40 followers with a graph per run); unbatched solves do not. The results
    are the same bit for bit: the batched solve solves each system alike.
    """
    return jnp.linalg.solve(l1, a_fl)


def make_graph(adjacency: Array, n_followers: int, edges: int = 0) -> Graph:
    """Split the adjacency and form ``d_i`` and ``H = -L1^{-1} L2`` (5), Lemma 1 (one linear
    solve per run); with ``edges = K > 0`` also each follower's first ``K`` in-edges from
    followers, in increasing source index (every follower must have at most ``K``:
    :func:`edge_capacity`)."""
    a_ff = adjacency[:n_followers, :n_followers]
    a_fl = adjacency[:n_followers, n_followers:]
    degree = jnp.sum(adjacency[:n_followers], axis=1)
    l1 = jnp.diag(degree) - a_ff
    # L2 = -a_fl, so H = -L1^{-1} L2 = L1^{-1} a_fl.
    hull_weights = (_solve_each if on_cpu() else jnp.linalg.solve)(l1, a_fl)
    if not edges:
        return Graph(a_ff, a_fl, degree, hull_weights)
    # Stable: the sources with a_ij != 0 first, in increasing j; then zero-weight padding.
    index = jnp.argsort(a_ff == 0, axis=1, stable=True)[:, :edges].astype(jnp.int32)
    return Graph(a_ff, a_fl, degree, hull_weights, index, jnp.take_along_axis(a_ff, index, axis=1))


class EdgeLists(NamedTuple):
    """A run's :class:`Graph` with in-edge lists, without the adjacency (``O(M (K + L))``):
    what ``Params.adjacency`` holds when :func:`auvjax.simulate_batch` sums over edge lists.
    Fields as :class:`Graph`'s (leading batch axis when batched)."""

    a_fl: Array
    degree: Array
    hull_weights: Array
    ff_index: Array
    ff_weight: Array

    def graph(self) -> Graph:
        return Graph(None, *self)


@partial(jax.jit, static_argnums=(1, 2))
def _edge_lists(adjacency: Array, n_followers: int, edges: int) -> EdgeLists:
    """``adjacency`` ``(U, N, N)``, one graph at a time, each as the engine makes a shared graph
    (batch-minor, one run): the order of the in-degree's additions depends on the layout and,
    in a batch, on a run's place in the vector lanes."""

    def one(a: Array) -> EdgeLists:
        graph = jax.vmap(lambda q: make_graph(q, n_followers, edges), in_axes=-1, out_axes=-1)(a[..., None])
        return EdgeLists(*(x[..., 0] for x in graph[1:]))

    return jax.lax.map(one, adjacency)


def edge_lists(adjacency, n_followers: int, edges: int, dtype) -> EdgeLists:
    """:class:`EdgeLists` of an ``(N, N)`` adjacency, or of ``(B, N, N)`` (leading ``B``), in ``dtype``.

    Host-side, before a call: :func:`make_graph` runs once per distinct adjacency, as the
    engine makes a graph the batch shares, and the runs share the values: a run's graph no
    longer depends on the other runs of its call.
    """
    if edges < 1:
        raise ValueError(f"edge lists need edges >= 1, got {edges}")
    if jnp.dtype(dtype).itemsize == 8 and not jax.config.jax_enable_x64:
        raise ValueError("float64 edge lists need float64 enabled first (auvjax.enable_x64())")
    a = np.asarray(adjacency)
    one = a.ndim == 2
    distinct, index = np.unique(a.reshape((-1,) + a.shape[-2:]), axis=0, return_inverse=True)
    most = in_degree_max(distinct, n_followers)
    if most > edges:
        raise ValueError(f"a follower hears {most} followers, more than the {edges} edges of the lists (edge_capacity)")
    made = _edge_lists(jnp.asarray(distinct, dtype), n_followers, edges)
    index = jnp.asarray(np.reshape(index, -1))
    return jax.tree.map(lambda x: x[0] if one else jnp.take(x, index, axis=0), made)


def follower_sum(graph: Graph, x: Array) -> Array:
    """``sum_j a_ij x_j`` over follower neighbours j, ``x`` ``(M, C, *b)``: ``(M, C, *b)``.

    Dense (:func:`auvjax.layout.mix`) or over the in-edges, as ``graph`` was made; the two
    agree to rounding (the order of the additions differs).
    """
    if graph.ff_index is None:
        return mix(graph.a_ff, x)
    return gather_mix(graph.ff_index, graph.ff_weight, x)


def edge_capacity(adjacencies, n_followers: int) -> int:
    """Host-side choice of :func:`make_graph`'s ``edges`` for a batch's adjacency matrices.

    ``0`` (dense products) up to :data:`DENSE_MAX` followers or when some follower hears
    more than a quarter of the others; else the largest number of followers any follower
    hears (at least 1). ``adjacencies``: ``(N, N)`` or ``(B, N, N)`` arrays, or a list of them.
    """
    if n_followers <= DENSE_MAX:
        return 0
    if isinstance(adjacencies, np.ndarray) or hasattr(adjacencies, "shape"):
        adjacencies = [adjacencies]
    most = max((in_degree_max(a, n_followers) for a in adjacencies), default=0)
    return 0 if most > n_followers // 4 else max(1, most)


def in_degree_max(adjacency, n_followers: int) -> int:
    """The most followers any follower hears, over ``(N, N)`` or ``(B, N, N)`` adjacency (host-side)."""
    ff = np.asarray(adjacency)[..., :n_followers, :n_followers] != 0
    return int(ff.sum(axis=-1).max(initial=0))


def containment_matrix(adjacency: np.ndarray, n_followers: int) -> np.ndarray:
    """Host-side ``H = -L1^{-1} L2`` in NumPy (for reports and checks)."""
    a = np.asarray(adjacency, dtype=float)
    degree = a[:n_followers].sum(axis=1)
    l1 = np.diag(degree) - a[:n_followers, :n_followers]
    return np.linalg.solve(l1, a[:n_followers, n_followers:])


def reached_from_leaders(adjacency: np.ndarray, n_followers: int) -> np.ndarray:
    """``(N,)`` bool: the nodes with a directed path from a leader (leaders included), host-side:
    a breadth-first search from each leader (:mod:`scipy.sparse.csgraph`) over the links
    ``a[i, j] > 0`` (``i`` hears ``j``), ``O(L (N + edges))``."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import breadth_first_order

    a = np.asarray(adjacency)
    n = a.shape[0]
    reached = np.zeros(n, dtype=bool)
    reached[n_followers:] = True
    if n_followers and n > n_followers:
        talks = csr_matrix((a > 0).T)  # j -> i: what j sends, i hears
        for leader in range(n_followers, n):
            reached[breadth_first_order(talks, leader, directed=True, return_predecessors=False)] = True
    return reached


def unreachable_followers(adjacency: np.ndarray, n_followers: int) -> list[int]:
    """Followers (0-based) with no directed path from any leader (Assumption 1)."""
    return np.nonzero(~reached_from_leaders(adjacency, n_followers)[:n_followers])[0].tolist()
