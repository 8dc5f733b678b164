"""Baseline (a): one run of state-feedback PNDSC as a user would write it in NumPy.

A Python loop over time steps, NumPy arrays over the followers (``(M, 3)`` states, the
``(M, s, 3)`` weights), float64, RK4, the Gauss-Markov disturbance: the same sampled-data
step as the engine (docs/model.md §10), with the trajectory kept in preallocated arrays and the
metrics of docs/model.md §11 computed from them after the loop, vectorised over time (the cheapest
way to get them in NumPy). It is written for speed within that style (no per-follower
Python loops, no per-step allocations beyond NumPy temporaries), so that the ratio against
it measures the engine, not a strawman; ``tests/test_benchmark_baseline.py`` checks that it
computes the same run as ``auvjax.simulate``.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np


def _per3(x: Any, m: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(x, float), (m, 3)).copy()


def _rotate(c: np.ndarray, s: np.ndarray, v: np.ndarray, sign: float) -> np.ndarray:
    """``R(psi) v`` (sign +1) or ``R(psi)^T v`` (sign -1), row-wise."""
    out = np.empty_like(v)
    out[:, 0] = c * v[:, 0] - sign * s * v[:, 1]
    out[:, 1] = sign * s * v[:, 0] + c * v[:, 1]
    out[:, 2] = v[:, 2]
    return out


def _hull_distance(p: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Distance of points ``p`` ``(T, M, 2)`` to the hull of ``v`` ``(T, L, 2)`` (docs/model.md §11)."""
    n = v.shape[1]
    best = None
    for i, j in itertools.combinations(range(n), 2):
        a, ab = v[:, None, i], v[:, None, j] - v[:, None, i]
        t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-30), 0.0, 1.0)
        sq = np.sum((p - a - t[..., None] * ab) ** 2, -1)
        best = sq if best is None else np.minimum(best, sq)
    dist = np.sqrt(best)
    inside = np.zeros(dist.shape, bool)
    for i, j, k in itertools.combinations(range(n), 3):

        def cross(a: int, b: int) -> np.ndarray:
            va, vb = v[:, None, a], v[:, None, b]
            return (vb[..., 0] - va[..., 0]) * (p[..., 1] - va[..., 1]) - (vb[..., 1] - va[..., 1]) * (
                p[..., 0] - va[..., 0]
            )

        c1, c2, c3 = cross(i, j), cross(j, k), cross(k, i)
        area = (v[:, None, j, 0] - v[:, None, i, 0]) * (v[:, None, k, 1] - v[:, None, i, 1]) - (
            v[:, None, j, 1] - v[:, None, i, 1]
        ) * (v[:, None, k, 0] - v[:, None, i, 0])  # a zero-area triangle contains nothing
        inside |= (area != 0) & (((c1 >= 0) & (c2 >= 0) & (c3 >= 0)) | ((c1 <= 0) & (c2 <= 0) & (c3 <= 0)))
    return np.where(inside, 0.0, dist)


