"""Graphs from the vehicles' positions: k nearest neighbours and communication range (docs/model.md §2).

Node positions are where the runs start (host-side NumPy, nothing traced): follower ``i`` at
``initial.eta[i][:2]``, leader ``l`` at ``phi_l(0)[:2] = eta0(0)[:2] + o_l[:2] = o_l[:2]``
(docs/model.md §5: ``eta0(0) = (0, 0, atan2(0.6, 0.1))``, so a leader starts at its offset). Distances
are Euclidean in (x, y). Two families of graphs are built from them, each from a NumPy
generator ``rng`` (the sweep passes ``numpy.random.default_rng([seed, k])`` for topology
``k``, so topology ``k`` is the same whatever the family's count):

- :func:`knn_adjacency`: every follower hears its ``k`` nearest other nodes (followers or
  leaders); leaders hear nobody. Distances equal to within ``1e-9`` of the largest distance
  are ties, broken at random by ``rng`` (on a grid there are many; in general position none,
  and the graph is the same for every ``rng``). A leader on the perimeter is rarely among
  the ``k`` nearest of anyone, and a leader nobody hears drops out of the containment
  targets ``H`` (docs/model.md §2), so each such leader is then heard by its nearest follower, in
  place of that follower's farthest follower neighbour.
- :func:`geometric_adjacency` (communication range): follower ``i`` hears node ``j`` when
  ``|p_i - p_j| <= range``, each such link kept with probability ``p`` (independently per
  direction, drawn from ``rng``; ``p = 1`` keeps every link and draws nothing).

Assumption 1 (every follower has a directed path from a leader) is enforced by **repair**,
not by redrawing (a redraw of a thousand-vehicle graph costs ``O(N^2)`` and may be almost
never accepted): while some follower is unreached, the closest pair (unreached follower
``i``, reached node ``j``; ties by lowest ``i``, then ``j``) gets the link ``i <- j``. In a
k-NN graph that link replaces ``i``'s farthest neighbour, so every follower keeps exactly
``k`` in-neighbours (weights 1); in a range graph it restores a dropped in-range link. A
repair only changes what an unreached follower hears, so it never disconnects a reached
one, and it takes at most ``M`` repairs. A k-NN graph can always be repaired; a range graph only when
the full range graph satisfies Assumption 1, otherwise :func:`geometric_adjacency` raises a
``ValueError`` that names the followers and the smallest range that would connect them
(:func:`connecting_range`).

Memory: the neighbours come from a k-d tree (:class:`scipy.spatial.cKDTree`) and the
distances a rule compares are computed a block of rows at a time, so no ``(N, N)`` distance
matrix (nor its ``(N, N, 2)`` differences) is formed; only the ``(N, N)`` adjacency itself,
which the scenario stores. Every distance compared is computed as
``sqrt(dx * dx + dy * dy)`` of the two positions (:func:`distances`), and the random draws
are the same ``rng.random((M, N))`` stream, row by row, so the graphs do not depend on how
the work is split.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from .graph import reached_from_leaders

#: Relative tolerance under which two distances are a tie (of the largest distance).
TIE_TOLERANCE = 1e-9
#: Entries of a block of distances (rows x columns) computed at once.
BLOCK = 1 << 20


def node_positions(scenario: Mapping[str, Any]) -> np.ndarray:
    """``(N, 2)`` start positions: followers' ``initial.eta[:, :2]``, then leaders' ``offsets[:, :2]``
    (``phi_l(0)``, module docstring)."""
    followers = np.asarray(scenario["initial"]["eta"], float)[:, :2]
    leaders = np.asarray(scenario["leaders"]["offsets"], float)[:, :2]
    return np.concatenate([followers, leaders])


def distances(positions: np.ndarray, others: np.ndarray | None = None) -> np.ndarray:
    """``(N, K)`` Euclidean distances in (x, y) from each of ``positions`` to each of
    ``others`` (default: ``positions``, ``(N, N)``)."""
    others = positions if others is None else others
    diff = positions[:, None, :] - others[None, :, :]
    return np.sqrt(np.sum(diff * diff, axis=-1))


def _row_blocks(rows: np.ndarray, n: int) -> Iterator[np.ndarray]:
    """``rows`` in consecutive blocks of at most :data:`BLOCK` ``/ n`` rows."""
    step = max(1, BLOCK // max(n, 1))
    for start in range(0, len(rows), step):
        yield rows[start : start + step]


def _largest_distance(positions: np.ndarray) -> float:
    """``max_ij |p_i - p_j|`` (0 for one node), a block of rows at a time."""
    rows = np.arange(positions.shape[0])
    return max((float(distances(positions[b], positions).max()) for b in _row_blocks(rows, len(rows))), default=0.0)


def _priorities(rng: np.random.Generator, m: int, n: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``rng.random((m, n))`` as ``(rows, block)`` pairs, drawn a block of rows at a time (the same numbers)."""
    for rows in _row_blocks(np.arange(m), n):
        yield rows, rng.random((len(rows), n))


