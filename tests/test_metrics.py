"""Running metrics (docs/model.md §11) against values recomputed from every-step records.

Short runs with ``save_every=1`` and ``time.tail_window=0.5``. The NN weights are not
recorded, so ``w_dot_l2`` is checked by rebuilding W(t_k) from the recorded states with
the update law (18)/(47) (which also re-derives the recorded f_hat = W^T phi).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import rel_err

import auvjax
from auvjax.disturbance import run_key
from auvjax.graph import containment_matrix

DT = 1e-3
TAIL = 0.5
TRANSIENT = 5.0
RTOL = 1e-10


def _scenario(**extra) -> dict:
    return auvjax.apply_overrides(
        auvjax.paper_scenario(), [f"time.tail_window={TAIL}"] + [f"{k}={v}" for k, v in extra.items()]
    )


def _norm(x: np.ndarray) -> np.ndarray:
    return np.linalg.norm(x, axis=-1)


def _hull_dist_triangle(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance of points p (T, M, 2) to the triangle tri (T, 3, 2), by brute force:
    0 inside (barycentric >= 0), else the least distance to the three edges."""
    a, b, c = tri[:, None, 0], tri[:, None, 1], tri[:, None, 2]
    m = np.stack([b - a, c - a], axis=-1)
    lam = np.linalg.solve(m, (p - a)[..., None])[..., 0]
    inside = (lam >= 0).all(-1) & (lam.sum(-1) <= 1)

    def seg(u, v):
        t = np.clip(np.sum((p - u) * (v - u), -1) / np.sum((v - u) ** 2, -1), 0, 1)
        return _norm(p - (u + t[..., None] * (v - u)))

    return np.where(inside, 0.0, np.minimum(np.minimum(seg(a, b), seg(b, c)), seg(c, a)))


def _rebuild_weights(sc: dict, rec: dict, output: bool) -> np.ndarray:
    """W(t_k) (T, M, s, 3) from the update law and the recorded states (td_steps = 1)."""
    v_in = np.array(sc["nn"]["input_weights"])
    g = sc["gains"]
    eta_in = rec["eta_hat"] if output else rec["eta"]
    nu_in = rec["nu_hat"] if output else rec["nu"]
    xi = np.concatenate([np.ones(eta_in.shape[:-1] + (1,)), eta_in, nu_in], axis=-1)
    phi = np.concatenate([np.ones(xi.shape[:-1] + (1,)), np.tanh(0.5 * xi @ v_in.T)], axis=-1)
    if output:
        d = rec["eta_hat"] - rec["eta"]
        psi = rec["eta"][..., 2]
        c, s = np.cos(psi), np.sin(psi)
        signal = np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2]], -1)
    else:
        signal = rec["nu_hat"] - rec["nu"]
    corr = g["Gamma"] * phi[..., :, None] * signal[..., None, :]
    w = np.zeros_like(corr)
    prev = np.zeros_like(corr[0])
    for k in range(corr.shape[0]):
        prev = g["kappa"] * prev + corr[k]
        w[k] = prev
    np.testing.assert_allclose(
        np.einsum("tmsk,tms->tmk", w, phi), rec["f_hat"], rtol=1e-9, atol=1e-9 * np.abs(rec["f_hat"]).max()
    )
    return w