def simulate_numpy(
    scenario: Mapping[str, Any],
    n_steps: int,
    dt: float | None = None,
    *,
    seed: int = 0,
    disturbance: bool = True,
    noise: np.ndarray | None = None,
    tail_window: float | None = None,
    plant: str = "rk4",
) -> dict[str, Any]:
    """One run; returns the metrics of docs/model.md §11 and the recorded ``eta``, ``tau`` (``(T, M, 3)``).

    ``noise``: standard normals ``(n_steps, M, 3)`` for the disturbance (default: NumPy's
    generator seeded with ``seed``; the engine's own draws make the run comparable).
    ``plant``: ``"rk4"`` (the engine's integrator) or ``"solve_ivp"`` (baseline (c)): the
    controller is a sampled-data law with a delayed iterative weight update, not an ODE, so
    the Python loop still evaluates it at every ``t_k``; only the plant (3) is handed to
    ``scipy.integrate.solve_ivp`` (RK45, rtol = atol = 1e-9) over ``[t_k, t_k + dt]`` with
    ``tau`` and ``tau_w`` held, i.e. one ``solve_ivp`` call per step.
    """
    m = int(scenario["n_followers"])
    adj = np.asarray(scenario["adjacency"], float)
    a_ff, a_fl = adj[:m, :m], adj[:m, m:]
    degree = adj[:m].sum(1)
    hull = np.linalg.solve(np.diag(degree) - a_ff, a_fl)
    g, mod = scenario["gains"], scenario["model"]
    k1, k2, xi = _per3(g["k1"], m), _per3(g["k2"], m), _per3(g["xi"], m)
    big_gamma, kappa, gamma_f, td = float(g["Gamma"]), float(g["kappa"]), float(g["gamma_filter"]), int(g["td_steps"])
    mass, d_lin, d_quad, restoring = (
        _per3(mod[k], m) for k in ("m", "damping_linear", "damping_quadratic", "restoring")
    )
    v_in = np.asarray(scenario["nn"]["input_weights"], float)
    offsets = np.asarray(scenario["leaders"]["offsets"], float)
    dt = float(scenario["time"]["dt"] if dt is None else dt)
    tail_window = float(scenario["time"].get("tail_window", 20.0) if tail_window is None else tail_window)
    a_dist = np.exp(-_per3(scenario["disturbance"]["rate_c"], m) * dt)
    kick = _per3(scenario["disturbance"]["stationary_std"], m) * np.sqrt(1.0 - a_dist**2)
    if disturbance and noise is None:
        noise = np.random.default_rng(seed).standard_normal((n_steps, m, 3))
    s_basis = v_in.shape[0] + 1

    eta = _per3(scenario["initial"]["eta"], m)
    nu = _per3(scenario["initial"]["nu"], m)
    tau_w = np.zeros((m, 3))
    weights = np.zeros((td, m, s_basis, 3))  # ring buffer of W(t_{k-td}) .. W(t_{k-1})
    xi_in = np.ones((m, 7))
    phi = np.ones((m, s_basis))
    rec = {name: np.empty((n_steps, m, 3)) for name in ("eta", "nu", "e", "z1", "nn_err", "tau")}
    rec_leaders = np.empty((n_steps, offsets.shape[0], 3))
    w_step_sq = np.zeros(n_steps)

    def lumped(nu_s: np.ndarray) -> np.ndarray:
        """f = C(nu) nu + D(nu) nu + g - tau_w (13)."""
        u, v, r = nu_s[:, 0], nu_s[:, 1], nu_s[:, 2]
        cor = np.stack([-mass[:, 1] * v * r, mass[:, 0] * u * r, (mass[:, 1] - mass[:, 0]) * u * v], 1)
        return cor + (d_lin + d_quad * np.abs(nu_s)) * nu_s + restoring - tau_w

    def deriv(eta_s: np.ndarray, nu_s: np.ndarray, tau: np.ndarray, f=None) -> tuple[np.ndarray, np.ndarray]:
        c, s = np.cos(eta_s[:, 2]), np.sin(eta_s[:, 2])
        f = lumped(nu_s) if f is None else f
        return _rotate(c, s, nu_s, 1.0), (tau - f) / mass

    nu_d = nu_hat = None
    for k in range(n_steps):
        t = k * dt
        s0, c0 = math.sin(0.1 * t), math.cos(0.1 * t)
        eta0 = np.array([0.1 * t, 6.0 * s0, math.atan2(0.6 * c0, 0.1)])
        eta0_dot = np.array([0.1, 0.6 * c0, 0.1 * (-0.06 * s0) / ((0.6 * c0) ** 2 + 0.01)])
        pos = eta0 + offsets
        vel = np.broadcast_to(eta0_dot, offsets.shape)
        c, s = np.cos(eta[:, 2]), np.sin(eta[:, 2])
        z1 = _rotate(c, s, degree[:, None] * eta - a_ff @ eta - a_fl @ pos, -1.0)
        alpha = (-k1 * z1 + _rotate(c, s, a_ff @ _rotate(c, s, nu, 1.0) + a_fl @ vel, -1.0)) / degree[:, None]
        if k == 0:
            nu_d, nu_hat = alpha.copy(), nu.copy()  # nu_d(0) = alpha(0), nu_hat(0) = nu(0)
        nu_d_dot = (alpha - nu_d) / gamma_f
        xi_in[:, 1:4], xi_in[:, 4:7] = eta, nu
        phi[:, 1:] = np.tanh(0.5 * xi_in @ v_in.T)
        nu_tilde = nu_hat - nu
        w_new = kappa * weights[(k - td) % td] + big_gamma * phi[:, :, None] * nu_tilde[:, None, :]
        w_step_sq[k] = np.sum((w_new - weights[(k - 1) % td]) ** 2)
        weights[k % td] = w_new
        f_hat = np.einsum("msk,ms->mk", w_new, phi)
        tau = -k2 * (nu - nu_d) + mass * nu_d_dot + f_hat
        nu_hat_dot = (tau - f_hat - (k2 + xi) * nu_tilde) / mass
        f = lumped(nu)
        rec["eta"][k], rec["nu"][k], rec["z1"][k], rec["tau"][k] = eta, nu, z1, tau  # values at t_k
        rec["e"][k] = eta - hull @ pos
        rec["nn_err"][k] = f_hat - f
        rec_leaders[k] = pos
        if plant == "solve_ivp":
            eta, nu = _ivp_plant(deriv, eta, nu, tau, t, dt)
        else:  # RK4 with tau, tau_w held (docs/model.md §10 step 9)
            k1e, k1n = deriv(eta, nu, tau, f)
            k2e, k2n = deriv(eta + 0.5 * dt * k1e, nu + 0.5 * dt * k1n, tau)
            k3e, k3n = deriv(eta + 0.5 * dt * k2e, nu + 0.5 * dt * k2n, tau)
            k4e, k4n = deriv(eta + dt * k3e, nu + dt * k3n, tau)
            eta = eta + (dt / 6.0) * (k1e + 2.0 * k2e + 2.0 * k3e + k4e)
            nu = nu + (dt / 6.0) * (k1n + 2.0 * k2n + 2.0 * k3n + k4n)
        nu_d = nu_d + dt * nu_d_dot
        nu_hat = nu_hat + dt * nu_hat_dot
        if disturbance:
            tau_w = a_dist * tau_w + kick * noise[k]
    return _metrics(rec, rec_leaders, w_step_sq, n_steps, dt, tail_window) | {"eta": rec["eta"], "tau": rec["tau"]}


