"""Time-resolved transient metrics (auvjax.transient): the window metrics recomputed from
every-step records, and the crossover detection on series with a known answer."""

from __future__ import annotations

import numpy as np
import pytest

from auvjax.scenario import load_scenario
from auvjax.simulation import simulate_batch
from auvjax.transient import TransientWindows, crossover_time, from_scenario, metric_names


@pytest.fixture(scope="module")
def run():
    sc = load_scenario("paper")
    windows = TransientWindows(deltas=(0.01, 0.05), end=0.2)
    out = {}
    for law in ("pndsc", "ndsc"):
        out[law] = simulate_batch(
            sc,
            {"k1": np.array([5.0, 3.0])},
            x64=True,
            duration=0.3,
            save_every=1,
            law=law,
            reducers=(windows,),
        )
    return windows, out


def _from_records(records, dt, start: float, end: float):
    """(L2, max) over ``start <= t_k <= end`` of every signal, straight from the records."""
    t = np.asarray(records["t"])
    keep = (t >= start - 1e-12) & (t <= end + 1e-12)
    signals = {
        "nn_err": np.asarray(records["f_hat"]) - np.asarray(records["f"]),
        "tau": np.asarray(records["tau"]),
        "e": np.asarray(records["e"]),
    }
    out = {}
    for q, x in signals.items():
        norms = np.linalg.norm(x[:, keep], axis=-1)  # (B, K, M)
        out[q] = (np.sqrt(dt * np.sum(norms**2, axis=(1, 2))), norms.max(axis=(1, 2)))
    return out


@pytest.mark.parametrize("law", ["pndsc", "ndsc"])
def test_window_metrics_match_every_step_records(run, law) -> None:
    windows, out = run
    r = out[law]
    assert set(metric_names(windows.deltas)) <= set(r.metrics)
    whole = _from_records(r.records, 0.001, 0.0, 0.2)
    for q, (l2, _) in whole.items():
        np.testing.assert_allclose(r.metrics[f"{q}_l2_transient"], l2, rtol=1e-12)
    for delta, name in ((0.01, "10ms"), (0.05, "50ms")):
        part = _from_records(r.records, 0.001, delta, 0.2)
        for q, (l2, peak) in part.items():
            np.testing.assert_allclose(r.metrics[f"{q}_l2_after_{name}"], l2, rtol=1e-12)
            np.testing.assert_allclose(r.metrics[f"{q}_max_after_{name}"], peak, rtol=1e-12)


def test_the_window_from_zero_includes_t0_spike(run) -> None:
    """NDSC's spike is its update at t = 0 (issue 17): the max from 10 ms on is far below docs/model.md §11's."""
    _, out = run
    ndsc = out["ndsc"].metrics
    assert np.all(ndsc["nn_err_max_after_10ms"] < ndsc["nn_err_transient_max"])
    assert np.all(ndsc["nn_err_max_after_50ms"] <= ndsc["nn_err_max_after_10ms"])


def test_window_edges_from_the_scenario_and_checked() -> None:
    sc = load_scenario("paper")
    assert from_scenario(sc) == TransientWindows()
    sc["time"] = {**sc["time"], "transient_deltas": [0.02], "transient_end": 1.0}
    assert from_scenario(sc) == TransientWindows(deltas=(0.02,), end=1.0)
    assert "nn_err_max_after_20ms" in metric_names((0.02,))
    with pytest.raises(ValueError, match="0 <= delta < end"):
        TransientWindows(deltas=(2.0,), end=1.0)


def test_crossover_known_answers() -> None:
    t = np.arange(6) * 0.5
    b = np.ones(6)
    assert crossover_time(t, np.array([3, 2, 0.5, 2, 0.5, 0.2]), b) == 2.0  # below for good from t = 2
    assert crossover_time(t, np.zeros(6), b) == 0.0  # always below
    assert np.isnan(crossover_time(t, np.array([0, 0, 0, 0, 0, 2.0]), b))  # not below at the end
    assert np.isnan(crossover_time(t, np.full(6, 1.0), b))  # equal is not below
    a = np.array([3, 2, 0.5, np.nan, 0.5, 0.2])
    assert crossover_time(t, a, b) == 2.0  # a NaN sample counts as not below
    # batched over leading axes: a falling exponential against a constant crosses where they meet
    tt = np.linspace(0, 10, 1001)
    rates = np.array([0.5, 1.0, 2.0])
    got = crossover_time(tt, np.exp(-rates[:, None] * tt), np.full_like(tt, np.exp(-1.0)))
    np.testing.assert_allclose(got, 1.0 / rates, atol=0.011)


def test_a_scenario_that_names_the_edges_gets_them_everywhere(tmp_path) -> None:
    """simulate_batch (and so simulate, sweeps and their store) adds the reducer from the time section."""
    from auvjax.cli import main
    from auvjax.scenario import ScenarioError

    sc = load_scenario("paper")
    plain = simulate_batch(sc, None, seeds=np.array([0]), duration=0.05)
    assert "nn_err_max_after_10ms" not in plain.metrics
    sc["time"] = {**sc["time"], "transient_deltas": [0.01], "transient_end": 0.04}
    got = simulate_batch(sc, None, seeds=np.array([0]), duration=0.05)
    assert set(metric_names((0.01,))) <= set(got.metrics)
    for name in plain.metrics:  # the docs/model.md §11 metrics are unchanged by the extra reducer
        np.testing.assert_array_equal(np.asarray(got.metrics[name]), np.asarray(plain.metrics[name]))
    bad = {**sc, "time": {**sc["time"], "transient_deltas": [0.05]}}
    with pytest.raises(ScenarioError, match=r"time\.transient_deltas must be a list"):
        simulate_batch(bad, None, seeds=np.array([0]), duration=0.05)
    out = tmp_path / "m.json"
    args = ["simulate", "--duration", "0.05", "--set", "time.transient_deltas=[0.01]", "--metrics-json", str(out)]
    assert main(args) == 0
    import json

    assert "e_l2_after_10ms" in json.loads(out.read_text())
    assert main(["simulate", "--duration", "0.05", "--set", "time.transient_end=-1"]) == 2
