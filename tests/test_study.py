"""A tiny ultimate-bound study end to end: runs, resumes, and writes a report with every section."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from auvjax.cli import main
from auvjax.study import load_study
from auvjax.study.report import SECTIONS

TINY = """
name = "tiny"
description = "CI-sized study"
duration = 0.3
seeds = 4
[set]
time.tail_window = 0.1
[axes]
k1 = [4.0, 5.0, 8.0]
[bound]
sup_seeds = 2
[compare]
controllers = [{ law = "pndsc", feedback = "state" }, { law = "ndsc", feedback = "state" }]
[stats]
n_boot = 200
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("study")
    cfg = root / "tiny.toml"
    cfg.write_text(TINY)
    out = root / "out"
    assert main(["study", "ultimate-bound", str(cfg), "--out", str(out)]) == 0
    return cfg, out


def test_report_has_every_section_and_the_numbers(tiny) -> None:
    cfg, out = tiny
    report = (out / "report.md").read_text()
    positions = [report.find(s) for s in SECTIONS]
    assert all(p >= 0 for p in positions), [s for s, p in zip(SECTIONS, positions) if p < 0]
    assert positions == sorted(positions)
    assert f"auvjax study ultimate-bound {cfg} --out {out}" in report
    for png in ("axis_k1.png", "bound_ratio.png", "laws_compared.png"):
        assert (out / png).read_bytes()[:4] == b"\x89PNG"
        assert f"({png})" in report
    assert "slope" in report and "ndsc/state" in report
    summary = json.loads((out / "summary.json").read_text())
    points = summary["axes"]["k1"]["points"]
    assert len(points) == 3
    med = [p["e_tail_max"]["median"]["value"] for p in points]
    assert all(m > 0 for m in med)
    assert med[0] > med[2]  # a larger k1 contracts faster
    # Theorem 1: axiswise form holds with k1 > 3 d_i/2 = 3, the literal form fails at the paper's k2, xi.
    assert all(p["bounds"]["axiswise/all"]["feasible"] for p in points)
    assert not any(p["bounds"]["scalar/all"]["feasible"] for p in points)
    assert all(p["bounds"]["axiswise/all"]["bound"] > p["e_tail_max"]["q95"]["value"] for p in points)
    fit = summary["axes"]["k1"]["fits"]["0.5"]
    assert fit["slope"] < 0 and fit["ci_boot"][0] <= fit["slope"] <= fit["ci_boot"][1]
    nn = next(c for c in summary["compare"] if c["metric"] == "nn_err_transient_max")
    assert (
        nn["ratio"][0] > 10 and nn["frac_greater"] == 1.0
    )  # docs/model.md §13: NDSC's transient NN error is far larger


def test_store_is_the_sweep_engine_store(tiny) -> None:
    import xarray as xr

    from auvjax.sweep import open_results

    _, out = tiny
    ds = open_results(out / "store" / "k1")
    assert ds.sizes["run"] == 12 and set(np.unique(ds["k1"].values)) == {4.0, 5.0, 8.0}
    with xr.open_dataset(out / "store" / "suprema.nc", engine="h5netcdf") as sup:
        assert sup.sizes["point"] == 3 and sup.sizes["seed"] == 2
        assert float(sup["filter_err_sup"].min()) > 0
        # the suprema pass re-ran the stored runs: same e_tail_max for the same (point, seed)
        stored = ds["e_tail_max"].values.reshape(3, 4)[:, :2]
        np.testing.assert_allclose(sup["e_tail_max"].values, stored, rtol=1e-6)


def test_rerun_resumes_and_report_only(tiny, capsys) -> None:
    cfg, out = tiny
    before = (out / "summary.json").read_text()
    assert main(["study", "ultimate-bound", str(cfg), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert re.search(
        r"already complete: .*results.nc \(nothing rewritten\)", text
    )  # finished stores are read, not rewritten
    assert "suprema: " in text and "skipped" in text
    assert (out / "summary.json").read_text() == before
    assert main(["study", "ultimate-bound", str(cfg), "--out", str(out), "--report-only"]) == 0
    assert (out / "summary.json").read_text() == before


def test_bad_study_files_are_one_line_exit_2(tiny, tmp_path, capsys) -> None:
    _cfg, out = tiny
    cases = {
        "seeds = 1\n[axes]\nk1 = [4.0]\n": "seeds",
        "[axes]\nk1 = [4.0]\n[bound]\nsup_seeds = 500\n": "sup_seeds",
        "bogus = 1\n[axes]\nk1 = [4.0]\n": "unknown key",
        "[axes]\nk9 = [4.0]\n": "unknown axis",
        "[axes]\nseed = { count = 3 }\n": "implicit",
    }
    for text, needle in cases.items():
        bad = tmp_path / "bad.toml"
        bad.write_text(text)
        assert main(["study", "ultimate-bound", str(bad), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and needle in err, err
    other = tmp_path / "other.toml"
    other.write_text(TINY.replace("seeds = 4", "seeds = 5"))
    assert main(["study", "ultimate-bound", str(other), "--out", str(out)]) == 2
    assert "different study" in capsys.readouterr().err
    assert main(["study", "ultimate-bound", str(tmp_path / "missing.toml"), "--out", str(out)]) == 2


def test_shipped_study_file_is_valid() -> None:
    root = Path(__file__).resolve().parents[1]
    study = load_study(root / "sweeps" / "study" / "ultimate_bound.toml")
    assert study.seeds >= 100
    assert set(study.axes) >= {"k1", "xi_gain", "Gamma", "kappa", "gamma_filter", "td_steps", "topology"}
    assert {"k1", "gamma_filter"} <= set(study.fit_axes)