def _ivp_plant(deriv, eta, nu, tau, t, dt):
    from scipy.integrate import solve_ivp

    m = eta.shape[0]

    def rhs(_t, y):
        de, dn = deriv(y[: 3 * m].reshape(m, 3), y[3 * m :].reshape(m, 3), tau)
        return np.concatenate([de.ravel(), dn.ravel()])

    sol = solve_ivp(rhs, (t, t + dt), np.concatenate([eta.ravel(), nu.ravel()]), method="RK45", rtol=1e-9, atol=1e-9)
    y = sol.y[:, -1]
    return y[: 3 * m].reshape(m, 3), y[3 * m :].reshape(m, 3)


def _metrics(rec, leaders, w_step_sq, n_steps, dt, tail_window) -> dict[str, Any]:
    """docs/model.md §11 from the recorded trajectory, vectorised over time."""
    t = np.arange(n_steps) * dt
    tail = np.arange(n_steps) >= max(0, math.ceil((n_steps * dt - tail_window) / dt - 1e-9))
    transient = np.arange(n_steps) <= math.floor(5.0 / dt + 1e-9)
    e_norm = np.linalg.norm(rec["e"], axis=-1).max(-1)
    nn_err = np.linalg.norm(rec["nn_err"], axis=-1)
    hull_d = _hull_distance(rec["eta"][tail][..., :2], leaders[tail][..., :2])
    bad = (
        ~np.isfinite(rec["eta"]).all((1, 2))
        | ~np.isfinite(rec["tau"]).all((1, 2))
        | (np.linalg.norm(rec["nu"], axis=-1).max(-1) > 1e3)
        | (e_norm > 1e6)
    )
    over = np.nonzero(e_norm > 0.1)[0]
    out = {
        "e_tail_max": e_norm[tail].max(),
        "exy_tail_max": np.linalg.norm(rec["e"][tail][..., :2], axis=-1).max(),
        "z1_tail_max": np.linalg.norm(rec["z1"][tail], axis=-1).max(),
        "e_peak": e_norm.max(),
        "settle_time": t[over[-1]] if over.size else 0.0,
        "hull_dist_tail_max": hull_d.max(),
        "inside_hull_frac": np.mean((hull_d == 0).all(-1)),
        "nn_err_transient_max": nn_err[transient].max(),
        "nn_err_tail_rms": np.sqrt(np.mean(nn_err[tail] ** 2)),
        "w_dot_l2": np.sqrt(np.sum(w_step_sq[1:]) / dt),
        "tau_peak": np.abs(rec["tau"]).max((0, 1)),
        "tau_energy": dt * np.sum(rec["tau"] ** 2),
        "diverged": bool(bad.any()),
    }
    return out
