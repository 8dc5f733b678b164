"""Graph (docs/model.md §2): Lemma 1 on random Assumption-1 digraphs, Assumption-1 detection, and the
exact hull distance used by the containment metrics (docs/model.md §11)."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import ConvexHull

import auvjax
from auvjax.graph import containment_matrix, make_graph, unreachable_followers
from auvjax.metrics import hull_distance

#: make_graph and hull_distance jitted (static fleet sizes): one compiled program per shape instead
#: of one per operation and shape, as the engine runs them (inside its jit).
_make_graph = jax.jit(make_graph, static_argnums=(1, 2))
_hull_distance = jax.jit(hull_distance)


def random_assumption1_graph(rng: np.random.Generator, m: int, n_leaders: int, weighted: bool) -> np.ndarray:
    """A random digraph in which every follower has a directed path from some leader.

    Followers are visited in a random order; each hears at least one leader or earlier
    follower (so it is reached), then random extra edges are added (cycles allowed).
    """
    n = m + n_leaders
    a = np.zeros((n, n))
    order = rng.permutation(m)
    for pos, i in enumerate(order):
        sources = list(range(m, n)) + [int(j) for j in order[:pos]]
        a[i, rng.choice(sources)] = 1.0
    extra = rng.random((m, n)) < 0.25
    a[:m][extra] = 1.0
    np.fill_diagonal(a, 0.0)
    if weighted:
        a = a * rng.uniform(0.2, 3.0, size=a.shape)
    return a


def reachable_by_closure(a: np.ndarray, m: int) -> np.ndarray:
    """Independent check: follower i is reached iff (I + B)^n [i, leader] > 0 for some leader,
    where B[i, j] = 1 when i hears j."""
    n = a.shape[0]
    b = (a > 0).astype(float) + np.eye(n)
    closure = np.linalg.matrix_power(b, n)
    return (closure[:m, m:] > 0).any(axis=1)


@pytest.mark.parametrize("trial", range(40))
def test_lemma1_random_digraphs(trial: int) -> None:
    rng = np.random.default_rng(1000 + trial)
    m = int(rng.integers(1, 9))
    n_leaders = int(rng.integers(1, 5))
    a = random_assumption1_graph(rng, m, n_leaders, weighted=bool(trial % 2))
    assert unreachable_followers(a, m) == []
    assert reachable_by_closure(a, m).all()

    degree = a[:m].sum(axis=1)
    l1 = np.diag(degree) - a[:m, :m]
    l2 = -a[:m, m:]
    eig = np.linalg.eigvals(l1)
    assert np.all(eig.real > 1e-10), eig  # Lemma 1: L1 is a non-singular M-matrix

    g = _make_graph(jnp.asarray(a), m)
    h = np.asarray(g.hull_weights)
    assert h.shape == (m, n_leaders)
    np.testing.assert_allclose(np.asarray(g.degree), degree, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(g.a_ff), a[:m, :m])
    np.testing.assert_allclose(np.asarray(g.a_fl), a[:m, m:])
    assert np.all(h >= -1e-12), h  # non-negative
    np.testing.assert_allclose(h.sum(axis=1), 1.0, atol=1e-10)  # rows sum to 1
    np.testing.assert_allclose(l1 @ h, -l2, atol=1e-9)  # H = -L1^{-1} L2
    np.testing.assert_allclose(containment_matrix(a, m), h, atol=1e-10)


def test_paper_containment_targets_distinct_and_inside() -> None:
    """docs/model.md §12: the five targets are distinct points strictly inside the leaders' triangle."""
    sc = auvjax.paper_scenario()
    h = containment_matrix(np.array(sc["adjacency"], float), sc["n_followers"])
    assert h.shape == (5, 3)
    assert np.all(h > 1e-6)  # strictly inside: every leader weighted
    np.testing.assert_allclose(h.sum(1), 1.0, atol=1e-12)
    gaps = [np.abs(h[i] - h[j]).max() for i, j in itertools.combinations(range(5), 2)]
    assert min(gaps) > 1e-3
    # Hand-derived for F1 <- L6, F2; F2 <- L7, F3; F3 <- L8, F4; F4 <- F1, F5; F5 <- F3, F4:
    # F4 = (F1 + F5)/2, F5 = (F3 + F4)/2  =>  F5 = (F1 + 2 F3)/3, F4 = (2 F1 + F3)/3.
    np.testing.assert_allclose(h[3], (2 * h[0] + h[2]) / 3, atol=1e-12)
    np.testing.assert_allclose(h[4], (h[0] + 2 * h[2]) / 3, atol=1e-12)
    np.testing.assert_allclose(h[0], (np.eye(3)[0] + h[1]) / 2, atol=1e-12)


