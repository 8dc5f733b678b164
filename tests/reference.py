"""Independent NumPy reference simulator (test oracle for auvjax).

Written from ``shared/SPEC.md`` only, without reading or importing ``auvjax``: a plain
float64 loop over time steps (and over followers / neighbours), chosen for clarity, not
speed. Section numbers ``§n`` and equation numbers ``(n)`` below are SPEC.md's (the
equation numbers are those of Peng et al. 2015).

Laws covered:
- state-feedback PNDSC (§7): filter (12), control (16), predictor (17), update law (18);
- NDSC baseline (§8): the same, with the update law driven by ``-z2``;
- output-feedback PNDSC (§9): observer (39), update law (47), virtual control (55),
  filter (56), control (58).

One step (§10), at ``t_k = k dt`` with the state at ``t_k``:
 1. leaders ``phi_l(t_k)``, ``phi_l_dot(t_k)``
 2. ``z1``, ``alpha``, ``nu_d_dot = (alpha - nu_d) / gamma``
 3. ``z2`` (or ``z2_hat``)
 4. NN basis ``phi(xi)`` (or ``phi(xi_hat)``)
 5. read ``W(t_k - t_d)``, form ``W(t_k)``, store it
 6. ``f_hat = W^T phi``
 7. ``tau`` (held over the step)
 8. predictor / observer derivatives
 9. plant: one RK4 step (default) or Euler step, tau and tau_w held
10. forward Euler for ``nu_d``, ``nu_hat`` (and ``eta_hat``)
11. disturbance update (§4)

Only NumPy is used; the file is self-contained.
"""

from __future__ import annotations

import numpy as np

# --------------------------------------------------------------------------------------
# §1 rotation
# --------------------------------------------------------------------------------------


