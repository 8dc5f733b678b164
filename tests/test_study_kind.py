"""A study kind defined outside the package (docs/extending.md, "Adding a study kind"): declared,
registered, and run in-process as ``auvjax study tiny-kind``; the framework writes its report
skeleton and ``summary.json``, and nothing in the package is edited."""

from __future__ import annotations

import json

import numpy as np
import pytest

from auvjax.cli import main
from auvjax.study import CheckedStudy, StudyError, StudyFile, StudyKind, register_study_kind
from auvjax.study.kind import HORIZON

TINY = """kind = "study"
study = "tiny-kind"
name = "tiny"
duration = 0.05
seeds = 2
[set]
time.tail_window = 0.02
"""


def read_tiny(data, path, text) -> CheckedStudy:
    """The kind's reader (docs/extending.md): the common keys through StudyFile, one part."""
    f = StudyFile(data, path, text)  # the common keys, each checked once, one-line errors
    f.take_top(("study", "name", "description", "scenario", "set", *HORIZON, "seeds", "controllers"))
    seeds = f.seeds(2)
    part = {  # one part: a sweep-file dict
        "name": f"{f.name('tiny')}-only",
        **f.horizon(("scenario", "set", *HORIZON)),
        "common_disturbance": True,
        "controllers": f.controllers([{"law": "pndsc", "feedback": "state"}]),
        "axes": {"seed": {"count": seeds}},
    }
    study = f.study(CheckedStudy, kind="tiny-kind", name=f.name("tiny"), seeds=seeds, sweeps={"only": part})
    f.check_parts(study)  # every part checked by the sweep engine before anything runs
    return study


def summary(study, out) -> dict:
    """The kind's numbers: the median e_tail_max of each law, from the store."""
    from auvjax.sweep import open_results, to_grid

    ds = to_grid(open_results(out / "store" / "only"))
    return {
        "median_e_tail_max": {
            str(c): float(np.median(ds["e_tail_max"].sel(controller=c).values)) for c in ds["controller"].values
        }
    }


TINY_KIND = StudyKind(
    "tiny-kind",
    "a test-only kind: one part, every seed of one law",
    read_tiny,
    sections=lambda study, out: ["## Median e_tail_max", "", "(see summary.json)", ""],
    summary=summary,
)


@pytest.fixture
def registered():
    from auvjax.study import runner

    before = dict(runner._KINDS)
    register_study_kind(TINY_KIND)
    yield TINY_KIND
    runner._KINDS.clear()
    runner._KINDS.update(before)


def test_a_registered_kind_runs_from_the_cli(registered, tmp_path, capsys) -> None:
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(TINY)
    out = tmp_path / "out"
    assert main(["study", "tiny-kind", str(cfg), "--out", str(out)]) == 0
    assert "study tiny: 1 part, 2 seeds per point, 2 runs" in capsys.readouterr().out
    report = (out / "report.md").read_text()
    for line in (
        "# tiny-kind study `tiny`",
        "## What was run",
        "| only | 2 |",
        f"auvjax study tiny-kind {cfg} --out {out}",
        "## Median e_tail_max",
        "## Files",
    ):
        assert line in report, line
    got = json.loads((out / "summary.json").read_text())
    assert got["kind"] == "tiny-kind" and got["study"] == "tiny"
    assert got["median_e_tail_max"]["pndsc/state"] > 0
    assert json.loads((out / "study.json").read_text())["status"] == "complete"
    assert main(["study", "tiny-kind", str(cfg), "--out", str(out)]) == 0  # resumes: nothing to run
    assert "already complete" in capsys.readouterr().out
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.replace("seeds = 2", "seeds = 1"))
    assert main(["study", "tiny-kind", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert "seeds must be an integer >= 2" in err and "\n" not in err


def test_a_taken_name_is_refused(registered) -> None:
    with pytest.raises(StudyError, match="'tiny-kind' is registered already") as info:
        register_study_kind(TINY_KIND)
    assert "\n" not in str(info.value)
    with pytest.raises(StudyError, match="'comm' is registered already"):
        register_study_kind(StudyKind("comm", "another comm", read_tiny))