def _check_metrics(sc: dict, res: auvjax.Result, output: bool, duration: float) -> None:
    rec, m = res.records, res.metrics
    t = rec["t"]
    n_steps = round(duration / DT)
    assert t.shape == (n_steps,)
    np.testing.assert_allclose(t, np.arange(n_steps) * DT, atol=1e-12)
    tail = t >= duration - TAIL - 1e-9
    transient = t <= TRANSIENT + 1e-9
    assert tail.sum() == round(TAIL / DT) and transient.sum() == min(round(TRANSIENT / DT) + 1, n_steps)

    e = _norm(rec["e"]).max(-1)
    exy = _norm(rec["e"][..., :2]).max(-1)
    z1 = _norm(rec["z1"]).max(-1)
    nn_err = _norm(rec["f_hat"] - rec["f"])  # (T, M)
    hull = _hull_dist_triangle(rec["eta"][..., :2], rec["leaders"][..., :2])
    w = _rebuild_weights(sc, rec, output)
    expected = {
        "e_tail_max": e[tail].max(),
        "exy_tail_max": exy[tail].max(),
        "z1_tail_max": z1[tail].max(),
        "e_peak": e.max(),
        "settle_time": t[e > 0.1].max() if (e > 0.1).any() else 0.0,
        "hull_dist_tail_max": hull[tail].max(),
        "hull_dist_tail_max_per_follower": hull[tail].max(0),
        "inside_hull_frac": (hull[tail] == 0).all(-1).mean(),
        "nn_err_transient_max": nn_err[transient].max(),
        "nn_err_tail_rms": np.sqrt(np.mean(nn_err[tail] ** 2)),
        "w_dot_l2": np.sqrt(np.sum(np.diff(w, axis=0) ** 2) / DT),
        "tau_peak": np.abs(rec["tau"]).max(axis=(0, 1)),
        "tau_energy": DT * np.sum(rec["tau"] ** 2),
    }
    if output:
        expected["obs_err_tail_max"] = _norm(rec["nu_hat"] - rec["nu"]).max(-1)[tail].max()
        expected["eta_obs_err_tail_max"] = _norm(rec["eta_hat"] - rec["eta"]).max(-1)[tail].max()
    assert set(m) == set(expected) | {"diverged", "diverged_at"}
    bad = {}
    for name, want in expected.items():
        got = m[name]
        assert np.shape(got) == np.shape(want), name
        err = rel_err(got, want)
        if not err < RTOL:
            bad[name] = (got, want)
    assert not bad, bad
    assert not m["diverged"] and np.isnan(m["diverged_at"])


@pytest.mark.parametrize("feedback", ["state", "output"])
@pytest.mark.parametrize(
    "duration",
    [
        pytest.param(6.0, id="6s"),  # longer than the 5 s transient window, so that window is cut
        pytest.param(0.6, id="0.6s"),  # tail [0.1, 0.6] s: followers still outside the hull
    ],
)
def test_metrics_recomputed_from_records(feedback: str, duration: float) -> None:
    sc = _scenario()
    res = auvjax.simulate(sc, seed=1, x64=True, feedback=feedback, duration=duration, save_every=1)
    _check_metrics(sc, res, output=feedback == "output", duration=duration)
    # Non-trivial values (the comparisons above are not 0 == 0).
    m = res.metrics
    assert m["e_peak"] > 10 and m["w_dot_l2"] > 0 and m["tau_energy"] > 0
    if duration > TRANSIENT:
        assert 0.5 < m["settle_time"] < 3.0
        assert m["nn_err_transient_max"] > 10 * m["nn_err_tail_rms"] > 0
        assert m["hull_dist_tail_max"] == 0 and m["inside_hull_frac"] == 1
    else:
        assert m["settle_time"] == pytest.approx(duration - DT)  # still > 0.1 m off target at the end
        assert m["hull_dist_tail_max"] > 1.0 and m["inside_hull_frac"] < 1


def _near_targets(offset: float) -> dict:
    """Paper scenario with every follower started ``offset``-scaled off its containment target."""
    sc = _scenario()
    h = containment_matrix(np.array(sc["adjacency"], float), sc["n_followers"])
    leaders0 = np.array(sc["leaders"]["offsets"]) + np.array([0.0, 0.0, np.arctan2(0.6, 0.1)])  # phi_l(0)
    sc["initial"]["eta"] = (h @ leaders0 + offset * np.array([1.0, -0.7, 0.3])).tolist()
    return sc