def rot(psi: float) -> np.ndarray:
    """R(psi), eq. (4): earth <- body rotation about the z axis."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------------------
# §2 graph
# --------------------------------------------------------------------------------------


def check_graph(adj: np.ndarray, n_followers: int) -> None:
    """Reject a topology that SPEC §2 forbids (raise ValueError naming the followers)."""
    n = adj.shape[0]
    if adj.shape != (n, n):
        raise ValueError(f"adjacency must be square, got shape {adj.shape}")
    if np.any(adj < 0):
        raise ValueError("adjacency has a negative entry")
    loops = [i + 1 for i in range(n) if adj[i, i] != 0]
    if loops:
        raise ValueError(f"self-loop at node(s) {loops}")
    if np.any(adj[n_followers:, :] != 0):
        raise ValueError("leader rows of the adjacency must be zero")
    lonely = [i + 1 for i in range(n_followers) if adj[i, :].sum() <= 0]
    if lonely:
        raise ValueError(f"follower(s) {lonely} have no neighbour (d_i = 0)")
    # Assumption 1: each follower has a directed path from some leader. Information flows
    # j -> i when a_ij > 0; propagate "informed" from the leaders.
    informed = [False] * n_followers
    changed = True
    while changed:
        changed = False
        for i in range(n_followers):
            if informed[i]:
                continue
            for j in range(n):
                if adj[i, j] > 0 and (j >= n_followers or informed[j]):
                    informed[i] = True
                    changed = True
                    break
    bad = [i + 1 for i in range(n_followers) if not informed[i]]
    if bad:
        raise ValueError(f"follower(s) {bad} have no directed path from any leader (Assumption 1)")


def containment_matrix(adj: np.ndarray, n_followers: int) -> np.ndarray:
    """H = -L1^{-1} L2 from the Laplacian L = D - A = [[L1, L2], [0, 0]] (5), Lemma 1."""
    n = adj.shape[0]
    deg = adj.sum(axis=1)  # d_i, leaders included (§2)
    lap = np.diag(deg) - adj
    l1 = lap[:n_followers, :n_followers]
    l2 = lap[:n_followers, n_followers:n]
    return -np.linalg.solve(l1, l2)


# --------------------------------------------------------------------------------------
# §5 leaders
# --------------------------------------------------------------------------------------


def leaders_at(t: float, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """phi_l(t) = eta0(t) + o_l and the analytic phi_l_dot(t) = eta0_dot(t) (§5)."""
    eta0 = np.array([0.1 * t, 6.0 * np.sin(0.1 * t), np.arctan2(0.6 * np.cos(0.1 * t), 0.1)])
    psi0_dot = 0.1 * (-0.06 * np.sin(0.1 * t)) / ((0.6 * np.cos(0.1 * t)) ** 2 + 0.01)
    eta0_dot = np.array([0.1, 0.6 * np.cos(0.1 * t), psi0_dot])
    phi = eta0[None, :] + offsets  # (L, 3)
    phi_dot = np.broadcast_to(eta0_dot, offsets.shape).copy()  # offsets are constant
    return phi, phi_dot


# --------------------------------------------------------------------------------------
# §3 vehicle model
# --------------------------------------------------------------------------------------


def coriolis_times_nu(m: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """C(nu) nu = [-m22 v r, m11 u r, (m22 - m11) u v] (§3, Table 1)."""
    u, v, r = nu
    return np.array([-m[1] * v * r, m[0] * u * r, (m[1] - m[0]) * u * v])


def damping_times_nu(d_lin: np.ndarray, d_quad: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """D(nu) nu with D(nu) = diag(d_lin + d_quad |nu|) (§3)."""
    return (d_lin + d_quad * np.abs(nu)) * nu


def lumped_unknown(m, d_lin, d_quad, g, nu, tau_w) -> np.ndarray:
    """f = C(nu) nu + D(nu) nu + g(eta) - tau_w, eq. (13); g is a constant vector here."""
    return coriolis_times_nu(m, nu) + damping_times_nu(d_lin, d_quad, nu) + g - tau_w


def plant_rhs(eta, nu, tau, tau_w, m, d_lin, d_quad, g):
    """Vehicle model (3): eta_dot = R(psi) nu, M nu_dot = -C nu - D nu - g + tau + tau_w."""
    eta_dot = rot(eta[2]) @ nu
    nu_dot = (-coriolis_times_nu(m, nu) - damping_times_nu(d_lin, d_quad, nu) - g + tau + tau_w) / m
    return eta_dot, nu_dot


def plant_step(eta, nu, tau, tau_w, m, d_lin, d_quad, g, dt, integrator):
    """§10 step 9: one classical RK4 (or forward Euler) step, tau and tau_w zero-order held."""
    if integrator == "euler":
        de, dn = plant_rhs(eta, nu, tau, tau_w, m, d_lin, d_quad, g)
        return eta + dt * de, nu + dt * dn
    k1e, k1n = plant_rhs(eta, nu, tau, tau_w, m, d_lin, d_quad, g)
    k2e, k2n = plant_rhs(eta + 0.5 * dt * k1e, nu + 0.5 * dt * k1n, tau, tau_w, m, d_lin, d_quad, g)
    k3e, k3n = plant_rhs(eta + 0.5 * dt * k2e, nu + 0.5 * dt * k2n, tau, tau_w, m, d_lin, d_quad, g)
    k4e, k4n = plant_rhs(eta + dt * k3e, nu + dt * k3n, tau, tau_w, m, d_lin, d_quad, g)
    eta_new = eta + dt / 6.0 * (k1e + 2.0 * k2e + 2.0 * k3e + k4e)
    nu_new = nu + dt / 6.0 * (k1n + 2.0 * k2n + 2.0 * k3n + k4n)
    return eta_new, nu_new


# --------------------------------------------------------------------------------------
# §6 NN basis
# --------------------------------------------------------------------------------------


def nn_basis(v_in: np.ndarray, eta: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """phi(xi) = [1, sigma(V xi)], xi = [1, eta, nu], sigma(x) = (1 - e^-x)/(1 + e^-x) (§6)."""
    nn_input = np.concatenate(([1.0], eta, nu))  # (7,)
    x = v_in @ nn_input  # (n_hidden,)
    sig = (1.0 - np.exp(-x)) / (1.0 + np.exp(-x))
    return np.concatenate(([1.0], sig))  # (s,) = (n_hidden + 1,)


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------


def _per_follower(value, n_followers: int) -> np.ndarray:
    """Broadcast a 3-vector (or an (M, 3) array) of parameters to shape (M, 3)."""
    arr = np.asarray(value, dtype=np.float64)
    return np.broadcast_to(arr, (n_followers, 3)).copy()


# --------------------------------------------------------------------------------------
# the simulator
# --------------------------------------------------------------------------------------


def reference_simulate(
    scenario: dict,
    law: str = "pndsc",
    feedback: str = "state",
    n_steps: int = 2000,
    dt: float | None = None,
    td_steps: int | None = None,
    disturbance: bool = False,
    noise=None,
    integrator: str = "rk4",
    nu_hat0: str = "nu",
    update_sign: float = 1.0,
) -> dict:
    """Simulate one run of the containment loop per SPEC §10 and return every step.

    Args:
      scenario: the dict of ``scenarios/paper.json``.
      law: ``"pndsc"`` (§7, update law (18)) or ``"ndsc"`` (§8).
      feedback: ``"state"`` (§7/§8) or ``"output"`` (§9, PNDSC only).
      n_steps: number of steps N; rows k = 0..N-1 are the values at t_k = k dt.
      dt: step; defaults to ``scenario["time"]["dt"]``.
      td_steps: delay n_d of the update law, t_d = n_d dt (Remark 5); defaults to
        ``scenario["gains"]["td_steps"]``. Must be >= 1.
      disturbance: if False, tau_w = 0 always; if True, ``noise`` must be given.
      noise: pre-drawn standard normals, shape (n_steps, M, 3); ``noise[k]`` is the n of
        the step-11 update tau_w(t_{k+1}) = a tau_w(t_k) + sigma sqrt(1 - a^2) n.
      integrator: ``"rk4"`` (default) or ``"euler"`` for the plant (step 9).
      nu_hat0: state-feedback predictor start, ``"nu"`` (nu_hat(0) = nu(0), the SPEC
        default) or ``"nu_d"`` (nu_hat(0) = nu_d(0) = alpha(0)).
      update_sign: sign of the correction term of the output-feedback update law (47);
        +1 is the SPEC's, -1 is allowed for the sign study.

    Returns:
      dict of float64 arrays, one row per step (value at the START of step k, i.e. the
      state at t_k and the quantities step k computes from it): ``t`` (N,), ``eta``,
      ``nu``, ``e``, ``z1``, ``z2``, ``alpha``, ``nu_d``, ``f``, ``f_hat``, ``tau``,
      ``nu_hat``, ``tau_w`` (N, M, 3), ``eta_hat`` (N, M, 3; output feedback only),
      ``W`` (N, M, s, 3), ``leaders`` (N, L, 3); and ``final``: the state after the last
      step (``eta``, ``nu``, ``nu_d``, ``nu_hat``, and ``eta_hat`` in output feedback).
    """
    if law not in ("pndsc", "ndsc"):
        raise ValueError(f"law must be 'pndsc' or 'ndsc', got {law!r}")
    if feedback not in ("state", "output"):
        raise ValueError(f"feedback must be 'state' or 'output', got {feedback!r}")
    if feedback == "output" and law != "pndsc":
        raise ValueError("output feedback is defined for PNDSC only (§9)")
    if integrator not in ("rk4", "euler"):
        raise ValueError(f"integrator must be 'rk4' or 'euler', got {integrator!r}")
    if nu_hat0 not in ("nu", "nu_d"):
        raise ValueError(f"nu_hat0 must be 'nu' or 'nu_d', got {nu_hat0!r}")
    output_fb = feedback == "output"

    # ---- scenario -------------------------------------------------------------------
    n_f = int(scenario["n_followers"])  # M
    n_l = int(scenario["n_leaders"])  # N - M
    adj = np.asarray(scenario["adjacency"], dtype=np.float64)
    if adj.shape != (n_f + n_l, n_f + n_l):
        raise ValueError(f"adjacency shape {adj.shape} does not match M + L = {n_f + n_l}")
    check_graph(adj, n_f)
    deg = adj.sum(axis=1)[:n_f]  # d_i: follower in-degree, leaders included (§2)
    h_mat = containment_matrix(adj, n_f)  # (M, L)

    model = scenario["model"]
    m_all = _per_follower(model["m"], n_f)  # diag of M_i, known to the controller
    dl_all = _per_follower(model["damping_linear"], n_f)
    dq_all = _per_follower(model["damping_quadratic"], n_f)
    g_all = _per_follower(model["restoring"], n_f)  # g(eta) = constant vector (0 here)

    offsets = np.asarray(scenario["leaders"]["offsets"], dtype=np.float64)  # (L, 3)
    v_in = np.asarray(scenario["nn"]["input_weights"], dtype=np.float64)  # V (n_hidden, 7)
    s = v_in.shape[0] + 1  # basis length

    gains = scenario["gains"]
    k1 = _per_follower(gains["k1"], n_f)
    k2 = _per_follower(gains["k2"], n_f)
    xi_gain = _per_follower(gains["xi"], n_f)  # predictor gain xi_i of (17), not the NN input
    big_gamma = float(gains["Gamma"])
    kappa = float(gains["kappa"])
    gamma_f = float(gains["gamma_filter"])  # gamma_i1 (12) = gamma_i2 (56)
    ko1 = _per_follower(gains["K1_observer"], n_f)
    ko2 = _per_follower(gains["K2_observer"], n_f)

    if dt is None:
        dt = float(scenario["time"]["dt"])
    dt = float(dt)
    if td_steps is None:
        td_steps = int(gains["td_steps"])
    td_steps = int(td_steps)
    if td_steps < 1:
        raise ValueError("td_steps must be >= 1 (t_d = n_d dt > 0, Remark 5)")

    # ---- disturbance (§4) ------------------------------------------------------------
    dist = scenario["disturbance"]
    a_dist = np.exp(-np.asarray(dist["rate_c"], dtype=np.float64) * dt)  # (3,)
    sig_dist = np.asarray(dist["stationary_std"], dtype=np.float64)  # (3,)
    if disturbance:
        if noise is None:
            raise ValueError("disturbance=True needs noise of shape (n_steps, M, 3)")
        noise = np.asarray(noise, dtype=np.float64)
        if noise.shape != (n_steps, n_f, 3):
            raise ValueError(f"noise must have shape {(n_steps, n_f, 3)}, got {noise.shape}")

    # ---- state at t = 0 --------------------------------------------------------------
    eta = np.array(scenario["initial"]["eta"], dtype=np.float64).reshape(n_f, 3)
    nu = np.array(scenario["initial"]["nu"], dtype=np.float64).reshape(n_f, 3)
    nu_d = np.zeros((n_f, 3))  # set to alpha(0) at step 0 (12)/(56)
    if output_fb:
        eta_hat = eta.copy()  # [choice] eta_hat(0) = eta(0) (§9)
        nu_hat = np.zeros((n_f, 3))  # [choice] nu_hat(0) = 0 (§9)
    else:
        eta_hat = None
        nu_hat = nu.copy()  # [choice] nu_hat(0) = nu(0) (§7); "nu_d" option set at step 0
    tau_w = np.zeros((n_f, 3))  # tau_w(0) = 0 (§4)

    # ---- output arrays ---------------------------------------------------------------
    out = {
        "t": np.arange(n_steps, dtype=np.float64) * dt,
        "eta": np.zeros((n_steps, n_f, 3)),
        "nu": np.zeros((n_steps, n_f, 3)),
        "e": np.zeros((n_steps, n_f, 3)),
        "z1": np.zeros((n_steps, n_f, 3)),
        "z2": np.zeros((n_steps, n_f, 3)),
        "alpha": np.zeros((n_steps, n_f, 3)),
        "nu_d": np.zeros((n_steps, n_f, 3)),
        "f": np.zeros((n_steps, n_f, 3)),
        "f_hat": np.zeros((n_steps, n_f, 3)),
        "tau": np.zeros((n_steps, n_f, 3)),
        "nu_hat": np.zeros((n_steps, n_f, 3)),
        "W": np.zeros((n_steps, n_f, s, 3)),  # doubles as the weight history buffer
        "leaders": np.zeros((n_steps, n_l, 3)),
        "tau_w": np.zeros((n_steps, n_f, 3)),
    }
    if output_fb:
        out["eta_hat"] = np.zeros((n_steps, n_f, 3))
    w_hist = out["W"]  # W(t_k) for follower i is w_hist[k, i]; W(t) = 0 for t < 0 (§7)

    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n_steps):
            t = k * dt
            # -- step 1: leaders ------------------------------------------------------
            phi_l, phi_l_dot = leaders_at(t, offsets)  # (L, 3) each

            # -- step 2: z1, alpha, filter derivative ---------------------------------
            # velocities the virtual control uses for follower neighbours: measured nu
            # in state feedback (11), observed nu_hat in output feedback (55).
            nu_nbr = nu_hat if output_fb else nu
            z1 = np.zeros((n_f, 3))
            alpha = np.zeros((n_f, 3))
            for i in range(n_f):
                rt_i = rot(eta[i, 2]).T
                pos_sum = np.zeros(3)  # sum_j a_ij (eta_i - eta_j) + sum_l a_il (eta_i - phi_l)
                vel_sum = np.zeros(3)  # sum_j a_ij R(psi_j) nu_j + sum_l a_il phi_l_dot
                for j in range(n_f):
                    if adj[i, j] != 0:
                        pos_sum += adj[i, j] * (eta[i] - eta[j])
                        vel_sum += adj[i, j] * (rot(eta[j, 2]) @ nu_nbr[j])
                for l in range(n_l):
                    a_il = adj[i, n_f + l]
                    if a_il != 0:
                        pos_sum += a_il * (eta[i] - phi_l[l])
                        vel_sum += a_il * phi_l_dot[l]
                z1[i] = rt_i @ pos_sum  # §7 surface error (z1 uses measured eta in §9 too)
                alpha[i] = (-k1[i] * z1[i] + rt_i @ vel_sum) / deg[i]  # (11) / (55)
            if k == 0:
                nu_d = alpha.copy()  # nu_d(0) = alpha(0), (12) / (56)
                if not output_fb and nu_hat0 == "nu_d":
                    nu_hat = nu_d.copy()  # option: nu_hat(0) = nu_d(0) (§7)
            nu_d_dot = (alpha - nu_d) / gamma_f  # (12): gamma nu_d_dot = alpha - nu_d

            # -- step 3: z2 (or z2_hat) -----------------------------------------------
            z2 = (nu_hat - nu_d) if output_fb else (nu - nu_d)  # (58) z2_hat / §7 z2

            # containment error (7) and lumped unknown dynamics (13), diagnostics only
            e = eta - h_mat @ phi_l
            f_true = np.zeros((n_f, 3))
            for i in range(n_f):
                f_true[i] = lumped_unknown(m_all[i], dl_all[i], dq_all[i], g_all[i], nu[i], tau_w[i])

            tau = np.zeros((n_f, 3))
            f_hat = np.zeros((n_f, 3))
            nu_hat_dot = np.zeros((n_f, 3))
            eta_hat_dot = np.zeros((n_f, 3))
            for i in range(n_f):
                rt_i = rot(eta[i, 2]).T
                # -- step 4: basis ----------------------------------------------------
                if output_fb:
                    basis = nn_basis(v_in, eta_hat[i], nu_hat[i])  # phi(xi_hat) (§9)
                    eta_tilde = eta_hat[i] - eta[i]
                    body_eta_tilde = rt_i @ eta_tilde  # R^T(psi_i) eta_tilde
                else:
                    basis = nn_basis(v_in, eta[i], nu[i])  # phi(xi) (§6)
                    nu_tilde = nu_hat[i] - nu[i]  # prediction error (17)

                # -- step 5: W(t_k) = kappa W(t_k - t_d) + correction -----------------
                w_old = w_hist[k - td_steps, i] if k - td_steps >= 0 else np.zeros((s, 3))
                if output_fb:
                    w_new = kappa * w_old + update_sign * big_gamma * np.outer(basis, body_eta_tilde)  # (47)
                elif law == "pndsc":
                    w_new = kappa * w_old + big_gamma * np.outer(basis, nu_tilde)  # (18)
                else:
                    w_new = kappa * w_old - big_gamma * np.outer(basis, z2[i])  # §8 NDSC
                w_hist[k, i] = w_new

                # -- step 6: NN estimate ----------------------------------------------
                f_hat[i] = w_new.T @ basis

                # -- step 7: control --------------------------------------------------
                tau[i] = -k2[i] * z2[i] + m_all[i] * nu_d_dot[i] + f_hat[i]  # (16)
                if output_fb:
                    tau[i] += m_all[i] * (ko2[i] * body_eta_tilde)  # (58) extra term

                # -- step 8: predictor / observer derivatives -------------------------
                if output_fb:
                    eta_hat_dot[i] = -ko1[i] * eta_tilde + rot(eta[i, 2]) @ nu_hat[i]  # (39)
                    nu_hat_dot[i] = -ko2[i] * body_eta_tilde + (tau[i] - f_hat[i]) / m_all[i]  # (39)
                else:
                    # (17): M nu_hat_dot = tau - W^T phi - (k2 + xi) nu_tilde (runs unused in NDSC)
                    nu_hat_dot[i] = (tau[i] - f_hat[i] - (k2[i] + xi_gain[i]) * nu_tilde) / m_all[i]

            # ---- record the values at t_k -------------------------------------------
            out["eta"][k] = eta
            out["nu"][k] = nu
            out["e"][k] = e
            out["z1"][k] = z1
            out["z2"][k] = z2
            out["alpha"][k] = alpha
            out["nu_d"][k] = nu_d
            out["f"][k] = f_true
            out["f_hat"][k] = f_hat
            out["tau"][k] = tau
            out["nu_hat"][k] = nu_hat
            out["leaders"][k] = phi_l
            out["tau_w"][k] = tau_w
            if output_fb:
                out["eta_hat"][k] = eta_hat

            # -- step 9: plant --------------------------------------------------------
            eta_next = np.zeros_like(eta)
            nu_next = np.zeros_like(nu)
            for i in range(n_f):
                eta_next[i], nu_next[i] = plant_step(
                    eta[i],
                    nu[i],
                    tau[i],
                    tau_w[i],
                    m_all[i],
                    dl_all[i],
                    dq_all[i],
                    g_all[i],
                    dt,
                    integrator,
                )

            # -- step 10: forward Euler for filter, predictor/observer ----------------
            nu_d = nu_d + dt * nu_d_dot
            nu_hat = nu_hat + dt * nu_hat_dot
            if output_fb:
                eta_hat = eta_hat + dt * eta_hat_dot
            eta, nu = eta_next, nu_next

            # -- step 11: disturbance (§4, exact Gauss-Markov discretisation) ---------
            if disturbance:
                tau_w = a_dist * tau_w + sig_dist * np.sqrt(1.0 - a_dist**2) * noise[k]

    final = {
        "eta": eta.copy(),
        "nu": nu.copy(),
        "nu_d": nu_d.copy(),
        "nu_hat": nu_hat.copy(),
    }
    if output_fb:
        final["eta_hat"] = eta_hat.copy()
    out["final"] = final
    return out


if __name__ == "__main__":  # quick manual check: python tests/reference.py [scenario.json]
    import json
    import sys
    import time

    path = sys.argv[1] if len(sys.argv) > 1 else "../shared/scenarios/paper.json"
    with open(path) as fh:
        scen = json.load(fh)
    t0 = time.perf_counter()
    res = reference_simulate(scen, n_steps=2000)
    print(
        f"2000 steps in {time.perf_counter() - t0:.2f} s; final max ||e_i|| =",
        np.linalg.norm(res["e"][-1], axis=-1).max(),
    )
