"""The graph builders (:mod:`auvjax.graph_build`: k-d tree, row blocks) against the dense
construction they replaced (every distance in one ``(N, N)`` matrix, ``rng.random((M, N))``
in one draw), bit for bit: the same adjacency and the same count of placed links, ties and
their random order included, on grids (many ties), general positions, duplicated points and
generated fleets.
"""

from __future__ import annotations

import numpy as np
import pytest

from auvjax import graph_build
from auvjax.fleet import fleet_scenario
from auvjax.graph import reached_from_leaders


def _dense_distances(p: np.ndarray) -> np.ndarray:
    diff = p[:, None, :] - p[None, :, :]
    return np.sqrt(np.sum(diff * diff, axis=-1))


def _dense_repair(a, d, m, allowed, replace=None) -> int:
    """The repair of Assumption 1, the reached set recomputed after each link."""
    reached = reached_from_leaders(a, m)
    repairs = 0
    while not reached[:m].all():
        rows = np.nonzero(~reached[:m])[0]
        sub = np.where(reached[None, :], d[rows], np.inf)
        if allowed is not None:
            sub = np.where(allowed[rows], sub, np.inf)
        i, j = divmod(int(np.argmin(sub)), sub.shape[1])
        i = int(rows[i])
        if replace is not None:
            replace(i, j)
        else:
            a[i, j] = 1.0
        reached = reached_from_leaders(a, m)
        repairs += 1
    return repairs


def _dense_knn(p: np.ndarray, m: int, k: int, rng: np.random.Generator):
    n = p.shape[0]
    d = _dense_distances(p)
    tol = graph_build.TIE_TOLERANCE * max(float(d.max()), 1.0)
    rank = np.round(d[:m] / tol)
    rank[np.arange(m), np.arange(m)] = np.inf
    priority = rng.random((m, n))
    slots = np.lexsort((priority, rank), axis=1)[:, :k].copy()
    kept = slots >= m
    a = np.zeros((n, n))
    a[np.arange(m)[:, None], slots] = 1.0

    def replace(i, j):
        c = int(np.nonzero(~kept[i])[0][-1])
        a[i, slots[i, c]] = 0.0
        a[i, j] = 1.0
        slots[i, c], kept[i, c] = j, True

    placed = 0
    for leader in range(m, n):
        if a[:m, leader].any():
            continue
        for i in np.lexsort((priority[:, leader], rank[:, leader])):
            if not kept[i].all():
                replace(int(i), leader)
                placed += 1
                break
    return a, placed + _dense_repair(a, d, m, None, replace)


def _dense_geometric(p: np.ndarray, m: int, comm_range: float, prob: float, rng: np.random.Generator):
    n = p.shape[0]
    d = _dense_distances(p)
    in_range = d[:m] <= comm_range
    in_range[np.arange(m), np.arange(m)] = False
    a = np.zeros((n, n))
    a[:m] = in_range
    if prob < 1.0:
        a[:m] *= rng.random((m, n)) < prob
    return a, _dense_repair(a, d, m, in_range)


def _cases():
    rng = np.random.default_rng(31)
    for trial in range(24):
        n = int(rng.integers(4, 60))
        m = int(rng.integers(1, n - 1))
        if trial % 3 == 0:
            p = rng.integers(0, 5, size=(n, 2)).astype(float)  # a grid: many ties, duplicated points
        elif trial % 3 == 1:
            p = rng.normal(size=(n, 2)) * 10.0
        else:
            p = rng.integers(-3, 4, size=(n, 2)) * 2.5
        yield pytest.param(p, m, id=f"trial{trial}-n{n}-m{m}")
    for m in (5, 20, 50):
        sc = fleet_scenario(m)
        yield pytest.param(graph_build.node_positions(sc), m, id=f"fleet{m}")


@pytest.mark.parametrize(("positions", "m"), list(_cases()))
@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_knn_as_the_dense_construction(positions, m, k) -> None:
    n = positions.shape[0]
    if k > n - 1:
        pytest.skip("k exceeds the other nodes")
    got = graph_build.knn_adjacency(positions, m, k, np.random.default_rng([7, k]))
    want = _dense_knn(positions, m, k, np.random.default_rng([7, k]))
    np.testing.assert_array_equal(got[0], want[0])
    assert got[1] == want[1]


@pytest.mark.parametrize(("positions", "m"), list(_cases()))
@pytest.mark.parametrize("prob", [1.0, 0.5])
def test_range_graph_as_the_dense_construction(positions, m, prob) -> None:
    comm_range = graph_build.connecting_range(positions, m) * 1.25
    got = graph_build.geometric_adjacency(positions, m, comm_range, prob, np.random.default_rng(3))
    want = _dense_geometric(positions, m, comm_range, prob, np.random.default_rng(3))
    np.testing.assert_array_equal(got[0], want[0])
    assert got[1] == want[1]


def test_blocks_do_not_change_the_graph(monkeypatch) -> None:
    """Rows in blocks of one (the smallest) give the graph of one block for all."""
    p = graph_build.node_positions(fleet_scenario(30))
    whole = graph_build.knn_adjacency(p, 30, 3, np.random.default_rng(0))
    monkeypatch.setattr(graph_build, "BLOCK", 1)
    np.testing.assert_array_equal(graph_build.knn_adjacency(p, 30, 3, np.random.default_rng(0))[0], whole[0])
