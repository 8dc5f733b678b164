"""Running sweeps in-process: equal to the runs done one by one, independent of chunking,
diverged runs kept, the store, the manifest, refusal of another sweep's folder, the report.

Tiny horizons (0.1 s), float64.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
from conftest import rel_err

import auvjax
from auvjax.disturbance import run_key
from auvjax.sweep import SweepError, load_sweep, make_report, open_records, open_results, run_sweep, to_grid

TOL = 1e-12

#: 16 runs: Gamma (1e9 diverges within milliseconds) x relative xi x topology x model_scale;
#: records of every 5th run (runs 0, 5, 10, 15), so two groups (saved / not saved).
MIXED = """
name = "mixed"
duration = 0.1
seed = 5
x64 = true
[save]
every = 10
runs = 5
[axes]
Gamma = [1e4, 1e9]
xi_gain = { values = [1.0, 2.0], relative = true }
topology = { values = ["base"], random = { count = 1, seed = 3, p = 0.35 } }
model_scale = [1.0, [0.8, 0.9, 1.0, 1.1, 1.3]]
"""


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    root = tmp_path_factory.mktemp("mixed")
    path = root / "mixed.toml"
    path.write_text(MIXED)
    sweep = load_sweep(path)
    run = run_sweep(sweep, root / "out", chunk_size=3)
    return sweep, root / "out", run


def _alone(sweep, r: int, save_every: int = 0) -> auvjax.Result:
    """Run ``r`` of ``sweep`` done alone with ``simulate_batch``, from scenario overrides."""
    multi = dict(zip(sweep.dims, np.unravel_index(r, sweep.shape)))
    g, x, t, m = (sweep.axis(n) for n in ("Gamma", "xi_gain", "topology", "model_scale"))
    scale = m.fields["model.mass"][multi["model_scale"]] / np.array([200.0, 250.0, 80.0])
    overrides = [
        f"gains.Gamma={g.labels[multi['Gamma']]}",
        f"gains.xi={(x.labels[multi['xi_gain']] * np.array([2000.0, 2500.0, 800.0])).tolist()}",
        f"adjacency={t.fields['adjacency'][multi['topology']].tolist()}",
        f"model.m={(scale * np.array([200.0, 250.0, 80.0])).tolist()}",
        f"model.damping_linear={(scale * np.array([70.0, 100.0, 50.0])).tolist()}",
        f"model.damping_quadratic={(scale * np.array([100.0, 200.0, 100.0])).tolist()}",
    ]
    scenario = auvjax.apply_overrides(auvjax.paper_scenario(), overrides)
    key = np.asarray(run_key(sweep.seed, r))[None]
    return auvjax.simulate_batch(
        scenario, None, keys=key, x64=True, duration=sweep.duration, save_every=save_every
    ).run(0)


def _assert_metrics_equal(ds, other, tol: float = TOL) -> None:
    for name in ds.data_vars:
        a, b = ds[name].values, other[name].values
        np.testing.assert_array_equal(
            np.isnan(a) if a.dtype.kind == "f" else a, np.isnan(b) if b.dtype.kind == "f" else b, err_msg=name
        )
        ok = ~np.isnan(a) if a.dtype.kind == "f" else None
        if ok is not None and ok.any():
            assert rel_err(a[ok], b[ok]) <= tol, name


def test_sweep_equals_runs_one_by_one(mixed) -> None:
    sweep, out, _ = mixed
    ds = open_results(out)
    assert ds.sizes["run"] == 16
    for r in range(16):
        alone = _alone(sweep, r, save_every=10)
        for name, value in alone.metrics.items():
            got = ds[name].values[r]
            if np.asarray(value).dtype == bool:
                assert bool(got) == bool(value), (r, name)
            elif np.all(np.isnan(value)):
                assert np.all(np.isnan(got)), (r, name)
            else:
                assert rel_err(got, value) <= TOL, (r, name)
    # the axes really change the runs, and the Gamma = 1e9 half diverged, kept with NaN metrics
    grid = to_grid(ds)
    assert grid["diverged"].sel(Gamma=1e9).values.all() and not grid["diverged"].sel(Gamma=1e4).values.any()
    assert np.isnan(grid["e_tail_max"].sel(Gamma=1e9).values).all()
    assert np.isfinite(grid["diverged_at"].sel(Gamma=1e9).values).all()
    ok = grid["tau_energy"].sel(Gamma=1e4).values
    assert len(np.unique(np.round(ok, 6))) == ok.size


def test_saved_records_are_a_strided_subset(mixed) -> None:
    sweep, out, _ = mixed
    rec = open_records(out)
    np.testing.assert_array_equal(rec["run"].values, [0, 5, 10, 15])
    alone = _alone(sweep, 5, save_every=10)
    np.testing.assert_allclose(rec["time"].values, alone.records["t"])
    assert rel_err(rec["eta"].sel(run=5).values, alone.records["eta"]) <= TOL
    assert rel_err(rec["tau"].sel(run=5).values, alone.records["tau"]) <= TOL
    assert list(rec["Gamma"].values) == [1e4, 1e4, 1e9, 1e9]


def test_results_do_not_depend_on_chunk_size(mixed, tmp_path) -> None:
    sweep, out, _ = mixed
    run_sweep(sweep, tmp_path / "big", chunk_size=16)
    _assert_metrics_equal(open_results(out), open_results(tmp_path / "big"))


def test_store_layout_and_manifest(mixed) -> None:
    sweep, out, run = mixed
    ds = open_results(out)
    assert list(ds["controller"].values[:2]) == ["pndsc/state"] * 2
    assert ds["tau_peak"].dims == ("run", "dof") and ds["hull_dist_tail_max_per_follower"].dims == ("run", "follower")
    assert ds["adjacency"].dims == ("run", "receiver", "sender")
    assert json.loads(ds.attrs["dims"]) == ["controller", "Gamma", "xi_gain", "topology", "model_scale"]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete" and manifest["n_runs"] == 16 and manifest["seed"] == 5
    assert manifest["sweep"]["sha256"] == hashlib.sha256(MIXED.encode()).hexdigest()
    assert manifest["sweep"]["text"] == MIXED
    assert manifest["versions"]["jax"] and manifest["device"]["platform"] == "cpu"
    assert manifest["timing"]["run_steps"] == 16 * 100 and manifest["timing"]["wall_s"] > 0
    assert manifest["plan"]["n_chunks"] == len(run.plan.chunks) == 6  # 4 saved runs -> 2 chunks, 12 -> 4
    # a second run of the same sweep has nothing left to do
    again = run_sweep(sweep, out, chunk_size=3)
    assert again.chunks_run == 0 and again.chunks_skipped == 6


def test_refuses_a_folder_of_another_sweep(mixed, tmp_path) -> None:
    _, out, _ = mixed
    other = tmp_path / "other.toml"
    other.write_text(MIXED.replace("seed = 5", "seed = 6"))  # same shapes: no new compile
    with pytest.raises(SweepError, match=r"holds results of a different sweep \('mixed' from .*mixed\.toml.*--force"):
        run_sweep(load_sweep(other), out)
    forced = tmp_path / "forced"
    run_sweep(load_sweep(other), forced, chunk_size=3)
    (forced / "notes.txt").write_text("mine")
    assert run_sweep(load_sweep(other), forced).chunks_run == 0  # same sweep: resumes, nothing to do
    mixed_sweep = mixed[0]
    run_sweep(mixed_sweep, forced, force=True, chunk_size=16)
    assert open_results(forced).sizes["run"] == 16
    assert (forced / "notes.txt").read_text() == "mine"  # --force removes only what a sweep writes


def test_report(mixed, tmp_path) -> None:
    _, out, _ = mixed
    files = make_report(out, out=tmp_path / "rep", metric="e_peak", axes=("xi_gain", "Gamma"), reduce=("max",))
    names = {p.name for p in files}
    assert "heatmap_e_peak_xi_gain_Gamma.png" in names and "line_e_peak_topology.png" in names
    assert "divergence_xi_gain_Gamma.png" in names and "summary.md" in names
    text = (tmp_path / "rep" / "summary.md").read_text()
    assert "diverged: 8 (50.0 %)" in text and "| run | Gamma | xi_gain | topology | model_scale | e_peak" in text
    assert all(p.stat().st_size > 0 for p in files)
    with pytest.raises(SweepError, match=r"unknown metric 'nope'; valid metrics: \[.*'e_tail_max'"):
        make_report(out, metric="nope")
    with pytest.raises(SweepError, match=r"--axes needs two different dimensions"):
        make_report(out, axes=("Gamma", "k9"))
