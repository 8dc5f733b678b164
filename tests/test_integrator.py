"""Plant integrators (docs/model.md §3, §10 step 9): RK4 converges at order 4, Euler at order 1.

Open-loop manoeuvre with constant thrust and a non-zero initial velocity, against scipy's
DOP853 at tight tolerance on an independent right-hand side (tests/reference.py). The
manoeuvre keeps every velocity component away from 0, where |nu| in the damping is not
smooth and would spoil the order.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import plant_rhs
from reference import plant_step as ref_plant_step
from scipy.integrate import solve_ivp

from auvjax.vehicle import Model, plant_step

T_END = 4.0
# Two followers with different models (heterogeneous fleet).
MASS = np.array([[200.0, 250.0, 80.0], [150.0, 300.0, 60.0]])
D_LIN = np.array([[70.0, 100.0, 50.0], [50.0, 120.0, 40.0]])
D_QUAD = np.array([[100.0, 200.0, 100.0], [80.0, 150.0, 90.0]])
RESTORING = np.array([[0.0, 0.0, 0.0], [5.0, -3.0, 1.0]])
TAU = np.array([[400.0, 300.0, -60.0], [400.0, 300.0, -50.0]])
TAU_W = np.array([[10.0, -5.0, 2.0], [0.0, 0.0, 0.0]])
ETA0 = np.array([[0.0, 0.0, 0.3], [1.0, -2.0, -0.5]])
NU0 = np.array([[1.0, 0.5, -0.2], [0.8, 0.6, -0.3]])


def _model() -> Model:
    return Model(*(jnp.asarray(x) for x in (MASS, D_LIN, D_QUAD, RESTORING)))


@partial(jax.jit, static_argnames=("n_steps", "integrator"))
def _integrate(dt, n_steps: int, integrator: str):
    model = _model()

    def body(state, _):
        eta, nu = plant_step(model, state[0], state[1], jnp.asarray(TAU), jnp.asarray(TAU_W), dt, integrator)
        return (eta, nu), nu

    (eta, nu), nus = jax.lax.scan(body, (jnp.asarray(ETA0), jnp.asarray(NU0)), None, length=n_steps)
    return eta, nu, nus


def _rhs(_t, y):
    y = y.reshape(2, 2, 3)  # follower, (eta, nu), axis
    out = np.empty_like(y)
    for i in range(2):
        out[i, 0], out[i, 1] = plant_rhs(y[i, 0], y[i, 1], TAU[i], TAU_W[i], MASS[i], D_LIN[i], D_QUAD[i], RESTORING[i])
    return out.ravel()


@pytest.fixture(scope="module")
def exact():
    y0 = np.stack([ETA0, NU0], axis=1).ravel()
    sol = solve_ivp(_rhs, (0.0, T_END), y0, method="DOP853", rtol=1e-13, atol=1e-13, dense_output=True)
    assert sol.success
    y = sol.y[:, -1].reshape(2, 2, 3)
    # The manoeuvre never crosses nu = 0 (checked on a fine grid).
    grid = sol.sol(np.linspace(0, T_END, 2001)).reshape(2, 2, 3, -1)
    assert np.min(np.abs(grid[:, 1])) > 0.05
    # ... and it is a real manoeuvre: the heading and the velocities change substantially.
    assert np.max(np.abs(y[:, 1] - NU0)) > 0.3 and np.max(np.abs(y[:, 0, 2] - ETA0[:, 2])) > 0.5
    return y[:, 0], y[:, 1]


def _order(integrator: str, dts, exact) -> tuple[float, np.ndarray]:
    eta_ex, nu_ex = exact
    errs = []
    for dt in dts:
        n = round(T_END / dt)
        assert abs(n * dt - T_END) < 1e-12
        eta, nu, _ = _integrate(dt, n, integrator)
        errs.append(max(np.max(np.abs(np.asarray(eta) - eta_ex)), np.max(np.abs(np.asarray(nu) - nu_ex))))
    errs = np.array(errs)
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    return slope, errs


def test_rk4_order_4(exact) -> None:
    dts = np.array([0.2, 0.1, 0.05, 0.025])
    order, errs = _order("rk4", dts, exact)
    assert np.all(np.diff(errs) < 0), errs
    assert errs[-1] > 1e-11, "errors must stay above the reference's accuracy floor"
    assert 3.6 < order < 4.4, (order, errs)
    # Successive halvings each gain about 16x.
    ratios = errs[:-1] / errs[1:]
    assert np.all((ratios > 12) & (ratios < 20)), ratios


def test_euler_order_1(exact) -> None:
    dts = np.array([0.02, 0.01, 0.005, 0.0025])
    order, errs = _order("euler", dts, exact)
    assert 0.85 < order < 1.15, (order, errs)


def test_single_step_matches_reference() -> None:
    """One step of each integrator equals the NumPy reference's (per follower), to round-off."""
    model = _model()
    for integrator in ("rk4", "euler"):
        eta, nu = plant_step(
            model, jnp.asarray(ETA0), jnp.asarray(NU0), jnp.asarray(TAU), jnp.asarray(TAU_W), 0.05, integrator
        )
        for i in range(2):
            e_ref, n_ref = ref_plant_step(
                ETA0[i], NU0[i], TAU[i], TAU_W[i], MASS[i], D_LIN[i], D_QUAD[i], RESTORING[i], 0.05, integrator
            )
            np.testing.assert_allclose(np.asarray(eta[i]), e_ref, rtol=1e-14, atol=1e-14)
            np.testing.assert_allclose(np.asarray(nu[i]), n_ref, rtol=1e-14, atol=1e-14)


def test_unknown_integrator_rejected() -> None:
    z = jnp.zeros((1, 3))
    with pytest.raises(ValueError, match="unknown integrator"):
        plant_step(Model(z + 1, z, z, z), z, z, z, z, 0.1, "rk45")
