"""Sweep files: parsing, axes, random topology families, plans and located errors.

Nothing here runs a simulation.
"""

from __future__ import annotations

import numpy as np
import pytest

import auvjax
from auvjax.disturbance import run_key
from auvjax.graph import containment_matrix, unreachable_followers
from auvjax.params import get_field, params_from_scenario, sweepable
from auvjax.sweep import AXIS_NAMES, SweepError, load_sweep, make_plan
from auvjax.sweep.fields import base_value
from auvjax.sweep.plan import chunk_inputs, plan_from_record
from auvjax.sweep.topology import parse_edges, random_topologies

BASIC = """
name = "basic"
duration = 0.1
seed = 4
[axes]
k1 = { linspace = [2.0, 8.0, 4] }
xi_gain = { values = [0.5, 1.0], relative = true }
K1_observer = [[20.0, 21.0, 22.0]]
model_scale = [1.0, [1.0, 1.1, 1.2, 1.3, 1.4]]
topology = { values = ["base", "ring"], random = { count = 3, seed = 9, p = 0.4 } }
[topologies]
ring = "F1<-L6; F2<-F1; F3<-F2; F4<-F3; F5<-F4"
"""


def _write(tmp_path, text: str, name: str = "s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_parse_axes(tmp_path) -> None:
    s = load_sweep(_write(tmp_path, BASIC))
    assert s.dims == ("controller", "k1", "xi_gain", "K1_observer", "model_scale", "topology")
    assert s.shape == (1, 4, 2, 1, 2, 5) and s.n_runs == 80
    assert s.n_steps == 100 and s.seed == 4
    np.testing.assert_allclose(s.axis("k1").labels, [2, 4, 6, 8])
    np.testing.assert_allclose(s.axis("k1").fields["k1"][1], np.full((5, 3), 4.0))
    # relative: entries multiply the paper's (2000, 2500, 800), labels are the factors
    np.testing.assert_allclose(s.axis("xi_gain").fields["xi_gain"][0], np.tile([1000, 1250, 400], (5, 1)))
    np.testing.assert_allclose(s.axis("xi_gain").labels, [0.5, 1.0])
    # a 3-vector entry is per axis, labelled by index with the values kept in attrs
    np.testing.assert_allclose(s.axis("K1_observer").fields["K1_observer"][0], np.tile([20, 21, 22], (5, 1)))
    assert s.axis("K1_observer").attrs["values"] == [[20.0, 21.0, 22.0]]
    # model_scale multiplies each follower's mass and damping
    ms = s.axis("model_scale")
    np.testing.assert_allclose(ms.fields["model.mass"][1][4], 1.4 * np.array([200.0, 250.0, 80.0]))
    np.testing.assert_allclose(ms.fields["model.damping_quadratic"][0], np.tile([100.0, 200.0, 100.0], (5, 1)))
    topo = s.axis("topology")
    assert list(topo.labels) == ["base", "ring", "random-000", "random-001", "random-002"]
    np.testing.assert_array_equal(topo.fields["adjacency"][0], np.asarray(s.scenario["adjacency"]))
    assert topo.fields["adjacency"][1][1, 0] == 1 and topo.fields["adjacency"][1][0, 5] == 1


def test_base_values_match_params_from_scenario(paper) -> None:
    """Every sweepable field, with the channel and thruster limits on too (their keys are fields)."""
    paper = auvjax.apply_overrides(
        paper,
        ["comm.delay_steps=3", "comm.max_delay_steps=5", "comm.period_steps=2", "actuators.tau_max=[500, 400, 100]"],
    )
    params = params_from_scenario(paper)
    fields = sweepable(params)
    assert "comm.delay_steps" in fields and "actuators.tau_max" in fields
    for field in fields:
        value = get_field(params, field)
        np.testing.assert_allclose(base_value(paper, field), np.asarray(value), rtol=1e-6, err_msg=field)
        assert base_value(paper, field).shape == np.shape(value), field


def test_random_topologies_reproducible_and_assumption_1() -> None:
    a = random_topologies(5, 3, 40, seed=11, p=0.25, p_leader=0.15)
    b = random_topologies(5, 3, 40, seed=11, p=0.25, p_leader=0.15)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(random_topologies(5, 3, 10, seed=11, p=0.25, p_leader=0.15), a[:10])  # prefix-stable
    assert not np.array_equal(random_topologies(5, 3, 40, seed=12, p=0.25, p_leader=0.15), a)
    assert len({g.tobytes() for g in a}) > 30  # a family, not one graph
    for g in a:
        assert unreachable_followers(g, 5) == []
        assert np.all(g[5:] == 0) and np.all(np.diag(g) == 0) and np.all(g[:5].sum(1) > 0)
        h = containment_matrix(g, 5)  # Lemma 1: non-negative rows summing to 1
        np.testing.assert_allclose(h.sum(1), 1.0, atol=1e-12)
        assert np.all(h >= -1e-12)
    with pytest.raises(ValueError, match="raise them"):
        random_topologies(5, 3, 1, seed=0, p=1e-4)


def test_edge_list_matches_paper(paper) -> None:
    paper_edges = "F1<-L6,F2; F2<-L7,F3; F3<-L8,F4; F4<-F1,F5; F5<-F3,F4"
    np.testing.assert_array_equal(parse_edges(paper_edges, 5, 8), np.asarray(paper["adjacency"], float))
    with pytest.raises(ValueError, match="leader"):
        parse_edges("L6<-F1", 5, 8)


def test_plan_groups_chunks_and_keys(tmp_path) -> None:
    text = """
duration = 0.1
seed = 7
[[controllers]]
law = "pndsc"
[[controllers]]
law = "ndsc"
[save]
every = 10
runs = 5
[axes]
td_steps = [1, 3]
k1 = { linspace = [1.0, 5.0, 5] }
"""
    s = load_sweep(_write(tmp_path, text))
    plan = make_plan(s, chunk_size=2)
    # controller x td_steps x (saved or not) groups, each run in exactly one chunk
    labels = [(g.controller.label, g.td_capacity, g.save_every) for g in plan.groups]
    assert len(labels) == len(set(labels)) == 8
    runs = np.sort(np.concatenate([c.runs for c in plan.chunks]))
    np.testing.assert_array_equal(runs, np.arange(s.n_runs))
    for g in plan.groups:
        multi = np.unravel_index(g.runs, s.shape)
        assert np.all(s.axis("td_steps").labels[multi[1]] == g.td_capacity)
        assert np.all((g.runs % 5 == 0) == (g.save_every == 10))
    assert plan_from_record(s, plan.record()).record() == plan.record()
    # padding: calls have the group's chunk size rounded up to the device count
    group = plan.groups[0]
    batch, keys, size = chunk_inputs(s, group, group.runs[:1], n_devices=2)
    assert size == 2 and keys.shape == (2, 2) and batch["k1"].shape == (2, 5, 3)
    # a run's key depends only on (seed, run index), never on its chunk
    _, keys_a, _ = chunk_inputs(s, group, group.runs[1:2])
    np.testing.assert_array_equal(np.asarray(keys_a)[0], np.asarray(run_key(7, int(group.runs[1]))))


def test_common_disturbance_pairs_replicates(tmp_path) -> None:
    text = "common_disturbance = true\nseed = 3\n[axes]\nk1 = [1.0, 2.0]\nseed = { count = 3 }\n"
    s = load_sweep(_write(tmp_path, text))
    plan = make_plan(s)
    _, keys, _ = chunk_inputs(s, plan.groups[0], plan.groups[0].runs)
    keys = np.asarray(keys)
    np.testing.assert_array_equal(keys[:3], keys[3:])  # same replicate, other k1: same realisation
    np.testing.assert_array_equal(keys[2], np.asarray(run_key(3, 2)))
    assert len({k.tobytes() for k in keys[:3]}) == 3


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("seed = 1\n[axes]\nk1 = = 2.0\n", r"s\.toml: invalid TOML: .*line 3"),
        (
            "[axes]\nfoo = [1.0]\n",
            r"axes\.foo \(line 2\): unknown axis 'foo'; valid axes: \[.*'topology'.*'k1'.*'model\.mass'",
        ),
        ("[axes]\nk1 = []\n", r"axes\.k1 \(line 2\): the axis is empty"),
        ("seed = 1\n[axes]\nk1 = { linspace = [1.0, 2.0, 0] }\n", r"axes\.k1 \(line 3\): the axis is empty"),
        ("[axes]\nk1 = [1.0, -2.0]\n", r"axes\.k1 \(line 2\): k1: values must be > 0"),
        ("[axes]\nGamma = [0.0]\n", r"axes\.Gamma \(line 2\): Gamma: values must be > 0"),
        ("[axes]\nkappa = [0.5, 1.0]\n", r"axes\.kappa \(line 2\): kappa: values must lie in \[0, 1\)"),
        ("[axes]\ntd_steps = [0, 2]\n", r"axes\.td_steps \(line 2\): td_steps entries must be integers >= 1"),
        ("[axes]\ndist_std = [-1.0]\n", r"axes\.dist_std \(line 2\): dist_std: values must be >= 0"),
        ("[axes]\nmodel_scale = [0.0]\n", r"axes\.model_scale \(line 2\): model_scale factors must be > 0"),
        (
            '[axes]\ntopology = ["bad"]\n[topologies]\nbad = "F1<-L6; F2<-F3; F3<-F2; F4<-F1; F5<-F4"\n',
            r"topologies\.bad \(line 4\): invalid topology: Assumption 1 violated: followers F2, F3 have no directed path",
        ),
        ('[axes]\ntopology = ["nope"]\n', r"unknown topology 'nope'; valid names: \['base'\]"),
        ("[axes]\nadjacency = [1.0]\n", r"unknown axis 'adjacency' \(sweep graphs with the 'topology' axis\)"),
        ("durations = 1.0\n[axes]\nk1 = [1.0]\n", r"durations \(line 1\): unknown key\(s\) \['durations'\]"),
        ("dt = -1.0\n[axes]\nk1 = [1.0]\n", r"dt \(line 1\): dt must be a number > 0 \(got -1\.0\)"),
        ('law = "pid"\n[axes]\nk1 = [1.0]\n', r"law \(line 1\): pid/state: unknown law 'pid'"),
        ('law = "ndsc"\nfeedback = "output"\n[axes]\nk1 = [1.0]\n', r"output feedback exists for law 'pndsc' only"),
        ("duration = 1.0\n", r"a sweep needs an \[axes\] table"),
        (
            "[set]\ngains.kappa = 1.5\n[axes]\nk1 = [1.0]\n",
            r"set \(line 1\): invalid scenario: gains\.kappa must lie in \[0, 1\)",
        ),
        ("[axes]\nk1 = { linspace = [1.0, 2.0] }\n", r"linspace must be \[start, stop, count\]"),
        (
            '[axes]\nmodel_scale = [1.0]\n"model.mass" = [100.0]\n',
            r"sets model\.mass, which axis 'model_scale' already sets",
        ),
        ('[axes]\nk1 = { values = [1.0], also = ["k2"] }\n', r"axes\.k1\.also \(line 2\): .*needs relative = true"),
        (
            '[axes]\nk1 = { values = [1.0], relative = true, also = ["nope"] }\n',
            r"also lists other fields scaled by the same factors",
        ),
    ],
)
def test_bad_sweep_files_are_refused_with_file_key_line(tmp_path, text: str, expected: str) -> None:
    with pytest.raises(SweepError, match=expected) as info:
        load_sweep(_write(tmp_path, text))
    assert str(tmp_path / "s.toml") in str(info.value)
    assert "\n" not in str(info.value)


