"""Large fleets (issue 15): the k-NN and communication-range topology families, the fleet
scenario generator and its ``fleet:M`` names, and the scaling benchmark's harness.

Assumption 1 is checked by :func:`auvjax.scenario.graph_problems` (``unreachable_followers``'s
fixed point), not by the breadth-first search the families use.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

import auvjax
from auvjax.fleet import (
    connecting_range,
    distances,
    fleet_scenario,
    geometric_adjacency,
    knn_adjacency,
    node_positions,
    parse_fleet_spec,
)
from auvjax.graph import containment_matrix
from auvjax.scenario import ScenarioError, graph_problems
from auvjax.sweep import SweepError, load_sweep
from auvjax.sweep.topology import geometric_topologies, knn_topologies


def _assumption_1(a: np.ndarray, m: int) -> None:
    assert graph_problems(a, m, "adjacency") == []
    h = containment_matrix(a, m)  # Lemma 1: convex weights
    assert np.all(h >= -1e-12)
    np.testing.assert_allclose(h.sum(1), 1.0, atol=1e-9)


@pytest.fixture(scope="module")
def fleet40() -> dict:
    return fleet_scenario(40)


# --------------------------------------------------------------------------- k-NN


@pytest.mark.parametrize("k", [1, 2, 3, 6])
def test_knn_family_assumption_1_and_k_in_neighbours(fleet40, k) -> None:
    mats, placed = knn_topologies(fleet40, 4, seed=5, k=k)
    m, pos = 40, node_positions(fleet40)
    d = distances(pos)
    for a, links in zip(mats, placed):
        _assumption_1(a, m)
        assert set(np.unique(a)) <= {0.0, 1.0}
        np.testing.assert_array_equal(a[:m].sum(1), k)  # every follower hears exactly k nodes
        assert a[:, m:].sum(0).min() >= 1  # every leader is heard
        # every follower hears its k nearest, but for the links the rules placed
        kth = np.sort(np.where(np.eye(len(pos), dtype=bool), np.inf, d), axis=1)[:m, k - 1]
        farther = [i for i in range(m) if d[i, a[i] > 0].max() > kth[i] + 1e-9]
        assert len(farther) <= links


def test_knn_family_is_reproducible_per_seed_and_k(fleet40) -> None:
    a, _ = knn_topologies(fleet40, 6, seed=3, k=3)
    np.testing.assert_array_equal(knn_topologies(fleet40, 6, seed=3, k=3)[0], a)
    np.testing.assert_array_equal(knn_topologies(fleet40, 2, seed=3, k=3)[0], a[:2])  # topology i whatever count
    assert not np.array_equal(knn_topologies(fleet40, 6, seed=4, k=3)[0], a)  # grid ties broken otherwise
    assert len({x.tobytes() for x in a}) > 1
    # the fleet's own graph is topology 0 of the family with its seed
    np.testing.assert_array_equal(knn_topologies(fleet40, 1, seed=0, k=3)[0][0], np.asarray(fleet40["adjacency"]))


def test_knn_repairs_a_follower_cut_off_from_the_leaders() -> None:
    # Three followers far from the leaders, each other's nearest: k = 2 closes them into a cycle.
    pos = np.array([[100.0, 0.0], [101.0, 0.0], [100.0, 1.0], [0.0, 0.0], [1.0, 0.0], [0.0, 5.0], [5.0, 0.0]])
    a, placed = knn_adjacency(pos, 5, 2, np.random.default_rng(0))
    _assumption_1(a, 5)
    np.testing.assert_array_equal(a[:5].sum(1), 2)
    assert placed >= 1 and a[:3, 3:].sum() >= 1  # the cluster hears the rest of the fleet


# --------------------------------------------------------------------------- range


def test_geometric_family_respects_the_range_and_assumption_1(fleet40) -> None:
    m, d = 40, distances(node_positions(fleet40))
    full, _ = geometric_topologies(fleet40, 1, seed=0, comm_range=9.0)
    np.testing.assert_array_equal(full[0][:m] > 0, (d[:m] <= 9.0) & ~np.eye(m, len(d), dtype=bool))
    mats, placed = geometric_topologies(fleet40, 5, seed=2, comm_range=9.0, p=0.3)
    for a in mats:
        _assumption_1(a, m)
        assert np.all(d[a > 0] <= 9.0)  # every link in range, the repaired ones included
        assert np.all(a <= full[0])
    assert sum(placed) > 0  # p = 0.3 cuts followers off; repair restores in-range links
    np.testing.assert_array_equal(geometric_topologies(fleet40, 2, seed=2, comm_range=9.0, p=0.3)[0], mats[:2])
    assert not np.array_equal(geometric_topologies(fleet40, 5, seed=7, comm_range=9.0, p=0.3)[0], mats)


def test_geometric_range_too_short_names_the_shortest_that_connects(fleet40) -> None:
    pos = node_positions(fleet40)
    need = connecting_range(pos, 40)
    a, _ = geometric_adjacency(pos, 40, need, 1.0, np.random.default_rng(0))
    _assumption_1(a, 40)
    with pytest.raises(ValueError, match=rf"without a path from a leader .* connects every follower is {need:.6g}$"):
        geometric_adjacency(pos, 40, need * 0.999, 1.0, np.random.default_rng(0))


# --------------------------------------------------------------------------- the fleet scenario


@pytest.mark.parametrize(("m", "leaders", "topology"), [(5, 3, "knn"), (20, 3, "geometric"), (100, 4, "knn")])
def test_fleet_scenario_validates_inside_the_leaders_hull(m, leaders, topology) -> None:
    sc = fleet_scenario(m, leaders, topology=topology)
    auvjax.validate(sc)
    assert sc["n_followers"] == m and np.shape(sc["adjacency"]) == (m + leaders,) * 2
    pos = node_positions(sc)
    followers, corners = pos[:m], pos[m:]
    # inside the convex polygon of the leaders (counter-clockwise): left of every edge, by the margin
    edges = np.roll(corners, -1, axis=0) - corners
    cross = edges[:, 0, None] * (followers[:, 1] - corners[:, 1, None]) - edges[:, 1, None] * (
        followers[:, 0] - corners[:, 0, None]
    )
    gap = cross / np.linalg.norm(edges, axis=1)[:, None]
    assert gap.min() >= 4.0 / 2 - 1e-9  # margin = spacing / 2
    assert len({tuple(p) for p in followers.round(9)}) == m  # no two followers start together
    a = np.asarray(sc["adjacency"], float)
    _assumption_1(a, m)
    assert a[:, m:].sum(0).min() >= 1  # every leader is heard


def test_fleet_names_load_as_scenarios() -> None:
    np.testing.assert_equal(auvjax.load_scenario("fleet:12"), fleet_scenario(12))
    sc = auvjax.load_scenario("fleet:12,topology=geometric,range=9.5,p=0.5,seed=2,leaders=5")
    assert sc["name"] == "fleet:12,leaders=5,topology=geometric,range=9.5,p=0.5,seed=2"
    assert sc == auvjax.load_scenario(sc["name"]) and sc["n_leaders"] == 5
    assert np.all(distances(node_positions(sc))[np.asarray(sc["adjacency"]) > 0] <= 9.5)


def test_fleet_json_helper_writes_the_scenario(tmp_path) -> None:
    from auvjax.fleet import main

    out = tmp_path / "fleet.json"
    assert main(["fleet:7,k=2", "--out", str(out)]) == 0
    assert json.loads(out.read_text()) == fleet_scenario(7, k=2)
    assert auvjax.load_scenario(str(out)) == fleet_scenario(7, k=2)


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("fleet:x", r"expected fleet:M with M the number of followers"),
        ("fleet:0", r"n_followers must be an integer >= 1"),
        ("fleet:10,leaders=2", r"leaders must be an integer >= 3"),
        ("fleet:10,topology=ring", r"topology must be one of \['knn', 'geometric'\]"),
        ("fleet:10,k=0", r"k must be an integer >= 1"),
        ("fleet:10,k=13", r"k = 13 exceeds the 12 other nodes"),
        ("fleet:10,range=5", r"range and p belong to topology = geometric"),
        ("fleet:10,topology=geometric,range=1", r"range 1 leaves followers F\d.* smallest range that connects"),
        ("fleet:10,topology=geometric,p=0", r"p must lie in \(0, 1\]"),
        ("fleet:10,spacing=-1", r"spacing must be a number > 0"),
        ("fleet:10,colour=red", r"'colour=red' is not KEY=VALUE with KEY one of leaders, topology"),
    ],
)
def test_bad_fleet_specs_are_one_line_errors(spec, expected) -> None:
    with pytest.raises(ScenarioError, match=expected) as info:
        auvjax.load_scenario(spec)
    assert str(info.value).startswith(f"scenario {spec!r}: ") and "\n" not in str(info.value)
    with pytest.raises(ValueError, match=expected):
        parse_fleet_spec(spec)


def test_a_fleet_of_20_runs_20_steps_with_finite_metrics() -> None:
    res = auvjax.simulate_batch(fleet_scenario(20), seeds=np.arange(2), duration=0.02)
    assert res.config.n_steps == 20
    for name, value in res.metrics.items():
        if name != "diverged_at":
            assert np.all(np.isfinite(np.asarray(value, float))), name
    assert not np.any(res.metrics["diverged"])


def test_large_sparse_fleets_sum_over_edge_lists_with_the_dense_results() -> None:
    """simulate_batch picks in-edge lists for a sparse fleet past 16 followers; the runs agree
    with dense neighbour products to rounding (float64), and the paper stays dense."""
    scenario = fleet_scenario(24)
    kw = {"seeds": np.arange(2), "duration": 0.05, "save_every": 5, "x64": True}
    sparse = auvjax.simulate_batch(scenario, **kw)
    dense = auvjax.simulate_batch(scenario, edges=0, **kw)
    a = np.asarray(scenario["adjacency"])[:24, :24]
    assert sparse.config.edges == int((a != 0).sum(axis=1).max()) and dense.config.edges == 0
    for name in ("eta", "nu", "e", "tau", "f_hat"):
        np.testing.assert_allclose(sparse.records[name], dense.records[name], rtol=1e-9, atol=1e-9, err_msg=name)
    assert auvjax.simulate("paper", duration=0.01).config.edges == 0


def test_per_run_topologies_pass_as_edge_lists_with_the_results_of_the_adjacency(monkeypatch):
    """A batch over large sparse graphs reaches the engine as EdgeLists (made before the call),
    with the results, bit for bit, of the dense adjacency and the graph made in the traced
    program, per run (float64, records included; 0/1 weights), and to rounding when weighted."""
    import jax
    import jax.numpy as jnp

    import auvjax.simulation
    from auvjax.core import METRICS
    from auvjax.disturbance import run_key
    from auvjax.engine import run_batch
    from auvjax.graph import EdgeLists
    from auvjax.params import batch_params

    m = 24
    scenario = fleet_scenario(m)
    mats = np.stack([np.asarray(fleet_scenario(m, seed=s)["adjacency"], float) for s in range(3)])
    idx = np.array([1, 0, 2, 1])
    keys = jax.vmap(run_key)(jnp.zeros(4, jnp.uint32), jnp.arange(4, dtype=jnp.uint32))
    kw = {"duration": 0.03, "save_every": 10}
    seen = []

    def spy(cfg, params, *args, **kwargs):
        seen.append(params.adjacency)
        return run_batch(cfg, params, *args, **kwargs)

    monkeypatch.setattr(auvjax.simulation, "run_batch", spy)
    got = auvjax.simulate_batch(scenario, {"adjacency": mats[idx]}, keys=keys, x64=True, **kw)
    assert isinstance(seen[0], EdgeLists) and seen[0].ff_index.shape == (4, m, got.config.edges)
    cfg = got.config
    assert cfg.edges > 0
    params, in_axes, _ = batch_params(auvjax.params_from_scenario(scenario, jnp.float64), {"adjacency": mats[idx]})
    assert not isinstance(params.adjacency, EdgeLists)
    metrics, records = run_batch(cfg, params, in_axes, keys, reducers=METRICS)
    for name, value in metrics.items():
        np.testing.assert_array_equal(got.metrics[name], np.asarray(value), err_msg=name)
    for name in ("eta", "e", "tau", "f_hat"):
        np.testing.assert_array_equal(got.records[name], np.asarray(records[name]), err_msg=name)
    # Weighted graphs: the in-degree and H are now added up as for a shared graph, not in the
    # run's vector lane of the chunk, so the runs agree with the traced graph's to rounding.
    mats = mats * np.random.default_rng(0).uniform(0.5, 2.0, mats.shape)
    got = auvjax.simulate_batch(scenario, {"adjacency": mats[idx]}, keys=keys, x64=True, **kw)
    params, in_axes, _ = batch_params(auvjax.params_from_scenario(scenario, jnp.float64), {"adjacency": mats[idx]})
    metrics, records = run_batch(cfg, params, in_axes, keys, reducers=METRICS)
    for name in ("eta", "e", "tau"):
        np.testing.assert_allclose(got.records[name], np.asarray(records[name]), rtol=1e-10, atol=1e-12, err_msg=name)


# --------------------------------------------------------------------------- sweep files

FLEET_SWEEP = """kind = "sweep"
scenario = "fleet:30"
duration = 0.1
[axes]
topology = { values = ["base"], knn = [{ k = 3 }, { k = 2, count = 3, seed = 1 }], geometric = { range = 9.0, p = 0.5, count = 2 } }
"""


def test_sweep_topology_axis_takes_the_fleet_families(tmp_path) -> None:
    path = tmp_path / "s.toml"
    path.write_text(FLEET_SWEEP)
    topo = load_sweep(path).axis("topology")
    assert list(topo.labels) == [
        "base",
        "knn-k3-000",
        "knn-k2-000",
        "knn-k2-001",
        "knn-k2-002",
        "geometric-r9-p0.5-000",
        "geometric-r9-p0.5-001",
    ]
    adj = topo.fields["adjacency"]
    np.testing.assert_array_equal(adj[1], adj[0])  # the fleet's graph: knn k = 3, seed 0, topology 0
    sc = fleet_scenario(30)
    np.testing.assert_array_equal(adj[2:5], knn_topologies(sc, 3, seed=1, k=2)[0])
    np.testing.assert_array_equal(adj[5:], geometric_topologies(sc, 2, seed=0, comm_range=9.0, p=0.5)[0])
    assert topo.attrs["knn"][1] == {"count": 3, "seed": 1, "k": 2, "links_placed": knn_topologies(sc, 3, 1, 2)[1]}


TOPOLOGY_SWEEP = """kind = "sweep"
scenario = "fleet:20"
duration = 0.02
x64 = true
[axes]
topology = { knn = { k = 2, count = 3 } }
seed = { values = [0, 1] }
"""


def test_sweep_topology_axis_of_a_large_fleet_passes_edge_lists(tmp_path) -> None:
    """A topology axis past 16 followers reaches simulate_batch as each run's edge lists (no
    (N, N) adjacency per run), one capacity for every call; the results are each graph's."""
    import jax

    from auvjax.graph import EdgeLists
    from auvjax.sweep import make_plan, open_results, run_sweep
    from auvjax.sweep.plan import chunk_inputs

    path = tmp_path / "s.toml"
    path.write_text(TOPOLOGY_SWEEP)
    sweep = load_sweep(path)
    plan = make_plan(sweep, chunk_size=4)
    group = plan.groups[0]
    batch, keys, size = chunk_inputs(sweep, group, plan.chunks[0].runs)
    assert isinstance(batch["adjacency"], EdgeLists) and batch["adjacency"].ff_index.shape == (
        size,
        20,
        3,
    )  # capacity of the base graph too
    run_sweep(sweep, tmp_path / "out", chunk_size=4)
    ds = open_results(tmp_path / "out")
    adj = sweep.axis("topology").fields["adjacency"]
    topology = np.unravel_index(np.arange(sweep.n_runs), sweep.shape)[1 + sweep.axes.index(sweep.axis("topology"))]
    runs, run_keys = [], []
    for chunk in plan.chunks:  # the same runs (every chunk's, in one call), given each run's (N, N) adjacency
        _, keys, _ = chunk_inputs(sweep, group, chunk.runs)
        runs.append(np.asarray(chunk.runs))
        run_keys.append(keys[: len(chunk.runs)])
    runs = np.concatenate(runs)
    dense = auvjax.simulate_batch(
        sweep.scenario,
        {"adjacency": adj[topology[runs]]},
        keys=jax.numpy.concatenate(run_keys),
        x64=True,
        duration=0.02,
    )
    assert len(plan.chunks) > 1 and len(runs) == sweep.n_runs
    np.testing.assert_array_equal(ds["e_peak"].values[runs], dense.metrics["e_peak"])
    assert jax.config.jax_enable_x64