@pytest.mark.parametrize(
    "edges,m,n_leaders,expected",
    [
        # Paper graph with F4, F5 hearing only each other: both cut off.
        ({0: [1, 5], 1: [2, 6], 2: [3, 7], 3: [4], 4: [3]}, 5, 3, [3, 4]),
        # F1 is reached; F2 and F3 hear only each other.
        ({0: [3], 1: [2], 2: [1]}, 3, 1, [1, 2]),
        # A chain from the only leader reaches everyone.
        ({0: [4], 1: [0], 2: [1], 3: [2]}, 4, 1, []),
        # Reversed chain: F1 hears F2 hears F3 hears the leader -> all reached.
        ({0: [1], 1: [2], 2: [3]}, 3, 1, []),
        # Nobody hears a leader.
        ({0: [1], 1: [0]}, 2, 2, [0, 1]),
        # Followers are heard BY a leader only (leader row set): still unreachable.
        ({0: [1], 1: [0], 2: [0]}, 2, 1, [0, 1]),
    ],
)
def test_unreachable_followers_known(edges: dict, m: int, n_leaders: int, expected: list[int]) -> None:
    n = m + n_leaders
    a = np.zeros((n, n))
    for i, js in edges.items():
        a[i, js] = 1.0
    assert unreachable_followers(a, m) == expected
    np.testing.assert_array_equal(~reachable_by_closure(a, m), np.isin(np.arange(m), expected))


@pytest.mark.parametrize("trial", range(30))
def test_unreachable_followers_random(trial: int) -> None:
    """Sparse random digraphs (often violating Assumption 1) against the transitive closure."""
    rng = np.random.default_rng(trial)
    m, n_leaders = int(rng.integers(2, 9)), int(rng.integers(1, 4))
    n = m + n_leaders
    a = (rng.random((n, n)) < 0.15) * rng.uniform(0.5, 2.0, (n, n))
    np.fill_diagonal(a, 0.0)
    a[m:] = 0.0
    got = unreachable_followers(a, m)
    want = np.nonzero(~reachable_by_closure(a, m))[0].tolist()
    assert got == want


# ---------------------------------------------------------------------------------------
# hull_distance
# ---------------------------------------------------------------------------------------

TRIANGLE = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]])


def _hd(points, vertices) -> np.ndarray:
    return np.asarray(_hull_distance(jnp.asarray(points, jnp.float64), jnp.asarray(vertices, jnp.float64)))


def test_hull_distance_triangle_exact() -> None:
    points = [
        [1.0, 1.0],  # inside
        [0.0, 0.0],  # vertex
        [2.0, 0.0],  # on an edge
        [2.0, 1.5],  # on the hypotenuse
        [2.0, -2.0],  # below the bottom edge: 2
        [-1.0, 1.0],  # left of the left edge: 1
        [-3.0, -4.0],  # beyond vertex (0, 0): 5
        [6.0, -1.0],  # beyond vertex (4, 0): sqrt(5)
        [4.0, 3.0],  # beyond the hypotenuse 3x + 4y = 12: (12 + 12 - 12)/5 = 2.4
    ]
    expected = [0.0, 0.0, 0.0, 0.0, 2.0, 1.0, 5.0, np.sqrt(5.0), 2.4]
    np.testing.assert_allclose(_hd(points, TRIANGLE), expected, atol=1e-12)
    # Vertex order does not matter.
    np.testing.assert_allclose(_hd(points, TRIANGLE[::-1]), expected, atol=1e-12)


def test_hull_distance_square_and_interior_leader() -> None:
    """> 3 leaders: a square, in scrambled order, plus a fifth leader inside it."""
    square = np.array([[1.0, 1.0], [-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0]])  # not in hull order
    points = [[0.0, 0.0], [0.9, -0.9], [-0.5, 0.99], [3.0, 0.0], [0.0, -2.5], [4.0, 5.0], [-2.0, -2.0]]
    expected = [0.0, 0.0, 0.0, 2.0, 1.5, 5.0, np.sqrt(2.0)]
    np.testing.assert_allclose(_hd(points, square), expected, atol=1e-12)
    with_interior = np.vstack([square, [[0.2, 0.1]]])
    np.testing.assert_allclose(_hd(points, with_interior), expected, atol=1e-12)


def test_hull_distance_one_and_two_leaders() -> None:
    points = [[3.0, 4.0], [0.0, 0.0]]
    np.testing.assert_allclose(_hd(points, [[0.0, 0.0]]), [5.0, 0.0], atol=1e-12)
    seg = [[-1.0, 0.0], [1.0, 0.0]]
    np.testing.assert_allclose(
        _hd([[0.0, 2.0], [3.0, 0.0], [0.5, 0.0], [2.0, -1.0]], seg), [2.0, 2.0, 0.0, np.sqrt(2)], atol=1e-12
    )