def test_axis_names_are_documented() -> None:
    assert "topology" in AXIS_NAMES and "seed" in AXIS_NAMES and "model_scale" in AXIS_NAMES
    assert "adjacency" not in AXIS_NAMES and "xi_gain" in AXIS_NAMES


def test_shipped_sweeps_parse() -> None:
    from conftest import REPO_ROOT

    names = ("paper_gains", "topologies", "monte_carlo", "laws")
    sizes = {name: load_sweep(REPO_ROOT / "sweeps" / "sweep" / f"{name}.toml") for name in names}
    pg = sizes["paper_gains"]
    assert pg.n_runs >= 1000 and {"k1", "Gamma", "kappa", "xi_gain"} <= set(pg.dims) and pg.duration == 100.0
    paper = auvjax.paper_scenario()["gains"]
    assert 5.0 in pg.axis("k1").labels and paper["Gamma"] in pg.axis("Gamma").labels
    assert paper["kappa"] in pg.axis("kappa").labels and 1.0 in pg.axis("xi_gain").labels
    topo = sizes["topologies"]
    assert sum(lbl.startswith("random") for lbl in topo.axis("topology").labels) >= 100 and topo.axis("seed").size > 1
    assert sizes["monte_carlo"].axis("seed").size >= 1000
    assert [c.label for c in sizes["laws"].controllers] == ["pndsc/state", "ndsc/state", "pndsc/output"]