def _closest_pair(
    positions: np.ndarray, reached: np.ndarray, m: int, allowed: np.ndarray | None
) -> tuple[int, int] | None:
    """The closest (unreached follower i, reached node j), lowest i then j on ties; None if none is allowed."""
    best: tuple[float, int, int] | None = None
    for rows in _row_blocks(np.nonzero(~reached[:m])[0], positions.shape[0]):
        sub = np.where(reached[None, :], distances(positions[rows], positions), np.inf)
        if allowed is not None:
            sub = np.where(allowed[rows], sub, np.inf)
        flat = int(np.argmin(sub))  # the first minimum in C order: lowest row, then column
        i, j = divmod(flat, sub.shape[1])
        if np.isfinite(sub[i, j]) and (best is None or sub[i, j] < best[0]):
            best = (float(sub[i, j]), int(rows[i]), int(j))
    return None if best is None else best[1:]


def _spread(a: np.ndarray, reached: np.ndarray, start: int, m: int) -> None:
    """Mark in ``reached`` every follower reachable from the newly reached node ``start``."""
    frontier = [start]
    while frontier:
        j = frontier.pop()
        new = np.nonzero((a[:m, j] > 0) & ~reached[:m])[0]
        reached[new] = True
        frontier.extend(new.tolist())


def _repair(
    a: np.ndarray, positions: np.ndarray, m: int, allowed: np.ndarray | None, replace: Any = None
) -> tuple[int, list[int]]:
    """Repair Assumption 1 in place (module docstring); returns (repairs, followers it could not reach)."""
    reached = reached_from_leaders(a, m)
    repairs = 0
    while not reached[:m].all():
        pair = _closest_pair(positions, reached, m, allowed)
        if pair is None:
            return repairs, np.nonzero(~reached[:m])[0].tolist()
        i, j = pair
        if replace is not None:
            replace(i, j)
        else:
            a[i, j] = 1.0
        reached[i] = True
        _spread(a, reached, i, m)
        repairs += 1
    return repairs, []


def _names(followers: list[int]) -> str:
    """``F1, F2, ... and N more`` (1-based, the first ten)."""
    shown = ", ".join(f"F{i + 1}" for i in followers[:10])
    return shown + (f" and {len(followers) - 10} more" if len(followers) > 10 else "")


