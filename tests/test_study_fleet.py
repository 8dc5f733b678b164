"""The fleet-size study (``auvjax study fleet``): a tiny study end to end, its numbers recomputed
from the stored runs, and the file checks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from auvjax.cli import main
from auvjax.study.config import StudyError
from auvjax.study.fleet import fleet_from_dict

TINY = """kind = "study"
study = "fleet"
name = "tiny"
fleet = [4, 18]
k = 2
duration = 0.04
seeds = 3
seed = 7
[set]
"time.tail_window" = 0.02
[contain]
threshold = 5.0
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("fleet")
    path = root / "tiny.toml"
    path.write_text(TINY)
    out = root / "out"
    assert main(["study", "fleet", str(path), "--out", str(out), "--compile-cache", "off"]) == 0
    return path, out


def test_tiny_fleet_study_reports_what_its_store_holds(tiny) -> None:
    from auvjax.sweep import open_results, to_grid

    path, out = tiny
    summary = json.loads((out / "summary.json").read_text())
    rows = summary["rows"]
    assert [(r["controller"], r["followers"]) for r in rows] == [
        ("pndsc/state", 4),
        ("ndsc/state", 4),
        ("pndsc/state", 18),
        ("ndsc/state", 18),
    ]
    for r in rows:
        ds = to_grid(open_results(out / "store" / f"M{r['followers']}"))
        y = np.asarray(ds["e_tail_max"].sel(controller=r["controller"]).values, float)
        assert y.shape == (3,)
        assert r["contained_fraction"]["value"] == pytest.approx(np.mean(np.isfinite(y) & (y < 5.0)))
        assert r["median"]["e_tail_max"]["value"] == pytest.approx(np.median(y))
        assert r["q95"]["e_tail_max"]["lo"] <= r["q95"]["e_tail_max"]["value"] <= r["q95"]["e_tail_max"]["hi"]
    report = (out / "report.md").read_text()
    assert "| pndsc/state | 18 |" in report and "fleet_size.png" in report and (out / "fleet_size.png").is_file()
    assert "not settled" in report  # 40 ms is too short to settle: settle_time is the last step
    # the same command again rewrites nothing
    before = (out / "report.md").stat().st_mtime_ns
    assert main(["study", "fleet", str(path), "--out", str(out), "--compile-cache", "off"]) == 0
    assert (out / "report.md").stat().st_mtime_ns == before


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"fleet": []}, r"fleet must be a non-empty list"),
        ({"fleet": [5, 5]}, r"fleet sizes must be distinct and >= 1"),
        ({"seeds": 1}, r"seeds must be an integer >= 2"),
        ({"colour": 1}, r"unknown key"),
        ({"contain": {"metric": "nope"}}, r"unknown metric 'nope'"),
        ({"report": {"metric": ["e_tail_max"]}}, r"unknown key 'metric' in \[report\]"),
    ],
)
def test_bad_fleet_study_files_are_one_line_errors(change, match) -> None:
    data = {"kind": "study", "study": "fleet", "fleet": [5], "duration": 0.01, "seeds": 2, **change}
    with pytest.raises(StudyError, match=match) as info:
        fleet_from_dict(data, path="f.toml")
    assert "\n" not in str(info.value)


def test_fleet_files_and_commands_are_matched(tmp_path, capsys) -> None:
    path = tmp_path / "f.toml"
    path.write_text(TINY)
    assert main(["study", "comm", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "run it with `auvjax study fleet" in capsys.readouterr().err
    other = tmp_path / "comm.toml"
    other.write_text('kind = "study"\nstudy = "comm"\nseeds = 2\n')
    assert main(["study", "fleet", str(other), "--out", str(tmp_path / "o2")]) == 2
    err = capsys.readouterr().err
    assert "is not a fleet-size study file" in err and "auvjax study comm" in err
