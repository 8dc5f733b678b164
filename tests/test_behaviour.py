"""Closed-loop behaviour on the paper scenario (docs/model.md §13), 30 s with the ocean disturbance.

- Every follower ends inside the leaders' convex hull (PNDSC, NDSC, output feedback).
- PNDSC's transient NN error is at least 10x below NDSC's (same seed, same gains).
- The observer recovers the unmeasured velocities.
- The wrong sign of the output-feedback update law (47) diverges; the run is flagged
  (diverged=True, NaN metrics) without raising, and the other runs of its batch are unaffected.

The default tail window is 20 s, so the tail metrics cover t in [10, 30] s.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import rel_err

import auvjax

DURATION = 30.0
SAVE = 100  # records every 0.1 s
SEED = 0


def _run(**config) -> auvjax.Result:
    return auvjax.simulate(auvjax.paper_scenario(), seed=SEED, x64=True, duration=DURATION, save_every=SAVE, **config)


@pytest.fixture(scope="module")
def pndsc() -> auvjax.Result:
    return _run(law="pndsc")


@pytest.fixture(scope="module")
def ndsc() -> auvjax.Result:
    return _run(law="ndsc")


@pytest.fixture(scope="module")
def output() -> auvjax.Result:
    return _run(feedback="output")


def barycentric(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of ``points`` (..., 2) in the triangle ``tri`` (..., 3, 2)."""
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    m = np.stack([b - a, c - a], axis=-1)  # (..., 2, 2)
    lam = np.linalg.solve(m, (points - a)[..., None])[..., 0]
    return np.concatenate([1.0 - lam.sum(-1, keepdims=True), lam], axis=-1)


def _assert_contained(res: auvjax.Result, e_bound: float) -> None:
    m = res.metrics
    assert not m["diverged"] and np.isnan(m["diverged_at"])
    # Package metrics (tail = [10, 30] s).
    assert m["hull_dist_tail_max"] < 1e-3, m["hull_dist_tail_max_per_follower"]
    assert np.all(m["hull_dist_tail_max_per_follower"] < 1e-3)
    assert m["inside_hull_frac"] >= 0.99
    assert m["e_tail_max"] < e_bound and m["z1_tail_max"] < e_bound
    assert m["settle_time"] < 10.0
    # Independent check on the records of the last 5 s: every follower strictly inside the
    # triangle of the three leaders (all barycentric coordinates >= 0).
    rec = res.records
    last = rec["t"] >= DURATION - 5.0
    assert last.sum() == 50
    lam = barycentric(rec["eta"][last][:, :, :2], rec["leaders"][last][:, None, :, :2])  # (T, M, 3)
    assert np.all(lam >= 0.0), lam.min(axis=(0, 2))
    # And they started outside (the test is not vacuous): F5 starts 15 m from the hull.
    lam0 = barycentric(rec["eta"][0][:, :2], np.broadcast_to(rec["leaders"][0][None, :, :2], (5, 3, 2)))
    assert np.any(lam0 < 0)


def test_pndsc_contains(pndsc: auvjax.Result) -> None:
    _assert_contained(pndsc, e_bound=0.05)


def test_ndsc_contains(ndsc: auvjax.Result) -> None:
    _assert_contained(ndsc, e_bound=0.05)


def test_pndsc_learns_with_smaller_transient_than_ndsc(pndsc: auvjax.Result, ndsc: auvjax.Result) -> None:
    """docs/model.md §13 (Figs. 4, 5): the transient NN error peak is far smaller with PNDSC."""
    p, n = pndsc.metrics, ndsc.metrics
    assert p["nn_err_transient_max"] * 10 <= n["nn_err_transient_max"], (
        p["nn_err_transient_max"],
        n["nn_err_transient_max"],
    )
    # The smoother learning shows in the weight-derivative norm and in the control peaks too.
    assert p["w_dot_l2"] < n["w_dot_l2"]
    assert np.max(p["tau_peak"]) < np.max(n["tau_peak"])
    # Same seed, same initial state: the first records coincide (the comparison is fair).
    np.testing.assert_array_equal(pndsc.records["eta"][0], ndsc.records["eta"][0])


def test_output_feedback_contains(output: auvjax.Result) -> None:
    _assert_contained(output, e_bound=0.05)