def _nearest(tree: Any, positions: np.ndarray, i: int, k: int, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Follower ``i``'s candidates, in increasing index, and their ranks ``round(d / tol)``: every
    node whose rank is at most that of ``i``'s ``k``-th nearest other node (so the ``k`` first
    by rank, ties by priority, are among them)."""
    _, near = tree.query(positions[i], k=k + 1)
    near = near[near != i][:k]
    top = np.max(np.round(distances(positions[i : i + 1], positions[near])[0] / tol))
    radius = (top + 1) * tol
    index = np.asarray(sorted(tree.query_ball_point(positions[i], radius * (1 + 1e-6) + 1e-300)), dtype=np.intp)
    index = index[index != i]
    rank = np.round(distances(positions[i : i + 1], positions[index])[0] / tol)
    keep = rank <= top
    return index[keep], rank[keep]


def knn_adjacency(positions: np.ndarray, m: int, k: int, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """``(N, N)`` 0/1 adjacency in which every follower hears ``k`` nodes: its ``k`` nearest,
    ties broken by ``rng``; then each leader that nobody hears is heard by its nearest follower
    (ties by ``rng``) in place of that follower's farthest follower neighbour (a follower that
    hears only leaders is passed over); then Assumption 1 is repaired (module docstring).
    Returns the adjacency and the links replaced."""
    from scipy.spatial import cKDTree

    n = positions.shape[0]
    if not 1 <= k <= n - 1:
        raise ValueError(f"k = {k} must lie in [1, {n - 1}] (a follower hears at most the other {n - 1} nodes)")
    tol = TIE_TOLERANCE * max(_largest_distance(positions), 1.0)
    tree = cKDTree(positions)
    slots = np.empty((m, k), dtype=np.intp)
    to_leaders = np.empty((m, n - m))  # priorities of the followers' links to the leaders
    for rows, priority in _priorities(rng, m, n):
        to_leaders[rows] = priority[:, m:]
        for r, i in enumerate(rows):
            index, rank = _nearest(tree, positions, int(i), k, tol)
            slots[i] = index[np.lexsort((priority[r, index], rank))[:k]]  # nearest first, ties at random
    rank_leaders = np.round(distances(positions[:m], positions[m:]) / tol)
    kept = slots >= m  # leader links and the links placed by the rules below are never replaced
    a = np.zeros((n, n))
    a[np.arange(m)[:, None], slots] = 1.0

    def replace(i: int, j: int) -> None:
        c = int(np.nonzero(~kept[i])[0][-1])  # the farthest follower neighbour not placed by a rule
        a[i, slots[i, c]] = 0.0
        a[i, j] = 1.0
        slots[i, c], kept[i, c] = j, True

    replaced = 0
    for leader in range(m, n):
        if a[:m, leader].any():
            continue
        for i in np.lexsort((to_leaders[:, leader - m], rank_leaders[:, leader - m])):
            if not kept[i].all():
                replace(int(i), leader)
                replaced += 1
                break
    repairs, lost = _repair(a, positions, m, None, replace=replace)
    assert not lost  # a leader is always a reachable partner
    return a, replaced + repairs


def connecting_range(positions: np.ndarray, m: int) -> float:
    """The smallest range at which the full range graph satisfies Assumption 1: the largest
    link of a minimum spanning tree grown from the leaders (the bottleneck distance)."""
    followers = positions[:m]
    to_tree = distances(followers, positions[m:]).min(axis=1) if positions.shape[0] > m else np.full(m, np.inf)
    inside = np.zeros(m, dtype=bool)
    need = 0.0
    for _ in range(m):
        i = int(np.argmin(np.where(inside, np.inf, to_tree)))
        need = max(need, float(to_tree[i]))
        inside[i] = True
        to_tree = np.minimum(to_tree, distances(followers, followers[i : i + 1])[:, 0])
    return need


def in_range(positions: np.ndarray, m: int, comm_range: float) -> np.ndarray:
    """``(M, N)`` bool: follower ``i`` within ``comm_range`` of node ``j`` (``j != i``)."""
    from scipy.spatial import cKDTree

    n = positions.shape[0]
    out = np.zeros((m, n), dtype=bool)
    near = cKDTree(positions).query_ball_point(positions[:m], comm_range * (1 + 1e-6) + 1e-300)
    for i, index in enumerate(near):
        index = np.asarray(index, dtype=np.intp)
        out[i, index[distances(positions[i : i + 1], positions[index])[0] <= comm_range]] = True
    out[np.arange(m), np.arange(m)] = False
    return out


def geometric_adjacency(
    positions: np.ndarray, m: int, comm_range: float, p: float, rng: np.random.Generator
) -> tuple[np.ndarray, int]:
    """``(N, N)`` 0/1 adjacency: follower i hears node j within ``comm_range``, each link kept
    with probability ``p``, repaired to Assumption 1 (module docstring); and the repairs made."""
    n = positions.shape[0]
    allowed = in_range(positions, m, comm_range)
    full = np.zeros((n, n))
    full[:m] = allowed
    lost = np.nonzero(~reached_from_leaders(full, m)[:m])[0].tolist()
    if lost:
        raise ValueError(
            f"range {comm_range:g} leaves followers {_names(lost)} without a path from a leader "
            f"(Assumption 1); the smallest range that connects every follower is {connecting_range(positions, m):.6g}"
        )
    a = full
    if p < 1.0:
        for rows, draw in _priorities(rng, m, n):
            a[rows] *= draw < p
    repairs, lost = _repair(a, positions, m, allowed)
    assert not lost  # the full range graph satisfies Assumption 1
    return a, repairs
