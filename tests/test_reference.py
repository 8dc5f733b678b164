"""auvjax (JAX) against the independent NumPy reference (tests/reference.py).

Paper scenario, float64, 2000 steps at dt = 1e-3 (2 s). Every recorded trajectory array
must match the reference to 1e-8 relative (max abs difference / max abs of the reference,
per array). The weights W, which the package does not record, are checked through the
metrics they feed (w_dot_l2 from W; z1_tail_max too), recomputed from the reference's arrays.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import rel_err
from reference import reference_simulate

import auvjax
from auvjax.disturbance import run_key

N_STEPS = 2000
DT = 1e-3
DURATION = N_STEPS * DT
RTOL = 1e-8
TAIL = 0.5  # seconds, small so the tail metrics see the reference's samples

TRAJECTORIES = ("eta", "nu", "e", "z1", "f", "f_hat", "tau", "nu_hat", "leaders")


def _scenario(td_steps: int) -> dict:
    return auvjax.apply_overrides(auvjax.paper_scenario(), [f"gains.td_steps={td_steps}", f"time.tail_window={TAIL}"])


def _package_noise(seed: int, m: int) -> np.ndarray:
    """The standard normals the package draws for seed ``seed``: the horizon's normal(run_key(0, seed), (N, M, 3))."""
    return np.asarray(jax.random.normal(run_key(0, seed), (N_STEPS, m, 3), jnp.float64))


def _compare(res: auvjax.Result, ref: dict, output: bool) -> None:
    rec = res.records
    assert rec["t"].shape == (N_STEPS,)
    np.testing.assert_allclose(rec["t"], ref["t"], rtol=0, atol=1e-12)
    names = TRAJECTORIES + (("eta_hat",) if output else ())
    errors = {k: rel_err(rec[k], ref[k]) for k in names}
    bad = {k: v for k, v in errors.items() if not v < RTOL}
    assert not bad, f"relative errors above {RTOL}: {bad}"
    for k in names:
        assert rec[k].dtype == np.float64
    assert ("eta_hat" in rec) == output


def _reference_metrics(ref: dict) -> dict:
    """z1_tail_max and w_dot_l2 from the reference's z1 and W (docs/model.md §11)."""
    tail = ref["t"] >= DURATION - TAIL - 1e-12
    z1 = np.linalg.norm(ref["z1"], axis=-1).max(axis=-1)
    dw = np.diff(ref["W"], axis=0)  # W(t_k) - W(t_{k-1}), k >= 1
    return {
        "z1_tail_max": z1[tail].max(),
        "w_dot_l2": np.sqrt(np.sum(dw**2) / DT),
    }


@pytest.mark.parametrize(
    "law,feedback,td",
    [
        pytest.param(law, fb, td, id=f"{law}-{fb}-td{td}")
        for law, fb in (("pndsc", "state"), ("ndsc", "state"), ("pndsc", "output"))
        for td in (1, 3)
    ],
)
def test_matches_reference_no_disturbance(law: str, feedback: str, td: int) -> None:
    sc = _scenario(td)
    ref = reference_simulate(sc, law=law, feedback=feedback, n_steps=N_STEPS, dt=DT, td_steps=td)
    res = auvjax.simulate(
        sc, x64=True, law=law, feedback=feedback, duration=DURATION, dt=DT, save_every=1, disturbance=False
    )
    assert res.config.law.buffer_capacity == td
    _compare(res, ref, output=feedback == "output")
    assert np.all(ref["tau_w"] == 0)
    # Internals not recorded by the package, through the metrics they feed.
    for name, value in _reference_metrics(ref).items():
        assert rel_err(res.metrics[name], value) < 1e-8, name
    assert not res.metrics["diverged"]


@pytest.mark.parametrize("feedback", ["state", "output"])
def test_matches_reference_with_disturbance(feedback: str) -> None:
    """Same noise as the package draws, so this checks the Gauss-Markov discretisation (docs/model.md §4)."""
    seed = 7
    sc = _scenario(1)
    noise = _package_noise(seed, sc["n_followers"])
    ref = reference_simulate(sc, feedback=feedback, n_steps=N_STEPS, dt=DT, disturbance=True, noise=noise)
    res = auvjax.simulate(sc, seed=seed, x64=True, feedback=feedback, duration=DURATION, dt=DT, save_every=1)
    _compare(res, ref, output=feedback == "output")
    # The disturbance really acted: f = C nu + D nu - tau_w carries it (tau_w(0) = 0).
    assert np.max(np.abs(ref["tau_w"][-1])) > 1.0
    # And a different seed gives a different run.
    other = auvjax.simulate(sc, seed=seed + 1, x64=True, feedback=feedback, duration=DURATION, dt=DT, save_every=1)
    assert np.max(np.abs(other.records["f"] - ref["f"])) > 1.0  # newtons


def test_matches_reference_euler() -> None:
    sc = _scenario(1)
    ref = reference_simulate(sc, n_steps=N_STEPS, dt=DT, integrator="euler")
    res = auvjax.simulate(sc, x64=True, duration=DURATION, dt=DT, save_every=1, disturbance=False, integrator="euler")
    _compare(res, ref, output=False)
    # Euler and RK4 really differ (so the option is not ignored).
    rk4 = reference_simulate(sc, n_steps=200, dt=DT)
    assert rel_err(res.records["nu"][:200], rk4["nu"]) > 1e-9


def test_matches_reference_predictor_init_nu_d() -> None:
    sc = _scenario(1)
    ref = reference_simulate(sc, n_steps=N_STEPS, dt=DT, nu_hat0="nu_d")
    res = auvjax.simulate(
        sc,
        x64=True,
        duration=DURATION,
        dt=DT,
        save_every=1,
        disturbance=False,
        law_options={"predictor_init": "nu_d"},
    )
    _compare(res, ref, output=False)
    # nu_hat(0) = nu_d(0) = alpha(0), not nu(0) = 0.
    assert np.max(np.abs(res.records["nu_hat"][0])) > 1e-3


def test_leader_velocity_is_time_derivative() -> None:
    """docs/model.md §5: the analytic leader velocities are the derivative of the positions (central
    differences, float64), including the yaw rate of atan2(0.6 cos(0.1 t), 0.1)."""
    from auvjax import leaders

    offsets = jnp.asarray(auvjax.paper_scenario()["leaders"]["offsets"], jnp.float64)
    leader_states = jax.jit(leaders.leader_states)  # one compile for every t
    h = 1e-5
    for t in np.linspace(0.0, 100.0, 41):
        pos_p, _ = leader_states(jnp.asarray(t + h), offsets)
        pos_m, _ = leader_states(jnp.asarray(t - h), offsets)
        pos, vel = leader_states(jnp.asarray(t), offsets)
        np.testing.assert_allclose(np.asarray(vel), (np.asarray(pos_p) - np.asarray(pos_m)) / (2 * h), atol=1e-8)
        common = np.asarray(pos) - np.asarray(offsets)  # every leader is eta0(t) + its offset
        np.testing.assert_allclose(common, common[[0, 0, 0]], atol=1e-12)
    pos, _ = leader_states(jnp.asarray(0.0), offsets)
    np.testing.assert_allclose(np.asarray(pos[0]), [10.0, 0.0, np.arctan2(0.6, 0.1)], atol=1e-15)