def test_a_sweep_mixing_sparse_and_dense_topologies_sums_every_call_alike(tmp_path, monkeypatch) -> None:
    """One capacity for the whole sweep: a dense topology among sparse ones makes every call
    dense, whichever graphs a call holds (one compile, no chunk-dependent rounding)."""
    import auvjax.simulation

    m = 20
    dense = np.zeros((m + 3, m + 3))
    dense[:m, :m] = 1 - np.eye(m)
    dense[:m, m] = 1
    path = tmp_path / "s.toml"
    rows = ", ".join("[" + ", ".join(str(int(v)) for v in row) + "]" for row in dense)
    path.write_text(
        f'kind = "sweep"\nscenario = "fleet:{m}"\nduration = 0.01\n[topologies]\nall = [{rows}]\n'
        '[axes]\ntopology = { values = ["base", "all"] }\n'
    )
    seen = []
    real = auvjax.simulation.simulate_batch

    def spy(*args, **kwargs):
        result = real(*args, **kwargs)
        seen.append(result.config.edges)
        return result

    monkeypatch.setattr(auvjax.simulation, "simulate_batch", spy)
    from auvjax.sweep import run_sweep

    run_sweep(load_sweep(path), tmp_path / "out", chunk_size=1)
    assert seen == [0, 0]  # the base (sparse, K = 3) alone in its call, summed densely as the other