def test_settle_time() -> None:
    """settle_time is the last t with max_i ||e_i|| > 0.1 m, and 0 when that never happens."""
    config = {"x64": True, "duration": 2.0, "save_every": 1, "disturbance": False}
    res = auvjax.simulate(_near_targets(0.3), **config)
    e = _norm(res.records["e"]).max(-1)
    assert e[0] > 0.1 and e[-1] < 0.1
    want = res.records["t"][e > 0.1].max()
    assert 0.1 < want < 1.5
    assert res.metrics["settle_time"] == pytest.approx(want, abs=1e-12)
    # Starting within 0.1 m (and staying there): never above the threshold.
    res = auvjax.simulate(_near_targets(0.05), **config)
    assert _norm(res.records["e"]).max() < 0.1
    assert res.metrics["settle_time"] == 0.0


def test_save_every_strides_records() -> None:
    """save_every=K keeps the samples at t = 0, K dt, 2K dt, ...; equal to every-step records strided."""
    sc = _scenario()
    every = auvjax.simulate(sc, seed=2, x64=True, duration=0.6, save_every=1)
    strided = auvjax.simulate(sc, seed=2, x64=True, duration=0.6, save_every=7)
    n = 600 // 7  # 85 records, then 5 unsaved steps
    np.testing.assert_allclose(strided.records["t"], np.arange(n) * 7 * DT, atol=1e-12)
    for name, value in strided.records.items():
        if name != "t":
            assert value.shape[0] == n
            assert rel_err(value, every.records[name][::7][:n]) < 1e-12, name
    # Metrics are running reductions over every step: the stride does not change them.
    for name, value in every.metrics.items():
        np.testing.assert_allclose(strided.metrics[name], value, rtol=1e-12, err_msg=name)
    none = auvjax.simulate(sc, seed=2, x64=True, duration=0.6)
    assert none.records is None
    for name, value in every.metrics.items():
        np.testing.assert_allclose(none.metrics[name], value, rtol=1e-12, err_msg=name)


def test_transient_window_boundary() -> None:
    """nn_err_transient_max covers t <= 5 s exactly: a run whose NN error peaks just after 5 s.

    Learning practically off (Gamma = 1e-6) and a slow, strong disturbance make the NN error
    |f| grow like a random walk; with the key ``run_key(1, 0)`` its maximum falls in (5, 5.1] s.
    """
    sc = auvjax.apply_overrides(
        _near_targets(0.05), ["gains.Gamma=1e-6", "disturbance.rate_c=0.01", "disturbance.stationary_std=2000"]
    )
    key = np.asarray(run_key(1, 0))[None]  # a realisation with the peak just past the window
    res = auvjax.simulate_batch(sc, None, keys=key, x64=True, duration=6.0, save_every=1).run(0)
    t = res.records["t"]
    err = _norm(res.records["f_hat"] - res.records["f"]).max(-1)
    inside = err[t <= TRANSIENT + 1e-9].max()
    assert err[(t > TRANSIENT + 1e-9) & (t <= TRANSIENT + 0.1)].max() > inside  # the boundary matters
    assert res.metrics["nn_err_transient_max"] == pytest.approx(inside, rel=1e-12)


def test_windows_in_steps(paper: dict) -> None:
    """Tail = samples with t_k >= T - T_tail, transient = t_k <= 5 s (k = 0 .. N-1)."""
    sc = auvjax.apply_overrides(paper, [f"time.tail_window={TAIL}"])
    w = auvjax.make_config(sc, duration=6.0).windows
    assert (w.tail_start, w.transient_end, w.n_steps) == (5500, 5000, 6000)
    w = auvjax.make_config(paper, duration=30.0, dt=2e-3).windows  # default tail 20 s
    assert (w.tail_start, w.transient_end, w.n_steps) == (5000, 2500, 15000)
    w = auvjax.make_config(paper, duration=3.0).windows  # tail longer than the run: all of it
    assert (w.tail_start, w.transient_end, w.n_steps) == (0, 5000, 3000)