@pytest.mark.parametrize("trial", range(10))
def test_hull_distance_random_against_scipy(trial: int) -> None:
    """Random leaders (4-7) and points against scipy's convex hull (facet equations, edge distances)."""
    rng = np.random.default_rng(trial)
    vertices = rng.normal(size=(int(rng.integers(4, 8)), 2)) * 3
    points = rng.normal(size=(200, 2)) * 4
    hull = ConvexHull(vertices)
    inside = np.all(points @ hull.equations[:, :2].T + hull.equations[:, 2] <= 1e-12, axis=1)

    def seg_dist(p, a, b):
        t = np.clip(np.sum((p - a) * (b - a), -1) / np.sum((b - a) ** 2), 0, 1)
        return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=-1)

    edge = np.min([seg_dist(points, vertices[i], vertices[j]) for i, j in hull.simplices], axis=0)
    expected = np.where(inside, 0.0, edge)
    assert inside.any() and (~inside).any()
    np.testing.assert_allclose(_hd(points, vertices), expected, atol=1e-10)


def test_hull_distance_collinear_leaders() -> None:
    line = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
    np.testing.assert_allclose(_hd([[5.0, 0.0], [-1.0, 0.0], [1.5, 0.0]], line), [3.0, 1.0, 0.0], atol=1e-12)


def _sparse_adjacency(rng, m: int, n_leaders: int, k: int) -> np.ndarray:
    """A random graph: each follower hears k random followers (weights in (0.5, 2)) and one leader."""
    n = m + n_leaders
    a = np.zeros((n, n))
    for i in range(m):
        others = rng.choice([j for j in range(m) if j != i], size=k, replace=False)
        a[i, others] = rng.uniform(0.5, 2.0, size=k)
        a[i, m + rng.integers(n_leaders)] = 1.0
    return a


@pytest.mark.parametrize("batch", [(), (1,), (4,)])
def test_edge_list_sums_equal_dense(batch):
    """In-edge-list neighbour sums equal the dense products to 1e-12 (float64), per run and batch-minor."""
    from auvjax.core import _over_batch
    from auvjax.graph import follower_sum

    rng = np.random.default_rng(7)
    m, n_leaders, k = 40, 3, 4
    mats = [_sparse_adjacency(rng, m, n_leaders, k) for _ in range(batch[0] if batch else 1)]
    a = np.stack(mats, axis=-1) if batch else mats[0]
    x = rng.normal(size=(m, 3) + ((4,) if batch else ()))
    aj, xj = jnp.asarray(a), jnp.asarray(x)
    n_batch = len(batch)

    @jax.jit
    def sums(aj, xj):  # one compiled program per batch shape
        dense = _over_batch(lambda q: make_graph(q, m), n_batch)(aj)
        sparse = _over_batch(lambda q: make_graph(q, m, edges=k), n_batch)(aj)
        return sparse, follower_sum(sparse, xj), follower_sum(dense, xj)

    sparse, got, want = sums(aj, xj)
    assert sparse.ff_index.shape == (m, k) + batch
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), rtol=1e-12, atol=1e-12)
    # The edge list holds exactly the follower in-edges, in increasing source index.
    index = np.asarray(sparse.ff_index)
    row0 = index[0] if not batch else index[0, :, 0]
    assert row0.tolist() == np.flatnonzero(mats[0][0, :m]).tolist()


def test_edge_list_padding_for_unequal_degrees():
    """A follower that hears fewer than K followers is padded with zero weights."""
    from auvjax.graph import follower_sum

    m = 20
    a = np.zeros((m + 1, m + 1))
    a[:m, m] = 1.0
    a[1, [0, 2, 3]] = [1.0, 2.0, 3.0]
    a[2, 0] = 0.5
    g = _make_graph(jnp.asarray(a), m, 3)
    w = np.asarray(g.ff_weight)
    assert w[0].tolist() == [0.0, 0.0, 0.0] and w[1].tolist() == [1.0, 2.0, 3.0] and w[2].tolist() == [0.5, 0, 0]
    x = jnp.asarray(np.random.default_rng(0).normal(size=(m, 3)))
    got = jax.jit(follower_sum)(g, x)
    np.testing.assert_allclose(np.asarray(got), a[:m, :m] @ np.asarray(x), rtol=1e-12, atol=1e-12)