def test_observer_recovers_velocities(output: auvjax.Result) -> None:
    """docs/model.md §13 (Fig. 9): tail max ||nu_hat - nu|| < 0.15 x tail max ||nu|| (tail = [10, 30] s).

    The ratio is a maximum over a noisy 20 s tail, so it depends on the disturbance draw:
    over seeds 0-15 it is 0.071-0.107, median 0.083 (float64:
    ``simulate_batch("paper", seeds=range(16), feedback="output", duration=30, x64=True)``).
    """
    rec, m = output.records, output.metrics
    tail = rec["t"] >= DURATION - 20.0
    speed = np.linalg.norm(rec["nu"][tail], axis=-1).max()
    assert speed > 0.3  # the fleet is moving
    assert m["obs_err_tail_max"] < 0.15 * speed, (m["obs_err_tail_max"], speed)
    assert m["eta_obs_err_tail_max"] < 0.01
    # The recorded samples agree with the running maximum (records are a subset of steps).
    sampled = np.linalg.norm(rec["nu_hat"][tail] - rec["nu"][tail], axis=-1).max()
    assert sampled <= m["obs_err_tail_max"] * (1 + 1e-12)
    assert sampled > 0.2 * m["obs_err_tail_max"]
    # nu_hat(0) = 0 (docs/model.md §9), and the observer error was much larger early on: it converged.
    np.testing.assert_array_equal(rec["nu_hat"][0], 0.0)
    early = np.linalg.norm(rec["nu_hat"][~tail] - rec["nu"][~tail], axis=-1).max()
    assert early > 5 * m["obs_err_tail_max"], (early, m["obs_err_tail_max"])


def _assert_flagged(metrics: dict, i=()) -> None:
    assert bool(metrics["diverged"][i])
    at = float(metrics["diverged_at"][i])
    assert 0.0 < at < DURATION
    for name, value in metrics.items():
        if name not in ("diverged", "diverged_at"):
            assert np.all(np.isnan(value[i])), name


def test_wrong_update_sign_diverges_and_is_flagged() -> None:
    """update_sign=-1 in (47) diverges (docs/model.md §9); the run is flagged, nothing raises."""
    res = _run(feedback="output", law_options={"update_sign": -1.0})
    _assert_flagged(res.metrics)
    assert res.metrics["diverged_at"] > 1.0  # it ran for a while before blowing up


def test_diverged_run_does_not_poison_batch() -> None:
    """A batch under the wrong sign: run 0 (Gamma = 1e4) diverges; run 1 (Gamma = 1e-6, learning
    practically off) survives and equals the same run computed alone."""
    sc = auvjax.paper_scenario()
    config = {
        "x64": True,
        "duration": 15.0,
        "save_every": SAVE,
        "feedback": "output",
        "law_options": {"update_sign": -1.0},
    }
    batch = auvjax.simulate_batch(sc, {"Gamma": np.array([1e4, 1e-6])}, seeds=np.array([SEED, SEED]), **config)
    _assert_flagged(batch.metrics, 0)
    good = batch.run(1)
    assert not good.metrics["diverged"]
    alone = auvjax.simulate(auvjax.apply_overrides(sc, ["gains.Gamma=1e-6"]), seed=SEED, **config)
    for name, value in alone.metrics.items():
        np.testing.assert_allclose(good.metrics[name], value, rtol=1e-12, err_msg=name)
    for name, value in alone.records.items():
        assert np.all(np.isfinite(good.records[name])), name
        assert rel_err(good.records[name], value) < 1e-12, name


def test_diverged_state_feedback_run_in_batch() -> None:
    """State feedback: an unstable filter (gamma = 1e-4 < dt / 2) diverges within a few steps and
    is flagged; the paper run beside it is exactly the run alone."""
    sc = auvjax.paper_scenario()
    config = {"x64": True, "duration": 2.0, "save_every": SAVE}
    batch = auvjax.simulate_batch(sc, {"gamma_filter": np.array([1e-4, 0.02])}, seeds=np.array([3, 3]), **config)
    assert bool(batch.metrics["diverged"][0]) and batch.metrics["diverged_at"][0] < 0.1
    assert np.isnan(batch.metrics["e_peak"][0]) and np.all(np.isnan(batch.metrics["tau_peak"][0]))
    alone = auvjax.simulate(sc, seed=3, **config)
    assert not alone.metrics["diverged"]
    for name, value in alone.metrics.items():
        np.testing.assert_allclose(batch.run(1).metrics[name], value, rtol=1e-12, err_msg=name)


@pytest.mark.slow
@pytest.mark.parametrize("law,feedback", [("pndsc", "state"), ("ndsc", "state"), ("pndsc", "output")])
def test_full_paper_horizon_float32(law: str, feedback: str) -> None:
    """The paper's 100 s horizon in the default float32: contained over the 20 s tail, no divergence."""
    res = auvjax.simulate(auvjax.paper_scenario(), seed=SEED, law=law, feedback=feedback, save_every=1000)
    m = res.metrics
    assert m["e_tail_max"].dtype == np.float32
    assert not m["diverged"]
    assert m["hull_dist_tail_max"] < 1e-3 and m["inside_hull_frac"] >= 0.99
    assert m["e_tail_max"] < 0.05
    assert res.records["t"][-1] == pytest.approx(99.0)