def test_the_channel_with_edge_lists_still_runs() -> None:
    """edges = K with the docs/model.md §15 channel: the channel's graph keeps its dense follower block."""
    scenario = auvjax.apply_overrides(fleet_scenario(20), ["comm.max_delay_steps=3", "comm.delay_steps=2"])
    res = auvjax.simulate_batch(scenario, seeds=np.arange(2), duration=0.01, edges=3)
    assert res.config.edges == 3 and np.all(np.isfinite(res.metrics["e_peak"]))


@pytest.mark.parametrize(
    ("axis", "expected"),
    [
        ("{ knn = { k = 0 } }", r"knn needs k \(an integer in \[1, 7\]\).* \(got k = 0\)"),
        ("{ knn = { k = 8 } }", r"\(got k = 8\)"),
        ("{ knn = { k = 2, kk = 1 } }", r"unknown key\(s\) \['kk'\]; valid here: \['count', 'seed', 'k'\]"),
        ("{ knn = { k = 2, count = 0 } }", r"knn needs k"),
        ("{ knn = { k = 2, count = 3 } }", r"all 3 topologies are the same graph .*: use count = 1"),
        ("{ knn = [{ k = 2 }, { k = 2 }] }", r"two tables give the topologies knn-k2-000"),
        ("{ geometric = { range = -1.0 } }", r"geometric needs range .* \(got range = -1.0, p = 1.0\)"),
        ("{ geometric = { range = 5.0, p = 1.5 } }", r"\(got range = 5.0, p = 1.5\)"),
        ("{ geometric = { range = 15.0, count = 2 } }", r"with p = 1 all 2 topologies are the same graph"),
        (
            "{ geometric = { range = 3.0 } }",
            r"range 3 leaves followers F\d.* without a path from a leader \(Assumption 1\); the smallest range",
        ),
    ],
)
def test_bad_fleet_families_are_refused_with_file_key_line(tmp_path, axis, expected) -> None:
    path = tmp_path / "s.toml"
    path.write_text(f'kind = "sweep"\nduration = 0.1\n[axes]\ntopology = {axis}\n')
    with pytest.raises(SweepError, match=expected) as info:
        load_sweep(path)  # the paper scenario: 5 followers and 3 leaders in general position
    message = str(info.value)
    family = "knn" if "knn" in axis else "geometric"
    assert message.startswith(f"{path}: axes.topology.{family} (line 4): ") and "\n" not in message


# --------------------------------------------------------------------------- the benchmark


@pytest.mark.slow
def test_scaling_harness_writes_its_json(tmp_path) -> None:
    from conftest import REPO_ROOT

    out = tmp_path / "s.json"
    cmd = [sys.executable, "-m", "benchmarks.scaling", "--fleet", "20", "--batch", "4", "--steps", "10"]
    cmd += ["--repeats", "2", "--devices", "1", "--flops", "--json", str(out)]
    proc = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = json.loads(out.read_text())["rows"]
    assert [r["followers"] for r in rows] == [5, 20] and rows[0]["ratio_vs_m5"] == 1.0
    assert all(r["compile_s"] > 0 and len(r["run_s_repeats"]) == 2 and r["follower_steps_per_s"] > 0 for r in rows)
    assert all(r["edges"] == 3 * r["followers"] and r["diverged"] == 0 for r in rows)
    assert rows[0]["neighbour_sums"] == "dense" and rows[1]["neighbour_sums"] == "edge lists (K = 3)"
    # Edge lists: the work per follower-step does not grow with M (dense sums grew as O(M)).
    assert 100 < rows[1]["flops_per_follower_step"] <= 1.05 * rows[0]["flops_per_follower_step"]