def test_relative_axis_scales_other_fields_too(tmp_path) -> None:
    text = (
        'scenario = "thrust_limited"\n[axes]\n'
        '"actuators.tau_max" = { values = [0.5, 2.0], relative = true, also = ["actuators.rate_max"] }\n'
    )
    ax = load_sweep(_write(tmp_path, text)).axis("actuators.tau_max")
    assert ax.attrs["also"] == ["actuators.rate_max"]
    np.testing.assert_array_equal(ax.fields["actuators.tau_max"][:, 0], [[270, 150, 75], [1080, 600, 300]])
    np.testing.assert_array_equal(ax.fields["actuators.rate_max"][:, 0], [[540, 300, 150], [2160, 1200, 600]])


@pytest.mark.parametrize(
    ("head", "axis", "expected"),
    [
        ("comm.max_delay_steps = 2", '"comm.loss.p" = [0.1, 0.5]', r"comm\.loss\.p is the Bernoulli loss probability"),
        (
            'comm.loss = { model = "bernoulli", p = 0.1 }',
            '"comm.loss.p_gb" = [0.1, 0.5]',
            r"Gilbert-Elliott loss chain, and the scenario's loss model is 'bernoulli'",
        ),
        (
            "comm.max_delay_steps = 2",
            '"comm.trigger.c0" = [0.01, 0.1]',
            r"event trigger, which is off: .*comm\.trigger",
        ),
        (
            "comm.max_delay_steps = 2",
            '"comm.acoustic.sound_speed" = [1400.0, 1500.0]',
            r"acoustic delays, which are off: .*comm\.acoustic",
        ),
        ("comm.max_delay_steps = 2", '"switching.dwell_s" = [1.0, 2.0]', r"switching topologies, which are off"),
        ("actuators.tau_max = 540", '"gains.anti_windup.K_zeta" = [1.0, 2.0]', r"anti-windup, which is off"),
        (
            "actuators.tau_max = 540",
            '"actuators.rate_max" = { values = [1.0, 2.0], relative = true, also = ["gains.anti_windup.K_zeta"] }',
            r"axes\.actuators\.rate_max\.also.*scales a field that changes nothing: .*anti-windup",
        ),
    ],
)
def test_an_axis_that_changes_nothing_is_refused(tmp_path, head: str, axis: str, expected: str) -> None:
    """An axis over a parameter of a part of the model the scenario switches off (every run would be
    the same) is refused in one line naming the table to add; the same for a Python batch."""
    path = _write(tmp_path, f"duration = 0.1\n[set]\n{head}\n[axes]\n{axis}\n")
    with pytest.raises(SweepError, match=expected) as exc:
        load_sweep(path)
    assert "\n" not in str(exc.value) and "changes nothing" in str(exc.value)


def test_a_batch_over_a_field_that_changes_nothing_is_refused() -> None:
    sc = auvjax.apply_overrides(auvjax.paper_scenario(), ["comm.max_delay_steps=2"])
    with pytest.raises(auvjax.ScenarioError, match=r"batch over a field that changes nothing: comm\.trigger\.c0"):
        auvjax.simulate_batch(sc, {"comm.trigger.c0": np.array([0.01, 0.1])}, duration=0.01)


def test_set_reaches_a_quoted_axis_name(tmp_path) -> None:
    """``--set 'axes."comm.delay_steps"=[...]'``: a key part in quotes, as TOML writes a dotted axis name."""
    from auvjax.configkind import parse_sets

    assert parse_sets(['axes."comm.delay_steps"=[0, 5]'], ValueError) == [(["axes", "comm.delay_steps"], [0, 5])]
    path = _write(tmp_path, 'duration = 0.1\n[set]\ncomm.max_delay_steps = 5\n[axes]\n"comm.delay_steps" = [0, 1]\n')
    sweep = load_sweep(path, ('axes."comm.delay_steps"=[0, 2, 5]',))
    assert sweep.axes[0].size == 3
