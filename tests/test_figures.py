"""``auvjax figures``: every figure file, a page of the numbers behind them, deterministic for a seed;
the log-spaced records and the data of Figs. 4-5 (bands over seeds, ratios) recomputed from
every-step records."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from auvjax import plotting
from auvjax.cli import main
from auvjax.figures import FIGURES, QUANTILES, NNErrorOverTime, nn_error_markdown, nn_error_over_time
from auvjax.logtime import LogRecords, log_schedule, times
from auvjax.simulation import simulate_batch

N_SEEDS = 3
ARGS = ["--duration", "0.3", "--save-every", "20", "--n-seeds", str(N_SEEDS)]


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory) -> tuple[Path, Path]:
    a = tmp_path_factory.mktemp("a")
    b = tmp_path_factory.mktemp("b")
    assert main(["figures", "--out", str(a), *ARGS]) == 0
    assert main(["figures", "--out", str(b), *ARGS]) == 0
    return a, b


def test_writes_every_figure_and_the_page(two_runs) -> None:
    out, _ = two_runs
    names = {p.name for p in out.iterdir()}
    expected = {f.file for f in FIGURES} | {"figures.md", "metrics.json"}
    assert expected <= names
    for f in FIGURES:
        data = (out / f.file).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, f.file
    page = (out / "figures.md").read_text()
    for f in FIGURES:
        assert f"]({f.file})" in page
    for fig in ("Fig. 2", "Fig. 3", "Fig. 4", "Fig. 5", "Fig. 6", "Fig. 7", "Fig. 8", "Fig. 9", "Fig. 10", "Fig. 11"):
        assert fig in page
    assert "NDSC/PNDSC" in page and "auvjax figures --out" in page
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics["runs"]) == {"PNDSC state", "NDSC state", "PNDSC output"}
    s, n = metrics["runs"]["PNDSC state"], metrics["runs"]["NDSC state"]
    # The quoted numbers are the runs' metrics, and the NN error ratio of docs/model.md §13 shows.
    assert f"{s['nn_err_transient_max']:.4g}" in page
    assert n["nn_err_transient_max"] > 10 * s["nn_err_transient_max"]
    assert "obs_err_tail_max" in metrics["runs"]["PNDSC output"]
    # Figs. 4-5: the bands over the seeds, on the page and in nn_error_over_time.json.
    data = json.loads((out / "nn_error_over_time.json").read_text())
    assert data["seeds"] == list(range(N_SEEDS)) and data["setup"]["n_seeds"] == N_SEEDS
    assert f"## NN error over time, {N_SEEDS} seeds (Figs. 4-5)" in page and "ratio of medians NDSC/PNDSC" in page
    for law in ("PNDSC", "NDSC"):
        entry = data["laws"][law]
        err = np.array(entry["err"], float)
        assert err.shape == (N_SEEDS, len(data["t"]))
        q = np.quantile(err, QUANTILES, axis=0)
        np.testing.assert_allclose([entry["q05"], entry["median"], entry["q95"]], q, rtol=1e-12)
    # The file's NN error at t = 0 is the run's transient maximum of the seed (NDSC's spike at t = 0).
    assert data["laws"]["NDSC"]["err"][0][0] == pytest.approx(n["nn_err_transient_max"], rel=1e-6)
    med = {law: np.array(data["laws"][law]["median"], float) for law in ("PNDSC", "NDSC")}
    ratio = np.array([np.nan if v is None else v for v in data["ratio"]["of_medians"]], float)
    positive = med["PNDSC"] > 0
    np.testing.assert_allclose(ratio[positive], med["NDSC"][positive] / med["PNDSC"][positive], rtol=1e-12)
    assert np.all(np.isnan(ratio[~positive]))


def test_deterministic_for_a_seed(two_runs, tmp_path) -> None:
    a, b = two_runs
    da, db = _digest(a), _digest(b)
    assert da.keys() == db.keys()
    # figures.md quotes the --out folder, the only allowed difference.
    for name in da:
        if name != "figures.md":
            assert da[name] == db[name], name
    pa, pb = (a / "figures.md").read_text(), (b / "figures.md").read_text()
    assert pa.replace(str(a), "OUT") == pb.replace(str(b), "OUT")
    assert main(["figures", "--out", str(tmp_path), *ARGS, "--seed", "1"]) == 0
    assert (tmp_path / "metrics.json").read_text() != (a / "metrics.json").read_text()


def test_bad_input_is_one_line_exit_2(tmp_path, capsys) -> None:
    (tmp_path / "file").write_text("x")
    assert main(["figures", "--out", str(tmp_path / "file"), *ARGS]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "not a folder" in err
    assert main(["figures", "--out", str(tmp_path / "o"), "--duration", "-1"]) == 2
    assert main(["figures", "--out", str(tmp_path / "o"), "--set", "gains.kappa=2", *ARGS]) == 2
    capsys.readouterr()
    for bad in (["--n-seeds", "0"], ["--seed", str(2**32 - 2), "--n-seeds", "3"]):
        assert main(["figures", "--out", str(tmp_path / "o"), "--duration", "0.3", *bad]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "--n-seeds" in err, err
    assert not (tmp_path / "o").exists()


# --- the log-spaced schedule -------------------------------------------------------------


@pytest.mark.parametrize(
    ("n_steps", "dt", "dense", "per_decade"),
    [(100_000, 1e-3, 0.01, 40), (300, 1e-3, 0.01, 40), (5, 1e-3, 0.01, 40), (2_000, 0.05, 0.01, 7), (1, 0.1, 0.0, 3)],
)
def test_log_schedule_is_dense_early_and_geometric_late(n_steps, dt, dense, per_decade) -> None:
    k = log_schedule(n_steps, dt, dense, per_decade)
    last = n_steps - 1
    start = min(last, max(1, int(np.ceil(dense / dt - 1e-9))))
    assert k.dtype.kind == "i" and np.all(np.diff(k) > 0)  # sorted, unique
    assert k[0] == 0 and k[-1] == last
    np.testing.assert_array_equal(k[k <= start], np.arange(start + 1))  # every step of the dense start
    r = 10 ** (1 / per_decade)
    late = k[k >= start]
    # Geometric after the dense start: each next step within the ratio (up to rounding) ...
    assert np.all(late[1:] <= r * late[:-1] + (r + 1) / 2)
    # ... and no more points than per_decade per decade (plus the rounding duplicates removed).
    decades = np.log10(last / start) if last > start else 0.0
    assert late.size <= np.ceil(per_decade * decades) + 1
    # ... but not sparser: a whole decade whose steps are >= 1 apart holds per_decade points, up to rounding.
    for a in range(int(np.ceil(np.log10(start))), int(np.floor(np.log10(last)))) if last > start else ():
        inside = np.sum((k >= 10**a) & (k < 10 ** (a + 1)))
        assert inside >= (per_decade - 2 if 10**a * (r - 1) >= 1 else 1), (a, inside)


def test_log_schedule_of_the_paper_run() -> None:
    k = log_schedule(100_000, 1e-3)
    t = times(k, 1e-3)
    assert t[1] == np.float32(1e-3) and t[-1] == pytest.approx(99.999, rel=1e-6)
    assert 150 < k.size < 200  # instead of 10^5 records per run
    for bad in ((0, 1e-3), (10, 0.0), (10, 1e-3, -1.0), (10, 1e-3, 0.01, 0)):
        with pytest.raises(ValueError):
            log_schedule(*bad)


# --- the recorder and the data of Figs. 4-5, recomputed from every-step records ----------

STEPS = tuple(log_schedule(300, 1e-3).tolist())


@pytest.fixture(scope="module")
def every_step() -> dict[str, dict]:
    """Every-step records of PNDSC and NDSC, seeds 0..2, 0.3 s (the CLI test's horizon)."""
    out = {}
    for law in ("pndsc", "ndsc"):
        res = simulate_batch("paper", seeds=np.arange(N_SEEDS), law=law, duration=0.3, save_every=1)
        out[law.upper()] = {"records": res.records, "metrics": res.metrics}
    return out


def _nn_err(records: dict) -> np.ndarray:
    return np.linalg.norm(records["f_hat"] - records["f"], axis=-1).max(-1)  # (S, T)


def test_log_records_are_the_records_at_the_steps(every_step) -> None:
    base = every_step["PNDSC"]
    signals = ("nn_err", "tau", "e", "f", "f_hat")
    res = simulate_batch(
        "paper",
        seeds=np.arange(N_SEEDS),
        law="pndsc",
        duration=0.3,
        save_every=1,
        reducers=(LogRecords(STEPS, signals, follower=2),),
    )
    rec, k = base["records"], np.array(STEPS)
    # The recorder only reads: records and metrics as without it, bit for bit.
    for name, value in base["records"].items():
        np.testing.assert_array_equal(res.records[name], value, err_msg=name)
    for name, value in base["metrics"].items():
        np.testing.assert_array_equal(res.metrics[name], value, err_msg=name)
    np.testing.assert_array_equal(res.metrics["logrec_f"], rec["f"][:, k, 2])
    np.testing.assert_array_equal(res.metrics["logrec_f_hat"], rec["f_hat"][:, k, 2])
    np.testing.assert_allclose(res.metrics["logrec_nn_err"], _nn_err(rec)[:, k], rtol=1e-6)
    np.testing.assert_allclose(res.metrics["logrec_tau"], np.linalg.norm(rec["tau"], axis=-1).max(-1)[:, k], rtol=1e-6)
    np.testing.assert_allclose(res.metrics["logrec_e"], np.linalg.norm(rec["e"], axis=-1).max(-1)[:, k], rtol=1e-6)
    np.testing.assert_array_equal(times(k, 1e-3), rec["t"][k])
    with pytest.raises(ValueError, match="signals"):
        LogRecords(STEPS, ("z1",))
    with pytest.raises(ValueError, match="increasing"):
        LogRecords((0, 2, 2))


def test_bands_and_ratios_recomputed_from_every_step_records(every_step) -> None:
    data = nn_error_over_time("paper", range(N_SEEDS), duration=0.3)
    k = np.array(STEPS)
    np.testing.assert_array_equal(data.steps, k)
    np.testing.assert_array_equal(data.t, times(k, 1e-3))
    err = {law: _nn_err(every_step[law]["records"])[:, k] for law in ("PNDSC", "NDSC")}
    for law in ("PNDSC", "NDSC"):
        np.testing.assert_allclose(data.err[law], err[law], rtol=1e-5)
        # the band: 5 %, median and 95 % over the seeds, per time point
        want = np.stack([np.percentile(err[law], 100 * q, axis=0) for q in QUANTILES])
        np.testing.assert_allclose(data.band(law), want, rtol=1e-5)
        rec = every_step[law]["records"]
        np.testing.assert_allclose(data.f[law], rec["f"][0, k, 0], rtol=1e-5)
        np.testing.assert_allclose(data.f_hat[law], rec["f_hat"][0, k, 0], rtol=1e-5)
    med_n, med_p = np.median(err["NDSC"], 0), np.median(err["PNDSC"], 0)
    ok = med_p > 0
    assert not ok[0] and ok[1:].all()  # PNDSC starts with ν̂(0) = ν(0): no NN error at t = 0
    np.testing.assert_allclose(data.ratio_of_medians("NDSC", "PNDSC")[ok], med_n[ok] / med_p[ok], rtol=1e-5)
    assert np.isnan(data.ratio_of_medians("NDSC", "PNDSC")[0])
    paired = np.median(err["NDSC"][:, 1:] / err["PNDSC"][:, 1:], 0)
    np.testing.assert_allclose(data.paired_ratio("NDSC", "PNDSC")[1, 1:], paired, rtol=1e-5)
    assert data.ratio_of_medians("NDSC", "PNDSC")[1] > 100  # NDSC's spike in the first milliseconds


def _synthetic(err_a: np.ndarray, err_b: np.ndarray, t: np.ndarray) -> NNErrorOverTime:
    s, k = err_a.shape
    z = np.zeros((k, 3))
    labels = ("A", "B")
    return NNErrorOverTime(
        np.arange(k),
        t,
        np.arange(s),
        dict(zip(labels, (err_a, err_b))),
        dict.fromkeys(labels, z),
        dict.fromkeys(labels, z),
        dict.fromkeys(labels, np.zeros(s, bool)),
        {"feedback": "state", "dense": 0.01, "per_decade": 40, "dt": 1e-3},
    )


def test_bands_ratios_and_crossover_on_known_series() -> None:
    t = np.array([0.0, 0.001, 0.01, 0.1, 1.0])
    # 21 seeds: seed j has error (j + 1) * base, so quantiles are exact multiples of base.
    scale = np.arange(1, 22, dtype=float)[:, None]
    a = scale * np.array([0.0, 1.0, 1.0, 1.0, 1.0])
    b = scale * np.array([5.0, 100.0, 10.0, 0.5, 0.1])
    data = _synthetic(a, b, t)
    np.testing.assert_allclose(data.band("B")[:, 2], [10 * 2, 10 * 11, 10 * 20])  # 5 %, median, 95 % of 1..21
    ratio = data.ratio_of_medians("B", "A")
    assert np.isnan(ratio[0])  # zero denominator
    np.testing.assert_allclose(ratio[1:], [100.0, 10.0, 0.5, 0.1])
    np.testing.assert_allclose(data.paired_ratio("B", "A")[:, 1:], np.tile([100.0, 10.0, 0.5, 0.1], (3, 1)))
    median_cross, per_seed = data.crossover("B", "A")
    assert median_cross == 0.1 and np.all(per_seed == 0.1)
    # A NaN seed (a diverged run) is left out of the quantiles, not propagated.
    b_nan = b.copy()
    b_nan[0, 3:] = np.nan
    np.testing.assert_allclose(_synthetic(a, b_nan, t).band("B")[1, 3:], np.median(b[1:, 3:], 0))


def test_every_run_diverged_still_gives_the_page_and_the_figures(tmp_path) -> None:
    t = np.array([0.0, 0.001, 0.01])
    a = np.ones((4, 3))
    data = _synthetic(a, np.full((4, 3), np.nan), t)
    page = "\n".join(nn_error_markdown(data, num="B", den="A"))
    assert "per seed: 0 of 4 cross" in page and "none within the run" in page
    assert "| 0.001 | 1 [1, 1] | NaN [NaN, NaN] | NaN |" in page
    nan = np.full((3, 3), np.nan)
    for path in (
        plotting.plot_nn_error_bands(t, {"A": data.band("A"), "B": nan}, nan[0], nan, tmp_path / "bands.png"),
        plotting.plot_nn_log(t, np.full((3, 3), np.nan), np.full((3, 3), np.nan), nan, tmp_path / "nn.png"),
    ):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