def test_edge_capacity_choice():
    """Dense up to DENSE_MAX followers or for dense graphs; the largest in-degree otherwise."""
    from auvjax.graph import DENSE_MAX, edge_capacity

    rng = np.random.default_rng(1)
    small = _sparse_adjacency(rng, DENSE_MAX, 2, 3)
    assert edge_capacity(small, DENSE_MAX) == 0
    big = [_sparse_adjacency(rng, 40, 2, 3), _sparse_adjacency(rng, 40, 2, 5)]
    assert edge_capacity(big, 40) == 5
    assert edge_capacity(np.stack(big), 40) == 5
    dense = _sparse_adjacency(rng, 40, 2, 11)  # 11 > 40 // 4
    assert edge_capacity(dense, 40) == 0


def test_edge_lists_are_the_traced_graph_once_per_distinct_adjacency():
    """edge_lists: bit for bit the traced make_graph of a graph the batch shares (float32 and
    float64), made once per distinct adjacency, whatever the other runs; no (N, N) or (M, M)
    array is kept."""
    from auvjax.core import _over_batch
    from auvjax.graph import EdgeLists, edge_lists

    rng = np.random.default_rng(3)
    m, n_leaders, k = 30, 3, 3
    mats = np.stack([_sparse_adjacency(rng, m, n_leaders, k) for _ in range(5)])  # weights in [0.5, 2]
    idx = np.array([2, 0, 1, 1, 2, 0, 0, 4, 3])
    traced = jax.jit(_over_batch(lambda q: make_graph(q, m, edges=k), 1))  # one program per dtype
    for dtype in (jnp.float32, jnp.float64):
        lists = edge_lists(mats[idx], m, k, dtype)
        assert isinstance(lists, EdgeLists) and lists.ff_index.shape == (len(idx), m, k)
        for u in range(len(mats)):
            shared = traced(jnp.asarray(mats[u], dtype)[..., None])
            for name, value in lists._asdict().items():
                for i in np.flatnonzero(idx == u):
                    np.testing.assert_array_equal(np.asarray(value[i]), np.asarray(getattr(shared, name))[..., 0], name)
        alone = edge_lists(mats[idx[:2]], m, k, dtype)  # another batch: the same graphs
        for a, b in zip(alone, lists):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b[:2]))
        one = edge_lists(mats[1], m, k, dtype)  # (N, N): no batch axis
        assert one.hull_weights.shape == (m, n_leaders)
        np.testing.assert_array_equal(np.asarray(one.hull_weights), np.asarray(lists.hull_weights[2]))
    # O(M (K + L)) numbers per run: 2 M K (index, weight) + 2 M L (a_fl, H) + M (degree).
    assert sum(x.size for x in one) == 2 * m * k + 2 * m * n_leaders + m
    assert one.graph().a_ff is None  # the edge lists stand in for the follower block
    with pytest.raises(ValueError, match="edges >= 1"):
        edge_lists(mats[0], m, 0, jnp.float32)
    with pytest.raises(ValueError, match="a follower hears 3 followers, more than the 2 edges"):
        edge_lists(mats, m, 2, jnp.float32)  # lists that would drop an edge are refused


def test_run_graph_refuses_edge_lists_of_another_capacity():
    from auvjax.core import run_graph
    from auvjax.graph import edge_lists

    params = auvjax.params_from_scenario(auvjax.fleet_scenario(20))
    a = np.asarray(params.adjacency)
    params = params._replace(adjacency=edge_lists(a, 20, 3, jnp.float32))
    assert run_graph(params, 3).ff_index.shape == (20, 3)
    with pytest.raises(ValueError, match="edge lists hold 3 edges; the run 4"):
        run_graph(params, 4)


def test_batch_params_checks_edge_lists():
    """An EdgeLists override needs a leading batch axis and the scenario's fleet; it is cast to the run's dtype."""
    from auvjax.graph import edge_lists
    from auvjax.params import batch_params

    base = auvjax.params_from_scenario(auvjax.fleet_scenario(20), jnp.float32)
    a = np.asarray(base.adjacency)
    batched, in_axes, size = batch_params(base, {"adjacency": edge_lists(np.stack([a, a]), 20, 3, jnp.float64)})
    assert size == 2 and batched.adjacency.hull_weights.dtype == jnp.float32 and in_axes.adjacency.degree == 0
    assert batched.adjacency.ff_index.dtype == jnp.int32
    with pytest.raises(ValueError, match="needs a leading batch axis and 20 followers, 3 leaders: got no batch axis"):
        batch_params(base, {"adjacency": edge_lists(a, 20, 3, jnp.float32)})
    other = edge_lists(
        np.asarray(auvjax.params_from_scenario(auvjax.fleet_scenario(21)).adjacency)[None], 21, 3, jnp.float32
    )
    with pytest.raises(ValueError, match=r"20 followers, 3 leaders: got a_fl \(1, 21, 3\)"):
        batch_params(base, {"adjacency": other})
