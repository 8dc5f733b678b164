"""Stress studies (``auvjax study comm`` / ``auvjax study actuators``): the margin statistic on
series with a known answer, the study files' checks, and a tiny study of each kind end to end,
its margins recomputed here from the stored runs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from auvjax.cli import main
from auvjax.study.stress import load_stress, margin, margin_index, resamples, stress_from_dict

ROOT = Path(__file__).resolve().parents[1]

COMM = """
kind = "study"
study = "comm"
name = "tiny-comm"
duration = 1.0
seeds = 3
controllers = [{ law = "pndsc", feedback = "state" }, { law = "ndsc", feedback = "state" }]
[set]
time.tail_window = 0.2
comm.period_steps = 10
[contain]
threshold = THRESHOLD
fraction = 0.6
[stress.delay]
axis = "comm.delay_steps"
values = [0, 40, 150]
unit = "ms"
set = { comm = { max_delay_steps = 150 } }
[stress.trigger]
axis = "comm.trigger.c0"
values = [0.01, 1.0]
set = { comm = { period_steps = 1, trigger = { c0 = 0.01, c1 = 0.0, c2 = 0.0 } } }
pareto = "msg_rate"
[stats]
n_boot = 200
"""

ACTUATORS = """
kind = "study"
study = "actuators"
scenario = "thrust_limited"
duration = 1.0
seeds = 3
controllers = [{ law = "pndsc", feedback = "state" }]
[set]
time.tail_window = 0.2
gains.anti_windup = { K_zeta = 2.0, on = 0 }
[contain]
threshold = 30.0
[report]
metrics = ["e_tail_max", "sat_frac", "tau_cmd_peak"]
[stress.tau_max]
axis = "actuators.tau_max"
values = { values = [0.5, 4.0], relative = true }
margin = "smallest"
vary = { "gains.anti_windup.on" = [0, 1] }
[stats]
n_boot = 200
"""


# --- the margin on synthetic series -------------------------------------------------------


def test_margin_index_known_answers() -> None:
    ok, bad = np.ones(20, bool), np.zeros(20, bool)
    # levels least -> most stressed: pass, pass, fail, pass -> margin at level 1 (a later pass does not count)
    assert margin_index(np.stack([ok, ok, bad, ok]), 0.95) == 1
    assert margin_index(np.stack([bad, ok, ok]), 0.95) == -1  # fails at the least stressed level
    assert margin_index(np.stack([ok, ok, ok]), 0.95) == 2  # never fails: censored at the last level
    nineteen = ok.copy()
    nineteen[0] = False  # 19 of 20 = 95 % passes; 18 of 20 fails
    eighteen = nineteen.copy()
    eighteen[1] = False
    assert margin_index(np.stack([ok, nineteen, eighteen]), 0.95) == 1
    # batched over leading axes
    both = np.stack([np.stack([ok, bad, bad]), np.stack([ok, ok, bad])])
    assert margin_index(both, 0.95).tolist() == [0, 1]


def test_contained_fraction_interval_and_paired_without_data() -> None:
    from auvjax.study.stress import contained_fraction, paired

    e = contained_fraction(np.ones(100, bool), 0.95)
    assert e.value == 1.0 and e.hi == 1.0 and abs(e.lo - 0.9638) < 1e-3  # Clopper-Pearson, not [1, 1]
    assert paired(np.full(5, np.nan), np.full(5, np.nan)) is None  # every run of a level diverged
    assert paired(np.array([1.0, np.nan, 2.0]), np.array([1.5, 1.0, 2.5])).n == 2


def test_margin_interval_from_shared_resamples() -> None:
    rng = np.random.default_rng(0)
    p = np.array([1.0, 0.99, 0.97, 0.6, 0.1])  # true containment probability per level
    contained = rng.random((5, 200)) < p[:, None]
    idx = resamples(200, 500)
    m = margin(contained, 0.95, idx, 0.95)
    assert m.index == margin_index(contained, 0.95)
    assert m.lo <= m.index <= m.hi and 1 <= m.lo and m.hi <= 2  # 0.6 and 0.1 never pass; 0.97 passes mostly
    assert m.replicates.shape == (500,) and not m.censored
    assert np.array_equal(idx, resamples(200, 500))  # one fixed resample, shared by every line


# --- study files ----------------------------------------------------------------------------


def test_shipped_stress_files_are_valid() -> None:
    comm = load_stress(ROOT / "sweeps" / "study" / "comm.toml", "comm")
    assert set(comm.stresses) == {"delay", "loss", "trigger"} and comm.seeds >= 100
    assert comm.stresses["trigger"].pareto == "msg_rate" and comm.stresses["loss"].vary == "comm.loss.p_gb"
    assert {c.label for c in comm.sweep("delay").controllers} == {"pndsc/state", "ndsc/state", "pndsc/output"}
    act = load_stress(ROOT / "sweeps" / "study" / "actuators.toml", "actuators")
    assert not act.stresses["tau_max"].largest and act.stresses["tau_max"].vary == "gains.anti_windup.on"


@pytest.mark.parametrize(
    "edit, message",
    [
        ({"stress": {"d": {"axis": "comm.delay_steps"}}}, "needs axis = 'SCENARIO.KEY' and values"),
        ({"stress": {"d": {"axis": "comm.delay_steps", "values": [0, 5], "margin": "up"}}}, "margin is 'largest' or"),
        ({"stress": {"d": {"axis": "comm.delay_steps", "values": [5]}}}, "at least 2 levels"),
        (
            {"stress": {"d": {"axis": "comm.delay_steps", "values": [0, 5], "vary": {"comm.delay_steps": [1]}}}},
            "the vary axis must be another scenario key",
        ),
        ({"contain": {"threshold": -1}}, "threshold must be a number > 0"),
        ({"contain": {"fraction": 1.5}}, "fraction must be a number in (0, 1]"),
        ({"report": {"metrics": ["nope"]}}, "unknown metric 'nope'"),
        (
            {"stress": {"d": {"axis": "comm.delay_steps", "values": [0, 5], "vary": {"a": [0], "b": [1]}}}},
            "at most one",
        ),
        ({"study": "actuators"}, "not a 'comm' one: run it with `auvjax study actuators`"),
        ({"seeds": 1}, "seeds must be an integer >= 2"),
        ({"stress": {"d": {"axis": "comm.delay_steps", "values": [-5, 0]}}}, "comm.delay_steps"),
    ],
)
def test_bad_stress_files_are_refused(edit, message) -> None:
    from auvjax.study import StudyError

    data = {
        "study": "comm",
        "seeds": 3,
        "set": {"comm": {"max_delay_steps": 10}},
        "stress": {"d": {"axis": "comm.delay_steps", "values": [0, 5]}},
    }
    data.update(edit)
    with pytest.raises(StudyError, match=None) as exc:
        stress_from_dict(data, "comm")
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_wrong_study_command_is_one_line_exit_2(tmp_path, capsys) -> None:
    cfg = tmp_path / "a.toml"
    cfg.write_text(ACTUATORS)
    assert main(["study", "comm", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "auvjax study actuators" in err and "\n" not in err
    typo = tmp_path / "typo.toml"
    typo.write_text(COMM.replace('study = "comm"', 'study = "com"').replace("THRESHOLD", "1.0"))
    assert main(["study", "comm", str(typo), "--out", str(tmp_path / "o")]) == 2
    assert "unknown study kind; valid: comm, actuators" in capsys.readouterr().err
    bound = ROOT / "sweeps" / "study" / "ultimate_bound.toml"
    assert main(["study", "comm", str(bound), "--out", str(tmp_path / "o")]) == 2
    assert "auvjax study ultimate-bound" in capsys.readouterr().err
    shipped = ROOT / "sweeps" / "study" / "comm.toml"
    assert main(["sweep", str(shipped), "--out", str(tmp_path / "o")]) == 2
    assert f"run it with `auvjax study comm {shipped} --out DIR`" in capsys.readouterr().err


# --- end to end -----------------------------------------------------------------------------


def _recomputed_margin(results: Path, axis: str, controller: str, threshold: float, fraction: float, largest: bool):
    """The margin of one controller straight from the stored runs (module docstring of stress)."""
    from auvjax.sweep import open_results, to_grid

    ds = to_grid(open_results(results))
    y = ds["e_tail_max"].sel(controller=controller).transpose(axis, "seed").values
    levels = ds[axis].values
    order = np.argsort(levels) if largest else np.argsort(levels)[::-1]
    last = None
    for j in order:
        if np.mean(np.isfinite(y[j]) & (y[j] < threshold)) < fraction:
            break
        last = float(levels[j])
    return last


@pytest.fixture(scope="module")
def comm_study(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("comm-study")
    cfg = root / "comm.toml"
    cfg.write_text(COMM.replace("THRESHOLD", "1.0"))
    out = root / "out"
    assert main(["study", "comm", str(cfg), "--out", str(out)]) == 0
    return cfg, out


def test_comm_study_report_and_margins(comm_study) -> None:
    cfg, out = comm_study
    report = (out / "report.md").read_text()
    for heading in (
        "## What was run",
        "## Margins",
        "## comm.delay_steps",
        "### Laws compared",
        "### Which law degrades",
    ):
        assert heading in report, heading
    assert "### Pareto front: msg_rate against e_tail_max" in report and "### Margins compared" in report
    assert f"auvjax study comm {cfg} --out {out}" in report
    for png in ("stress_delay.png", "stress_trigger.png", "pareto_trigger.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG" and f"({png})" in report
    summary = json.loads((out / "summary.json").read_text())
    margins = set()
    for part, axis in (("delay", "comm.delay_steps"), ("trigger", "comm.trigger.c0")):
        for cell in summary["stresses"][part]["cells"]:
            got = cell["margin"]["value"]
            want = _recomputed_margin(out / "store" / part, axis, cell["controller"], 1.0, 0.6, True)
            assert got == want, (part, cell["controller"])
            margins.add((part, cell["controller"], got))
            lo, hi = cell["margin"]["lo"], cell["margin"]["hi"]
            assert (lo is None or got is None or lo <= got) and (hi is None or got is None or got <= hi)
    # e_tail_max over [0.8, 1] s: PNDSC 0.75 / 1.4 / 3.3 m at 0 / 40 / 150 ms, NDSC 0.31 / 0.39 / 2.1 m
    assert ("delay", "pndsc/state", 0.0) in margins and ("delay", "ndsc/state", 40.0) in margins
    front = [p for p in summary["stresses"]["trigger"]["pareto"] if p["front"]]
    assert front and all(p["x"]["value"] > 0 for p in front)
    rates = {
        p["level"]: p["x"]["value"] for p in summary["stresses"]["trigger"]["pareto"] if p["cell"] == "pndsc/state"
    }
    assert rates[1.0] < rates[0.01]  # a higher threshold sends fewer messages


def test_comm_study_rerun_rewrites_nothing(comm_study, capsys) -> None:
    cfg, out = comm_study
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.is_file()}
    assert main(["study", "comm", str(cfg), "--out", str(out)]) == 0
    assert "already complete" in capsys.readouterr().out
    assert before == {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.is_file()}


def test_actuators_study_compares_anti_windup(tmp_path) -> None:
    cfg = tmp_path / "act.toml"
    cfg.write_text(ACTUATORS)
    out = tmp_path / "out"
    assert main(["study", "actuators", str(cfg), "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    assert "### Variants compared (gains.anti_windup.on)" in report and "sat_frac median" in report
    summary = json.loads((out / "summary.json").read_text())["stresses"]["tau_max"]
    assert summary["levels"] == [4.0, 0.5]  # least to most stressed: the large thruster first
    cells = summary["cells"]
    assert [c["variant"] for c in cells] == ["gains.anti_windup.on = 0", "gains.anti_windup.on = 1"]
    sat = [c["median"]["sat_frac"] for c in cells]
    assert all(s[1]["value"] >= s[0]["value"] for s in sat)  # the smaller thruster saturates at least as often


def test_ultimate_bound_study_takes_the_new_axes() -> None:
    """docs/model.md §15/§16 axes in the ultimate-bound study: checked, and the suprema pass gets their values."""
    from auvjax.study import study_from_dict
    from auvjax.study.runner import sup_points

    study = study_from_dict(
        {
            "scenario": "thrust_limited",
            "duration": 0.2,
            "seeds": 2,
            "set": {"comm": {"max_delay_steps": 20}, "gains": {"anti_windup": {"K_zeta": 2.0}}},
            "axes": {
                "actuators.tau_max": {"values": [0.5, 2.0], "relative": True},
                "gains.anti_windup.on": [0, 1],  # acts: the scenario has anti-windup
                "comm.delay_steps": [0, 20],
            },
            "fit": {"axes": []},
            "bound": {"sup_seeds": 1},
        }
    )
    fields, points = sup_points(study)
    assert len(points) == 6
    np.testing.assert_array_equal(fields["actuators.tau_max"][:2, 0], [[270, 150, 75], [1080, 600, 300]])
    np.testing.assert_array_equal(fields["actuators.tau_max"][2:, 0], [[540, 300, 150]] * 4)  # base elsewhere
    assert fields["comm.delay_steps"].shape[0] == 6 and fields["comm.delay_steps"][5].max() == 20
