"""Independent NumPy reference simulator (test oracle for auvjax).

Written from the system's definition only (the project's SPEC.md, which docs/model.md
restates section for section), without reading or importing ``auvjax``: a plain float64
loop over time steps (and over followers / neighbours), chosen for clarity, not speed.
Section numbers ``§n`` below are docs/model.md's; equation numbers ``(n)`` are those of
Peng et al. 2015.

Laws covered:
- state-feedback PNDSC (§7): filter (12), control (16), predictor (17), update law (18);
- NDSC baseline (§8): the same, with the update law driven by ``-z2``;
- output-feedback PNDSC (§9): observer (39), update law (47), virtual control (55),
  filter (56), control (58);
- §17 ``dsc`` (no learning): PNDSC with ``f_hat = 0`` (no weights, no predictor);
- §17 ``mbdsc`` (known model): PNDSC with ``f_hat_i = (1 + eps_i)(C_i nu_i + D_i nu_i + g_i)``,
  the follower's own plant coefficients, never tau_w (no weights, no predictor);
- §17 ``dopndsc``: a distributed hull-target observer ``(chi_i, w_i)`` (lazy Jacobi rate,
  saturated to ``obs_rate_max``; neighbours exchange ``(chi_j(k), w_j(k-1))``) and local
  PNDSC tracking of ``chi_i`` (``z1 = R^T (eta_i - chi_i)``, ``alpha = -k1 z1 + R^T w_i``),
  with the observer's stability check ``rho(G) < 1`` before simulating.

One step (§10), at ``t_k = k dt`` with the state at ``t_k``:
 1. leaders ``phi_l(t_k)``, ``phi_l_dot(t_k)``
 2. ``z1``, ``alpha``, ``nu_d_dot = (alpha - nu_d) / gamma`` (``dopndsc``: first the
    observer residual ``s_i`` and rate ``w_i(k)``, then ``z1``, ``alpha`` from ``chi_i(k)``, ``w_i(k)``)
 3. ``z2`` (or ``z2_hat``)
 4. NN basis ``phi(xi)`` (or ``phi(xi_hat)``)
 5. read ``W(t_k - t_d)``, form ``W(t_k)``, store it (not in ``dsc`` / ``mbdsc``)
 6. ``f_hat = W^T phi`` (``dsc``: 0; ``mbdsc``: the scaled known model)
 7. ``tau`` (held over the step)
 8. predictor / observer derivatives (no predictor in ``dsc`` / ``mbdsc``)
 9. plant: one RK4 step (default) or Euler step, tau and tau_w held
10. forward Euler for ``nu_d``, ``nu_hat`` (and ``eta_hat``; ``dopndsc``:
    ``chi(k+1) = chi(k) + dt w(k)``, and ``w(k)`` becomes the next step's ``w(k-1)``)
11. disturbance update (§4)

Extensions beyond the paper (every default reproduces the above bit for bit):
- §15 communication channel: per-node transmission periods, follower event trigger,
  fixed (scalar / N x N) or acoustic delays with clipping to ``max_delay_steps``, loss
  given as an explicit ``lost`` mask (the oracle draws no random numbers), zero-order
  hold of the newest message received; the law uses the held copies ``m~_ij(k)`` of
  neighbours' ``(eta_j, R(psi_j) nu_j)`` (``nu_hat_j`` in output feedback) and of the
  leaders' ``(phi_l, phi_l_dot)``; ``e_i`` and the plant use true states.
- §15 switching topologies: periodic (dwell times rounded to whole steps) or a given mode
  sequence (Markov); the mode in force sets ``a_ij``, ``d_i`` and ``H``.
- §16 actuators: saturation -> rate limit -> first-order lag per follower and axis, the
  predictor/observer fed the applied (default) or the commanded force, and the optional
  anti-windup auxiliary system ``zeta`` that compensates the law's ``z2``.
- §17 with a channel: ``dopndsc``'s follower messages are ``(chi_j(k), w_j(k-1))`` in place
  of ``(eta_j, R(psi_j) nu_j)`` (the trigger norm runs over those six numbers; initial held
  copies ``(chi_j(0), 0)``; acoustic delays still from the true positions); with switching,
  the observer uses the ``a_ij``, ``d_i`` of the mode in force and every mode is checked.
With §15/§16 active, one step reads: 1. leaders; 1a. messages ``m_j(k)``, transmissions,
delays, arrivals, held copies; 1b. mode in force; 2.-7. as above from the held copies (7a:
actuator chain ``tau -> tau_a``); 8. predictor/observer with ``tau_a`` or ``tau``; 9. plant
with ``tau_a``; 10. Euler also for ``zeta``; 11. as above.

Metric helpers: ``reference_run_metrics`` (§11, plus §17's ``obs_err_target_tail_max``),
``reference_comm_metrics`` (§15) and ``reference_actuator_metrics`` (§16). §17 observer
helpers: ``dopndsc_spectral_radius``, ``dopndsc_max_stable_c``, ``check_dopndsc``.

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
    """Reject a topology that docs/model.md §2 forbids (raise ValueError naming the followers)."""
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


def _whole(value, name: str) -> np.ndarray:
    """``value`` as an int64 array; ValueError unless every entry is a finite whole number."""
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)) or np.any(arr != np.round(arr)):
        raise ValueError(f"{name} must hold whole numbers, got {value!r}")
    return arr.astype(np.int64)


def _probability(value, name: str) -> np.ndarray:
    """``value`` as a float array; ValueError unless every entry lies in [0, 1]."""
    arr = np.asarray(value, dtype=np.float64)
    if np.any(~((arr >= 0.0) & (arr <= 1.0))):  # NaN fails too
        raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
    return arr


def _positive(value, name: str, n_followers: int, allow_zero: bool = False) -> np.ndarray:
    """A per-follower (M, 3) parameter that must be > 0 (or >= 0 with ``allow_zero``)."""
    arr = _per_follower(value, n_followers)
    ok = (arr >= 0.0) if allow_zero else (arr > 0.0)
    if not np.all(ok):  # NaN fails too
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {value!r}")
    return arr


def tail_start(n_steps: int, dt: float, tail_window: float) -> int:
    """First sample of the tail window [T - T_tail, T], T = n_steps dt: k >= ceil((T - T_tail) / dt) (§11)."""
    return min(n_steps, max(0, int(np.ceil((n_steps * dt - tail_window) / dt))))


# --------------------------------------------------------------------------------------
# §15 switching topologies
# --------------------------------------------------------------------------------------


def switching_schedule(scenario: dict, adj, n_followers: int, n_nodes: int, n_steps: int, dt: float, modes=None):
    """The mode adjacencies and the 0-based mode in force at each step (§15).

    Without ``scenario["switching"]`` there is one mode, the fixed ``adjacency``. Periodic:
    dwell T_m rounded to whole steps, round(T_m / dt) (half to even), mode 1 first, cycling;
    ``modes`` (an (n_steps,) int array) overrides it. Markov: ``modes`` is required, since the
    oracle draws no random numbers. Every mode is checked against §2 up front.

    Returns:
      (list of (N, N) float arrays, (n_steps,) int64 array of mode indices).
    """
    sw = scenario.get("switching")
    if sw is None:
        if modes is not None:
            raise ValueError("modes= was given but the scenario has no 'switching'")
        if adj is None:
            raise ValueError("the scenario needs 'adjacency' (or 'switching')")
        return [adj], np.zeros(n_steps, dtype=np.int64)

    mode_adjs = []
    for m, a in enumerate(sw["modes"]):
        a = np.asarray(a, dtype=np.float64)
        if a.shape != (n_nodes, n_nodes):
            raise ValueError(f"switching mode {m + 1}: adjacency shape {a.shape}, expected {(n_nodes, n_nodes)}")
        try:
            check_graph(a, n_followers)
        except ValueError as exc:
            raise ValueError(f"switching mode {m + 1}: {exc}") from exc
        mode_adjs.append(a)
    n_modes = len(mode_adjs)
    if n_modes == 0:
        raise ValueError("switching.modes is empty")
    dwell_s = np.asarray(sw["dwell_s"], dtype=np.float64).reshape(-1)
    if dwell_s.shape != (n_modes,):
        raise ValueError(f"switching.dwell_s needs one value per mode ({n_modes}), got {sw['dwell_s']!r}")
    if not np.all(dwell_s > 0.0):
        raise ValueError(f"switching.dwell_s must be > 0, got {sw['dwell_s']!r}")
    kind = sw.get("kind", "periodic")
    if kind not in ("periodic", "markov"):
        raise ValueError(f"switching.kind must be 'periodic' or 'markov', got {kind!r}")

    if modes is not None:
        seq = _whole(modes, "modes")
        if seq.shape != (n_steps,):
            raise ValueError(f"modes must have shape {(n_steps,)}, got {seq.shape}")
        if np.any((seq < 0) | (seq >= n_modes)):
            raise ValueError(f"modes must lie in 0..{n_modes - 1}")
        return mode_adjs, seq
    if kind == "markov":
        raise ValueError("markov switching is random: pass modes= (the mode index at every step)")
    dwell_steps = [int(np.rint(t / dt)) for t in dwell_s]
    if min(dwell_steps) < 1:
        raise ValueError(f"switching.dwell_s rounds to zero steps at dt = {dt}: {sw['dwell_s']!r}")
    cycle = np.concatenate([np.full(n, m, dtype=np.int64) for m, n in enumerate(dwell_steps)])
    seq = cycle[np.arange(n_steps) % cycle.size]
    return mode_adjs, seq


# --------------------------------------------------------------------------------------
# §15 communication channel
# --------------------------------------------------------------------------------------


def comm_config(scenario: dict, n_followers: int, n_nodes: int, graph: np.ndarray) -> dict:
    """Read and check ``scenario["comm"]`` (§15); every key optional, defaults = ideal channel.

    ``graph`` is the (M, N) bool mask of edges (a_ij > 0 in some mode): matrix delay entries
    off it are ignored (neither checked nor used).
    """
    comm = scenario.get("comm") or {}
    period = _whole(comm.get("period_steps", 1), "comm.period_steps")
    if period.ndim == 0:
        period = np.full(n_nodes, int(period), dtype=np.int64)
    elif period.shape != (n_nodes,):
        raise ValueError(f"comm.period_steps must be a scalar or {n_nodes} values, got shape {period.shape}")
    if np.any(period < 1):
        raise ValueError(f"comm.period_steps must be >= 1, got {period.tolist()}")

    max_delay = comm.get("max_delay_steps")
    if max_delay is not None:
        max_delay = int(_whole(max_delay, "comm.max_delay_steps"))
        if max_delay < 0:
            raise ValueError(f"comm.max_delay_steps must be >= 0, got {max_delay}")

    delay_raw = _whole(comm.get("delay_steps", 0), "comm.delay_steps")
    if delay_raw.ndim == 0:
        delay = np.full((n_followers, n_nodes), int(delay_raw), dtype=np.int64)
        checked = np.ones((n_followers, n_nodes), dtype=bool)
    elif delay_raw.shape == (n_nodes, n_nodes):
        delay = delay_raw[:n_followers].copy()
        checked = graph
    else:
        raise ValueError(f"comm.delay_steps must be a scalar or {n_nodes}x{n_nodes}, got shape {delay_raw.shape}")
    if np.any(delay[checked] < 0):
        raise ValueError("comm.delay_steps must be >= 0")
    if max_delay is not None and np.any(delay[checked] > max_delay):
        raise ValueError(f"comm.delay_steps must be <= comm.max_delay_steps = {max_delay}")
    delay = np.where(graph, delay, 0)  # off-graph pairs: ideal channel (never used by the law)

    trigger = comm.get("trigger")
    if trigger is not None:
        try:
            trigger = tuple(float(trigger[c]) for c in ("c0", "c1", "c2"))
        except KeyError as exc:
            raise ValueError(f"comm.trigger needs c0, c1 and c2, missing {exc}") from exc

    loss = comm.get("loss")
    if loss is not None:
        model = loss.get("model")
        if model == "bernoulli":
            p = _probability(loss["p"], "comm.loss.p")
            if p.ndim != 0 and p.shape != (n_nodes, n_nodes):
                raise ValueError(f"comm.loss.p must be a scalar or {n_nodes}x{n_nodes}, got shape {p.shape}")
        elif model == "gilbert_elliott":
            for key in ("p_gb", "p_bg", "loss_good", "loss_bad"):
                _probability(loss[key], f"comm.loss.{key}")
        else:
            raise ValueError(f"comm.loss.model must be 'bernoulli' or 'gilbert_elliott', got {model!r}")

    acoustic = comm.get("acoustic")
    if acoustic is not None:
        speed = float(acoustic["sound_speed"])
        base = float(acoustic.get("base_delay_s", 0.0))
        if not speed > 0.0:
            raise ValueError(f"comm.acoustic.sound_speed must be > 0, got {speed}")
        if not (base >= 0.0 and np.isfinite(base)):
            raise ValueError(f"comm.acoustic.base_delay_s must be >= 0, got {base}")
        acoustic = (speed, base)

    return {
        "period": period,
        "max_delay": max_delay,
        "delay": delay,
        "trigger": trigger,
        "loss": loss,
        "acoustic": acoustic,
    }


def acoustic_delay_steps(p_i: np.ndarray, p_j: np.ndarray, sound_speed: float, base_delay_s: float, dt: float) -> float:
    """d_ij(s) = ceil((||p_i - p_j||_xy / sound_speed + base_delay_s) / dt), before clipping (§15).

    Returned as a float so that a non-finite position gives a non-finite delay.
    """
    dist = np.sqrt((p_i[0] - p_j[0]) ** 2 + (p_i[1] - p_j[1]) ** 2)
    return float(np.ceil((dist / sound_speed + base_delay_s) / dt))


def node_messages(eta: np.ndarray, nu_sent: np.ndarray, phi_l: np.ndarray, phi_l_dot: np.ndarray) -> np.ndarray:
    """m_j(k) for every node, shape (N, 6) (§15).

    Follower j: (eta_j, R(psi_j) nu_j), with nu_sent = nu (state feedback) or nu_hat
    (output feedback); leader l: (phi_l, phi_l_dot).
    """
    n_f, n_l = eta.shape[0], phi_l.shape[0]
    msgs = np.zeros((n_f + n_l, 6))
    for j in range(n_f):
        msgs[j, :3] = eta[j]
        msgs[j, 3:] = rot(eta[j, 2]) @ nu_sent[j]
    for l in range(n_l):
        msgs[n_f + l, :3] = phi_l[l]
        msgs[n_f + l, 3:] = phi_l_dot[l]
    return msgs


def observer_messages(chi: np.ndarray, w_prev: np.ndarray, phi_l: np.ndarray, phi_l_dot: np.ndarray) -> np.ndarray:
    """m_j(k) for every node under §17 ``dopndsc``, shape (N, 6).

    Follower j: (chi_j(k), w_j(k-1)), its observer state and previous (saturated) rate;
    leader l: (phi_l, phi_l_dot) as in §15.
    """
    n_f, n_l = chi.shape[0], phi_l.shape[0]
    msgs = np.zeros((n_f + n_l, 6))
    msgs[:n_f, :3] = chi
    msgs[:n_f, 3:] = w_prev
    msgs[n_f:, :3] = phi_l
    msgs[n_f:, 3:] = phi_l_dot
    return msgs


# --------------------------------------------------------------------------------------
# §16 actuators
# --------------------------------------------------------------------------------------


def actuator_config(scenario: dict, n_followers: int, dt: float) -> dict:
    """Read and check ``scenario["actuators"]`` and ``gains.anti_windup`` (§16)."""
    act = scenario.get("actuators") or {}
    tau_max = act.get("tau_max")
    if tau_max is not None:
        tau_max = _positive(tau_max, "actuators.tau_max", n_followers)
    rate_max = act.get("rate_max")
    if rate_max is not None:
        rate_max = _positive(rate_max, "actuators.rate_max", n_followers)
    t_a = act.get("time_constant", 0.0)
    t_a = _positive(0.0 if t_a is None else t_a, "actuators.time_constant", n_followers, allow_zero=True)
    lag_on = t_a > 0.0
    lag_a = np.where(lag_on, np.exp(-dt / np.where(lag_on, t_a, 1.0)), 0.0)  # a = exp(-dt / T_a)
    predictor_input = act.get("predictor_input", "applied")
    if predictor_input is None:
        predictor_input = "applied"
    if predictor_input not in ("applied", "commanded"):
        raise ValueError(f"actuators.predictor_input must be 'applied' or 'commanded', got {predictor_input!r}")
    aw = scenario["gains"].get("anti_windup")
    k_zeta = None
    if aw is not None:
        k_zeta = _positive(aw["K_zeta"], "gains.anti_windup.K_zeta", n_followers)
    return {
        "tau_max": tau_max,
        "rate_max": rate_max,
        "lag_on": lag_on,
        "lag_a": lag_a,
        "predictor_input": predictor_input,
        "k_zeta": k_zeta,
        "active": tau_max is not None or rate_max is not None or bool(np.any(lag_on)),
    }


def actuator_step(tau_cmd, u_prev, tau_a_prev, tau_max, rate_max, lag_a, lag_on, dt):
    """One step of the §16 chain for one follower (3 axes): sat -> rate limit -> lag.

    u(k) = clip(sat(tau_cmd), u(k-1) - r_max dt, u(k-1) + r_max dt);
    tau_a(k) = a tau_a(k-1) + (1 - a) u(k) where T_a > 0, else tau_a(k) = u(k).
    ``tau_max`` / ``rate_max`` None means unlimited. Returns (u(k), tau_a(k)).
    """
    u = np.asarray(tau_cmd, dtype=np.float64).copy()
    if tau_max is not None:
        u = np.clip(u, -tau_max, tau_max)
    if rate_max is not None:
        u = np.clip(u, u_prev - rate_max * dt, u_prev + rate_max * dt)
    tau_a = np.where(lag_on, lag_a * tau_a_prev + (1.0 - lag_a) * u, u)
    return u, tau_a


# --------------------------------------------------------------------------------------
# §17 dopndsc: the distributed hull-target observer
# --------------------------------------------------------------------------------------

AXES = ("x", "y", "psi")

# Peak leader speed per axis over all t (§5): x_dot = 0.1; |y_dot| = 0.6 |cos(0.1 t)| <= 0.6;
# |psi0_dot| = 0.006 |sin(0.1 t)| / (0.36 cos^2(0.1 t) + 0.01), which grows as cos^2 -> 0, so
# its supremum is 0.006 / 0.01 = 0.6 rad/s (at cos(0.1 t) = 0). Offsets are constant.
LEADER_PEAK_SPEED = np.array([0.1, 0.6, 0.6])


def dopndsc_config(gains: dict) -> tuple[np.ndarray, np.ndarray | None]:
    """``gains.c_obs`` (3 values or a scalar, default 20 1/s) and ``gains.obs_rate_max``
    (3 values, or None = no limit, the default), as float arrays (3,) (§17).

    Refuses an ``obs_rate_max`` at or below the leaders' peak speed on some axis (it would
    keep the estimate from following them), naming the axis.
    """
    c_raw = gains.get("c_obs", 20.0)
    c_obs = np.broadcast_to(np.asarray(20.0 if c_raw is None else c_raw, dtype=np.float64), (3,)).copy()
    w_raw = gains.get("obs_rate_max")
    if w_raw is None:
        return c_obs, None
    w_max = np.broadcast_to(np.asarray(w_raw, dtype=np.float64), (3,)).copy()
    for a in range(3):
        if not w_max[a] > LEADER_PEAK_SPEED[a]:  # NaN fails too
            raise ValueError(
                f"gains.obs_rate_max on axis {AXES[a]} ({w_max[a]}) is at or below the leaders' peak "
                f"speed there ({LEADER_PEAK_SPEED[a]}): the observer could not follow them"
            )
    return c_obs, w_max


def dopndsc_step_matrix(adj: np.ndarray, n_followers: int, c: float, dt: float) -> np.ndarray:
    """G = [[I - h (I - P), dt P], [-c (I - P), P]], P = (I + D^-1 A_ff) / 2, h = c dt (§17).

    The unsaturated observer's step on (chi, w(k-1)) for one axis: with s = D chi - A_ff chi
    (leaders' terms dropped, they are inputs), w(k) = P w(k-1) - c (I - P) chi(k), since
    (1/2) D^-1 (A_ff w - c (D - A_ff) chi) + w/2 = P w - c (I - P) chi; then
    chi(k+1) = chi(k) + dt w(k).
    """
    adj = np.asarray(adj, dtype=np.float64)
    m = n_followers
    deg = adj[:m].sum(axis=1)  # d_i, leaders included (§2)
    a_ff = adj[:m, :m]
    eye = np.eye(m)
    p = 0.5 * (eye + a_ff / deg[:, None])
    h = c * dt
    top = np.hstack([eye - h * (eye - p), dt * p])
    bottom = np.hstack([-c * (eye - p), p])
    return np.vstack([top, bottom])


def dopndsc_spectral_radius(adj: np.ndarray, n_followers: int, c, dt: float):
    """rho(G) of the §17 observer step for each value of ``c`` (a scalar gives a float,
    an array, e.g. the 3 axes of ``c_obs``, an array of the same shape)."""
    c_arr = np.asarray(c, dtype=np.float64)
    rho = np.zeros(c_arr.shape)
    for idx in np.ndindex(c_arr.shape):
        g = dopndsc_step_matrix(adj, n_followers, float(c_arr[idx]), dt)
        rho[idx] = np.max(np.abs(np.linalg.eigvals(g)))
    return float(rho) if c_arr.ndim == 0 else rho


def dopndsc_max_stable_c(adj: np.ndarray, n_followers: int, dt: float, rel_tol: float = 1e-9) -> float:
    """The largest c with rho(G) < 1, found numerically (§17).

    rho(G) -> 1 from below as c -> 0+ (the observer's slow mode is ~ 1 - c dt), so a small c is
    stable: start there, double c until rho(G) >= 1, then bisect on rho(G) < 1. Returns the
    stable end of the final bracket (inf if no instability is found up to c dt = 1e6).
    """

    def stable(c: float) -> bool:
        return dopndsc_spectral_radius(adj, n_followers, c, dt) < 1.0

    lo = 1e-3 / dt  # h = 1e-3
    if not stable(lo):
        lo = 1e-9 / dt
        if not stable(lo):
            return 0.0
    hi = 2.0 * lo
    while stable(hi):
        lo, hi = hi, 2.0 * hi
        if hi * dt > 1e6:
            return float("inf")
    while hi - lo > rel_tol * hi:
        mid = 0.5 * (lo + hi)
        if stable(mid):
            lo = mid
        else:
            hi = mid
    return lo


def check_dopndsc(adjs, n_followers: int, c, dt: float, obs_rate_max=None, names=None) -> None:
    """§17 "check before simulating": refuse (ValueError) a ``c_obs`` axis with rho(G) >= 1 on
    some graph, naming the graph, the axis and the largest stable c; and refuse an
    ``obs_rate_max`` at or below the leaders' peak speed on an axis, naming it.

    Args:
      adjs: one (N, N) adjacency, or a list of them (the switching modes).
      c: ``c_obs``, a scalar or 3 values (one per axis x, y, psi).
      obs_rate_max: None or 3 values (a scalar is broadcast).
      names: names of the graphs for the messages; default "adjacency" for one graph and
        "switching mode m" (1-based) for a list.
    """
    if isinstance(adjs, np.ndarray) and adjs.ndim == 2:
        adjs = [adjs]
        names = names or ["adjacency"]
    adjs = [np.asarray(a, dtype=np.float64) for a in adjs]
    if names is None:
        names = [f"switching mode {m + 1}" for m in range(len(adjs))]
    dopndsc_config({"c_obs": c, "obs_rate_max": obs_rate_max})  # the rate-limit refusal
    c_axes = np.broadcast_to(np.asarray(c, dtype=np.float64), (3,))
    for name, a in zip(names, adjs):
        rho = dopndsc_spectral_radius(a, n_followers, c_axes, dt)
        for ax in range(3):
            if not rho[ax] < 1.0:  # NaN fails too
                c_max = dopndsc_max_stable_c(a, n_followers, dt)
                raise ValueError(
                    f"dopndsc observer unstable on {name}, axis {AXES[ax]}: rho(G) = {rho[ax]:.6g} >= 1 "
                    f"at c_obs = {c_axes[ax]:g}, dt = {dt:g}; the largest stable c_obs there is {c_max:.6g}"
                )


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
    lost=None,
    modes=None,
    tail_window: float | None = None,
) -> dict:
    """Simulate one run of the containment loop per docs/model.md §10 (and §15-§17) and return every step.

    Args:
      scenario: the dict of ``scenarios/paper.json``, optionally with ``comm``,
        ``switching``, ``actuators`` and ``gains.anti_windup`` (§15, §16), and the §17
        gains ``gains.model_error`` (``mbdsc``'s eps: a scalar or one per follower, default
        0), ``gains.c_obs`` (``dopndsc``: 3 values or a scalar, default 20 1/s) and
        ``gains.obs_rate_max`` (``dopndsc``: 3 values or None = no limit, the default).
        A law ignores the §17 gains it does not use.
      law: ``"pndsc"`` (§7, update law (18)), ``"ndsc"`` (§8), or §17's ``"dsc"`` (f_hat = 0),
        ``"mbdsc"`` (f_hat = (1 + eps) x the follower's own C nu + D nu + g) or ``"dopndsc"``
        (distributed hull-target observer + local PNDSC; checked by ``check_dopndsc`` first).
      feedback: ``"state"`` (§7/§8) or ``"output"`` (§9, PNDSC only).
      n_steps: number of steps N; rows k = 0..N-1 are the values at t_k = k dt.
      dt: step; defaults to ``scenario["time"]["dt"]``.
      td_steps: delay n_d of the update law, t_d = n_d dt (Remark 5); defaults to
        ``scenario["gains"]["td_steps"]``. Must be >= 1.
      disturbance: if False, tau_w = 0 always; if True, ``noise`` must be given.
      noise: pre-drawn standard normals, shape (n_steps, M, 3); ``noise[k]`` is the n of
        the step-11 update tau_w(t_{k+1}) = a tau_w(t_k) + sigma sqrt(1 - a^2) n.
      integrator: ``"rk4"`` (default) or ``"euler"`` for the plant (step 9).
      nu_hat0: state-feedback predictor start, ``"nu"`` (nu_hat(0) = nu(0), as in docs/model.md
        default) or ``"nu_d"`` (nu_hat(0) = nu_d(0) = alpha(0)).
      update_sign: sign of the correction term of the output-feedback update law (47);
        +1 is docs/model.md's, -1 is allowed for the sign study.
      lost: None, or a bool array (n_steps, M, N): ``lost[s, i, j]`` means the transmission
        of node j at step s toward follower i is lost (§15). Ignored where j did not transmit
        at s or (i, j) is no edge of any mode. Required when ``comm.loss`` is given (the
        oracle draws no random numbers); applied whenever given.
      modes: None, or an int array (n_steps,) of the 0-based switching mode in force at each
        step; required for ``switching.kind = "markov"``, an override for "periodic".
      tail_window: T_tail of ``obs_err_target_tail_max`` (``dopndsc``), the tail being the
        samples k >= ceil((n_steps dt - T_tail) / dt) (§11); defaults to
        ``scenario["time"]["tail_window"]`` (a window longer than the run is the whole run).

    Returns:
      dict, one row per step (value at the START of step k, i.e. the state at t_k and the
      quantities step k computes from it). float64: ``t`` (N,), ``eta``, ``nu``, ``e``,
      ``z1``, ``z2`` (the law's, anti-windup compensation included), ``alpha``, ``nu_d``,
      ``f``, ``f_hat``, ``tau`` (the applied tau_a, §16), ``tau_cmd`` (the law's command),
      ``zeta``, ``nu_hat``, ``tau_w`` (N, M, 3), ``eta_hat`` (N, M, 3; output feedback only),
      ``W`` (N, M, s, 3) (0 in ``dsc`` / ``mbdsc``, which have no weights; nor do they run
      the predictor: their ``nu_hat`` stays nu(0)), ``leaders`` (N, L, 3), ``target``
      (N, M, 3) the containment target phi_di = (H phi)_i with the H of the mode in force;
      §17 ``dopndsc`` only: ``chi`` (N, M, 3) chi_i(t_k), ``w_obs`` (N, M, 3) the rate w_i(k)
      that step k computes (saturated), and the float ``obs_err_target_tail_max`` (max over
      the tail of max_i ||chi_i - phi_di||); §15: ``mode`` (N,) int64,
      ``transmitted`` (N, Nn) bool, ``arrived`` (N, M, Nn) bool (a newer message from j
      replaced follower i's held copy at step k), ``held`` (N, M, Nn, 6) the held copies
      after step k's arrivals, ``held_age`` (N, M, Nn) seconds (k - s) dt of the held
      message (0 on the diagonal), ``graph_edges`` (M, Nn) bool (a_ij > 0 in some mode),
      and the int totals ``sent_edges``, ``delivered_edges``, ``delay_clipped``; §16:
      ``tau_max`` (M, 3) (inf when unlimited); and ``final``: the state after the last
      step (``eta``, ``nu``, ``nu_d``, ``nu_hat``, ``zeta``, ``tau_a``, ``eta_hat`` in
      output feedback, ``chi`` and ``w_obs`` = w(N-1) in ``dopndsc``). Nn = M + L nodes,
      followers first. With a channel, ``held`` holds the messages of the law: (eta_j,
      R(psi_j) nu_j) (nu_hat_j in output feedback), or (chi_j, w_j(k-1)) in ``dopndsc``.
    """
    laws = ("pndsc", "ndsc", "dsc", "mbdsc", "dopndsc")
    if law not in laws:
        raise ValueError(f"law must be one of {laws}, got {law!r}")
    if feedback not in ("state", "output"):
        raise ValueError(f"feedback must be 'state' or 'output', got {feedback!r}")
    if feedback == "output" and law != "pndsc":
        raise ValueError("output feedback is defined for PNDSC only (§9)")
    if integrator not in ("rk4", "euler"):
        raise ValueError(f"integrator must be 'rk4' or 'euler', got {integrator!r}")
    if nu_hat0 not in ("nu", "nu_d"):
        raise ValueError(f"nu_hat0 must be 'nu' or 'nu_d', got {nu_hat0!r}")
    output_fb = feedback == "output"
    learns = law in ("pndsc", "ndsc", "dopndsc")  # has weights W (and a predictor, §7/§8)
    observer = law == "dopndsc"

    # ---- scenario -------------------------------------------------------------------
    n_f = int(scenario["n_followers"])  # M
    n_l = int(scenario["n_leaders"])  # N - M
    n_nodes = n_f + n_l
    adj = scenario.get("adjacency")
    if adj is not None:
        adj = np.asarray(adj, dtype=np.float64)
        if adj.shape != (n_nodes, n_nodes):
            raise ValueError(f"adjacency shape {adj.shape} does not match M + L = {n_nodes}")
        check_graph(adj, n_f)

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
    if tail_window is None:
        tail_window = float(scenario["time"]["tail_window"])

    # ---- §17 gains ----------------------------------------------------------------------
    if law == "mbdsc":
        eps = np.asarray(gains.get("model_error", 0.0), dtype=np.float64)
        if eps.ndim == 0:
            eps = np.full(n_f, float(eps))
        if eps.shape != (n_f,) or not np.all(np.isfinite(eps)):
            raise ValueError(f"gains.model_error must be a finite scalar or {n_f} values, got {eps.tolist()!r}")
    if observer:
        c_obs, w_max = dopndsc_config(gains)  # (3,), (3,) or None; refuses a too low obs_rate_max

    # ---- §15 topology in force: per-mode a_ij, d_i, H -----------------------------------
    mode_adjs, mode_seq = switching_schedule(scenario, adj, n_f, n_nodes, n_steps, dt, modes)
    mode_deg = [a.sum(axis=1)[:n_f] for a in mode_adjs]  # d_i: follower in-degree, leaders included (§2)
    mode_h = [containment_matrix(a, n_f) for a in mode_adjs]  # (M, L) each
    graph = np.zeros((n_f, n_nodes), dtype=bool)  # edge (i <- j) of some mode
    for a in mode_adjs:
        graph |= a[:n_f] > 0
    if observer:  # §17 check before simulating: rho(G) < 1 per axis of c_obs, per graph / mode
        names = ["adjacency"] if scenario.get("switching") is None else None
        check_dopndsc(mode_adjs, n_f, c_obs, dt, w_max, names=names)

    # ---- §15 channel ------------------------------------------------------------------
    comm = comm_config(scenario, n_f, n_nodes, graph)
    period, delay, max_delay = comm["period"], comm["delay"], comm["max_delay"]
    trigger, acoustic = comm["trigger"], comm["acoustic"]
    if lost is not None:
        lost = np.asarray(lost, dtype=bool)
        if lost.shape != (n_steps, n_f, n_nodes):
            raise ValueError(f"lost must have shape {(n_steps, n_f, n_nodes)}, got {lost.shape}")
    elif comm["loss"] is not None:
        raise ValueError("comm.loss is random: pass lost= (bool, (n_steps, M, N)) to the oracle")

    # ---- §16 actuators ----------------------------------------------------------------
    act = actuator_config(scenario, n_f, dt)
    tau_max, rate_max = act["tau_max"], act["rate_max"]
    lag_on, lag_a = act["lag_on"], act["lag_a"]
    pred_applied = act["predictor_input"] == "applied"
    k_zeta = act["k_zeta"]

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
    zeta = np.zeros((n_f, 3))  # anti-windup state, zeta(0) = 0 (§16)
    u_prev = np.zeros((n_f, 3))  # rate limiter memory, u(-1) = 0 (§16)
    tau_a_prev = np.zeros((n_f, 3))  # lag memory, tau_a(-1) = 0 (§16)
    if observer:
        chi = eta.copy()  # chi_i(0) = eta_i(0) (§17)
        w_prev = np.zeros((n_f, 3))  # w_i(-1) = 0 (§17)

    # channel state (§15): held copies m~_ij with their send steps, last message sent by
    # each node (event trigger), and messages in flight keyed by arrival step
    held = np.zeros((n_f, n_nodes, 6))
    held_step = np.zeros((n_f, n_nodes), dtype=np.int64)  # m_j(0) counts as sent at step 0
    last_sent = np.zeros((n_nodes, 6))
    in_flight: dict[int, list] = {}
    sent_edges = 0
    delivered_edges = 0
    delay_clipped = 0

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
        "tau_cmd": np.zeros((n_steps, n_f, 3)),
        "zeta": np.zeros((n_steps, n_f, 3)),
        "nu_hat": np.zeros((n_steps, n_f, 3)),
        "W": np.zeros((n_steps, n_f, s, 3)),  # doubles as the weight history buffer
        "leaders": np.zeros((n_steps, n_l, 3)),
        "target": np.zeros((n_steps, n_f, 3)),
        "tau_w": np.zeros((n_steps, n_f, 3)),
        "mode": mode_seq.copy(),
        "transmitted": np.zeros((n_steps, n_nodes), dtype=bool),
        "arrived": np.zeros((n_steps, n_f, n_nodes), dtype=bool),
        "held": np.zeros((n_steps, n_f, n_nodes, 6)),
        "held_age": np.zeros((n_steps, n_f, n_nodes)),
        "graph_edges": graph.copy(),
        "tau_max": np.full((n_f, 3), np.inf) if tau_max is None else tau_max.copy(),
    }
    if output_fb:
        out["eta_hat"] = np.zeros((n_steps, n_f, 3))
    if observer:
        out["chi"] = np.zeros((n_steps, n_f, 3))
        out["w_obs"] = np.zeros((n_steps, n_f, 3))
    w_hist = out["W"]  # W(t_k) for follower i is w_hist[k, i]; W(t) = 0 for t < 0 (§7)

    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(n_steps):
            t = k * dt
            # -- step 1: leaders ------------------------------------------------------
            phi_l, phi_l_dot = leaders_at(t, offsets)  # (L, 3) each

            # -- step 1a: channel (§15) -----------------------------------------------
            # messages sent by neighbours carry measured nu (state feedback, (11)) or
            # observed nu_hat (output feedback, (55)); taken at t_k before any update.
            # dopndsc (§17): (chi_j(k), w_j(k-1)) instead, so m_j(0) = (chi_j(0), 0).
            if observer:
                msgs = observer_messages(chi, w_prev, phi_l, phi_l_dot)
            else:
                msgs = node_messages(eta, nu_hat if output_fb else nu, phi_l, phi_l_dot)
            if k == 0:
                held[:] = msgs[None, :, :]  # [choice] before the first arrival: m_j(0)
            for j in range(n_nodes):
                if k % period[j] != 0:
                    continue
                if trigger is not None and j < n_f and k > 0:  # followers only; step 0 always sends
                    c0, c1, c2 = trigger
                    if not np.linalg.norm(msgs[j] - last_sent[j]) >= c0 + c1 * np.exp(-c2 * t):
                        continue
                out["transmitted"][k, j] = True
                last_sent[j] = msgs[j]
                p_j = eta[j, :2] if j < n_f else phi_l[j - n_f, :2]  # true positions, whatever the message
                for i in range(n_f):
                    if i == j:
                        continue
                    d_ij = int(delay[i, j])
                    if graph[i, j]:
                        sent_edges += 1
                        if acoustic is not None:
                            raw = acoustic_delay_steps(eta[i, :2], p_j, acoustic[0], acoustic[1], dt)
                            if max_delay is not None and not raw <= max_delay:
                                delay_clipped += 1
                                d_ij = max_delay
                            elif not np.isfinite(raw):
                                continue  # never arrives (non-finite positions, no cap)
                            else:
                                d_ij = int(raw)
                        if lost is not None and lost[k, i, j]:
                            continue
                        if k + d_ij < n_steps:
                            delivered_edges += 1
                    # off-graph pairs: ideal channel, no loss (their copies are never used)
                    if k + d_ij < n_steps:
                        in_flight.setdefault(k + d_ij, []).append((i, j, k, msgs[j].copy()))
            for i, j, sent_at, msg in in_flight.pop(k, []):
                if sent_at > held_step[i, j]:  # newer than the held copy: replace (zero-order hold)
                    held[i, j] = msg
                    held_step[i, j] = sent_at
                    out["arrived"][k, i, j] = True
            age = (k - held_step) * dt
            for i in range(n_f):
                age[i, i] = 0.0  # a follower uses its own current state
            out["held"][k] = held
            out["held_age"][k] = age

            # -- step 1b: topology in force (§15 switching) -----------------------------
            adj_k = mode_adjs[mode_seq[k]]
            deg = mode_deg[mode_seq[k]]
            h_mat = mode_h[mode_seq[k]]

            # -- step 2: z1, alpha, filter derivative ---------------------------------
            # neighbour j's eta_j and R(psi_j) nu_j (nu_hat_j in output feedback, (55)) and
            # leader l's phi_l, phi_l_dot come from the held copies m~_ij (§15).
            z1 = np.zeros((n_f, 3))
            alpha = np.zeros((n_f, 3))
            if observer:
                # §17 observer: held copies (chi~_j, w~_j) of the neighbours, (phi_l, phi_l_dot)
                # of the leaders; the follower's own chi_i(k) and w_i(k-1)
                w_obs = np.zeros((n_f, 3))
                for i in range(n_f):
                    resid = deg[i] * chi[i]  # s_i = d_i chi_i - sum_j a_ij chi~_j - sum_l a_il phi_l
                    feed = np.zeros(3)  # sum_j a_ij w~_j + sum_l a_il phi_l_dot
                    for j in range(n_nodes):
                        if adj_k[i, j] != 0:
                            resid = resid - adj_k[i, j] * held[i, j, :3]
                            feed = feed + adj_k[i, j] * held[i, j, 3:]
                    bracket = 0.5 * (w_prev[i] + (feed - c_obs * resid) / deg[i])  # lazy Jacobi step
                    w_obs[i] = bracket if w_max is None else np.clip(bracket, -w_max, w_max)  # sat, whole bracket
                    rt_i = rot(eta[i, 2]).T
                    z1[i] = rt_i @ (eta[i] - chi[i])  # local tracking of the estimate
                    alpha[i] = -k1[i] * z1[i] + rt_i @ w_obs[i]  # no 1/d_i, no neighbour velocities
            else:
                for i in range(n_f):
                    rt_i = rot(eta[i, 2]).T
                    pos_sum = np.zeros(3)  # sum_j a_ij (eta_i - eta_j) + sum_l a_il (eta_i - phi_l)
                    vel_sum = np.zeros(3)  # sum_j a_ij R(psi_j) nu_j + sum_l a_il phi_l_dot
                    for j in range(n_f):
                        if adj_k[i, j] != 0:
                            pos_sum += adj_k[i, j] * (eta[i] - held[i, j, :3])
                            vel_sum += adj_k[i, j] * held[i, j, 3:]
                    for l in range(n_l):
                        a_il = adj_k[i, n_f + l]
                        if a_il != 0:
                            pos_sum += a_il * (eta[i] - held[i, n_f + l, :3])
                            vel_sum += a_il * held[i, n_f + l, 3:]
                    z1[i] = rt_i @ pos_sum  # §7 surface error (z1 uses measured eta in §9 too)
                    alpha[i] = (-k1[i] * z1[i] + rt_i @ vel_sum) / deg[i]  # (11) / (55)
            if k == 0:
                nu_d = alpha.copy()  # nu_d(0) = alpha(0), (12) / (56)
                if not output_fb and learns and nu_hat0 == "nu_d":
                    nu_hat = nu_d.copy()  # option: nu_hat(0) = nu_d(0) (§7)
            nu_d_dot = (alpha - nu_d) / gamma_f  # (12): gamma nu_d_dot = alpha - nu_d

            # -- step 3: z2 (or z2_hat) -----------------------------------------------
            z2 = (nu_hat - nu_d) if output_fb else (nu - nu_d)  # (58) z2_hat / §7 z2
            if k_zeta is not None:
                z2 = z2 - zeta  # §16 anti-windup: the law's z2 (control and NDSC update) is compensated

            # containment error (7) with the H of the mode in force; true states (§15)
            target = h_mat @ phi_l  # phi_di (§2)
            e = eta - target
            f_true = np.zeros((n_f, 3))
            for i in range(n_f):
                f_true[i] = lumped_unknown(m_all[i], dl_all[i], dq_all[i], g_all[i], nu[i], tau_w[i])

            tau = np.zeros((n_f, 3))
            tau_a = np.zeros((n_f, 3))
            u_now = np.zeros((n_f, 3))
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
                if learns:
                    w_old = w_hist[k - td_steps, i] if k - td_steps >= 0 else np.zeros((s, 3))
                    if output_fb:
                        w_new = kappa * w_old + update_sign * big_gamma * np.outer(basis, body_eta_tilde)  # (47)
                    elif law in ("pndsc", "dopndsc"):
                        w_new = kappa * w_old + big_gamma * np.outer(basis, nu_tilde)  # (18)
                    else:
                        w_new = kappa * w_old - big_gamma * np.outer(basis, z2[i])  # §8 NDSC
                    w_hist[k, i] = w_new

                # -- step 6: estimate of f_i ------------------------------------------
                if learns:
                    f_hat[i] = w_new.T @ basis  # NN
                elif law == "mbdsc":  # §17 known model, own coefficients, never tau_w
                    model_f = lumped_unknown(m_all[i], dl_all[i], dq_all[i], g_all[i], nu[i], np.zeros(3))
                    f_hat[i] = (1.0 + eps[i]) * model_f
                # dsc: f_hat = 0 (§17)

                # -- step 7: control --------------------------------------------------
                tau[i] = -k2[i] * z2[i] + m_all[i] * nu_d_dot[i] + f_hat[i]  # (16)
                if output_fb:
                    tau[i] += m_all[i] * (ko2[i] * body_eta_tilde)  # (58) extra term

                # -- step 7a: actuator chain (§16) ------------------------------------
                if act["active"]:
                    u_now[i], tau_a[i] = actuator_step(
                        tau[i],
                        u_prev[i],
                        tau_a_prev[i],
                        None if tau_max is None else tau_max[i],
                        None if rate_max is None else rate_max[i],
                        lag_a[i],
                        lag_on[i],
                        dt,
                    )
                else:
                    u_now[i] = tau[i]
                    tau_a[i] = tau[i]
                tau_in = tau_a[i] if pred_applied else tau[i]  # §16 predictor_input

                # -- step 8: predictor / observer derivatives -------------------------
                # (dsc / mbdsc: no predictor, nu_hat stays at its start)
                if output_fb:
                    eta_hat_dot[i] = -ko1[i] * eta_tilde + rot(eta[i, 2]) @ nu_hat[i]  # (39)
                    nu_hat_dot[i] = -ko2[i] * body_eta_tilde + (tau_in - f_hat[i]) / m_all[i]  # (39)
                elif learns:
                    # (17): M nu_hat_dot = tau - W^T phi - (k2 + xi) nu_tilde (runs unused in NDSC)
                    nu_hat_dot[i] = (tau_in - f_hat[i] - (k2[i] + xi_gain[i]) * nu_tilde) / m_all[i]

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
            out["tau"][k] = tau_a  # applied (§16 saved records)
            out["tau_cmd"][k] = tau
            out["zeta"][k] = zeta
            out["nu_hat"][k] = nu_hat
            out["leaders"][k] = phi_l
            out["target"][k] = target
            out["tau_w"][k] = tau_w
            if output_fb:
                out["eta_hat"][k] = eta_hat
            if observer:
                out["chi"][k] = chi
                out["w_obs"][k] = w_obs

            # -- step 9: plant, driven by the applied tau_a (§16) ---------------------
            eta_next = np.zeros_like(eta)
            nu_next = np.zeros_like(nu)
            for i in range(n_f):
                eta_next[i], nu_next[i] = plant_step(
                    eta[i],
                    nu[i],
                    tau_a[i],
                    tau_w[i],
                    m_all[i],
                    dl_all[i],
                    dq_all[i],
                    g_all[i],
                    dt,
                    integrator,
                )

            # -- step 10: forward Euler for filter, predictor/observer, anti-windup ----
            nu_d = nu_d + dt * nu_d_dot
            nu_hat = nu_hat + dt * nu_hat_dot
            if output_fb:
                eta_hat = eta_hat + dt * eta_hat_dot
            if observer:
                chi = chi + dt * w_obs  # chi(k+1) = chi(k) + dt w(k) (§17)
                w_prev = w_obs  # w(k) is the next step's w(k-1) (own and in the message)
            if k_zeta is not None:
                zeta = zeta + dt * (-k_zeta * zeta + (tau_a - tau) / m_all)  # §16: zeta_dot = -K zeta + M^-1 dtau
            u_prev, tau_a_prev = u_now, tau_a
            eta, nu = eta_next, nu_next

            # -- step 11: disturbance (§4, exact Gauss-Markov discretisation) ---------
            if disturbance:
                tau_w = a_dist * tau_w + sig_dist * np.sqrt(1.0 - a_dist**2) * noise[k]

    out["sent_edges"] = int(sent_edges)
    out["delivered_edges"] = int(delivered_edges)
    out["delay_clipped"] = int(delay_clipped)
    final = {
        "eta": eta.copy(),
        "nu": nu.copy(),
        "nu_d": nu_d.copy(),
        "nu_hat": nu_hat.copy(),
        "zeta": zeta.copy(),
        "tau_a": tau_a_prev.copy(),
    }
    if output_fb:
        final["eta_hat"] = eta_hat.copy()
    if observer:
        final["chi"] = chi.copy()
        final["w_obs"] = w_prev.copy()
        k_tail = tail_start(n_steps, dt, tail_window)
        err = np.linalg.norm(out["chi"][k_tail:] - out["target"][k_tail:], axis=-1).max(axis=-1)
        out["obs_err_target_tail_max"] = float(err.max()) if err.size else float("nan")
    out["final"] = final
    return out


# --------------------------------------------------------------------------------------
# §15 / §16 metrics
# --------------------------------------------------------------------------------------


def reference_run_metrics(out: dict, dt: float, tail_window: float, settle_eps: float = 0.1) -> dict:
    """docs/model.md §11 per-run metrics of one ``reference_simulate`` run (a subset), and §17's.

    Samples are the rows k = 0..N-1 (the state at the start of each step); the tail is
    k >= ceil((N dt - T_tail) / dt), the transient window k <= floor(5 / dt). Returns
    ``e_tail_max``, ``exy_tail_max``, ``z1_tail_max``, ``e_peak``, ``settle_time`` (last t_k
    with max_i ||e_i|| > ``settle_eps``, 0 if never), ``nn_err_transient_max`` and
    ``nn_err_tail_rms`` (of ``f_hat - f``: 0 - f in ``dsc``, the model error in ``mbdsc``),
    ``tau_peak`` (3,) of the applied tau, ``diverged`` / ``diverged_at`` (non-finite value,
    max_i ||nu_i|| > 1e3 or max_i ||e_i|| > 1e6; a diverged run reports NaN metrics), and,
    where the run has ``chi`` (``dopndsc``), ``obs_err_target_tail_max``.
    """
    with np.errstate(over="ignore", invalid="ignore"):  # a diverged run overflows; it is flagged
        return _run_metrics(out, dt, tail_window, settle_eps)


def _run_metrics(out: dict, dt: float, tail_window: float, settle_eps: float) -> dict:
    e = np.asarray(out["e"])
    n_steps = e.shape[0]
    k_tail = tail_start(n_steps, dt, tail_window)
    k_tr = int(np.floor(5.0 / dt + 1e-9))
    e_norm = np.linalg.norm(e, axis=-1).max(axis=-1)  # (N,) max_i ||e_i||
    nu_norm = np.linalg.norm(np.asarray(out["nu"]), axis=-1).max(axis=-1)
    bad = ~np.isfinite(e_norm) | ~np.isfinite(nu_norm) | (nu_norm > 1e3) | (e_norm > 1e6)
    for key in ("tau", "f_hat", "z1"):
        bad |= ~np.all(np.isfinite(np.asarray(out[key]).reshape(n_steps, -1)), axis=-1)
    res = {"diverged": bool(bad.any()), "diverged_at": float(np.argmax(bad) * dt) if bad.any() else float("nan")}
    nn_err = np.linalg.norm(np.asarray(out["f_hat"]) - np.asarray(out["f"]), axis=-1)  # (N, M)
    above = np.flatnonzero(e_norm > settle_eps)
    metrics = {
        "e_tail_max": float(e_norm[k_tail:].max()),
        "exy_tail_max": float(np.linalg.norm(e[k_tail:, :, :2], axis=-1).max()),
        "z1_tail_max": float(np.linalg.norm(np.asarray(out["z1"])[k_tail:], axis=-1).max()),
        "e_peak": float(e_norm.max()),
        "settle_time": float(above[-1] * dt) if above.size else 0.0,
        "nn_err_transient_max": float(nn_err[: k_tr + 1].max()),
        "nn_err_tail_rms": float(np.sqrt(np.mean(nn_err[k_tail:] ** 2))),
        "tau_peak": np.abs(np.asarray(out["tau"])).max(axis=(0, 1)),
    }
    if "chi" in out:
        chi_err = np.linalg.norm(np.asarray(out["chi"]) - np.asarray(out["target"]), axis=-1).max(axis=-1)
        metrics["obs_err_target_tail_max"] = float(chi_err[k_tail:].max())
    if res["diverged"]:
        metrics = {
            k: np.full_like(v, np.nan) if isinstance(v, np.ndarray) else float("nan") for k, v in metrics.items()
        }
    res.update(metrics)
    return res


def reference_comm_metrics(out: dict, dt: float, n_followers: int) -> dict:
    """docs/model.md §15 metrics of one ``reference_simulate`` run.

    ``msg_rate``: transmissions per follower per second (mean over followers, duration
    n_steps dt); ``delivered_frac``: delivered / sent (edge, transmission) pairs over graph
    edges (NaN if none sent); ``info_age_max``: max held age over graph edges and steps;
    ``min_inter_event``: least time between successive transmissions of any follower (NaN
    if no follower transmitted twice); ``mode_switches``; ``delay_clipped``.
    """
    tx = np.asarray(out["transmitted"])
    n_steps = tx.shape[0]
    duration = n_steps * dt
    msg_rate = float(tx[:, :n_followers].sum()) / n_followers / duration
    sent = out["sent_edges"]
    delivered_frac = out["delivered_edges"] / sent if sent > 0 else float("nan")
    graph = np.asarray(out["graph_edges"])
    ages = np.asarray(out["held_age"])[:, graph]
    info_age_max = float(ages.max()) if ages.size else float("nan")
    gaps = []
    for i in range(n_followers):
        steps = np.flatnonzero(tx[:, i])
        if steps.size >= 2:
            gaps.append(np.diff(steps).min())
    min_inter_event = float(min(gaps) * dt) if gaps else float("nan")
    mode = np.asarray(out["mode"])
    mode_switches = int(np.sum(mode[1:] != mode[:-1]))
    return {
        "msg_rate": msg_rate,
        "delivered_frac": float(delivered_frac),
        "info_age_max": info_age_max,
        "min_inter_event": min_inter_event,
        "mode_switches": mode_switches,
        "delay_clipped": int(out["delay_clipped"]),
    }


def reference_actuator_metrics(out: dict, dt: float) -> dict:
    """docs/model.md §16 metrics: ``tau_cmd_peak`` (3,), ``sat_frac``, ``tau_peak`` (3,) and ``tau_energy`` of tau_a.

    ``sat_frac``: fraction of steps at which |tau_cmd| > tau_max on some axis of some follower;
    ``tau_energy`` = sum_k dt sum_i ||tau_a,i(t_k)||^2.
    """
    tau_cmd = np.asarray(out["tau_cmd"])
    tau_a = np.asarray(out["tau"])
    saturating = np.any(np.abs(tau_cmd) > np.asarray(out["tau_max"])[None], axis=(1, 2))
    return {
        "tau_cmd_peak": np.abs(tau_cmd).max(axis=(0, 1)),
        "sat_frac": float(saturating.mean()),
        "tau_peak": np.abs(tau_a).max(axis=(0, 1)),
        "tau_energy": float(np.sum(dt * np.sum(tau_a**2, axis=(1, 2)))),
    }


if __name__ == "__main__":  # quick manual check: python tests/reference.py [scenario.json]
    import json
    import os
    import sys
    import time

    default = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "auvjax", "scenarios", "paper.json")
    path = sys.argv[1] if len(sys.argv) > 1 else default
    with open(path) as fh:
        scen = json.load(fh)
    t0 = time.perf_counter()
    res = reference_simulate(scen, n_steps=2000)
    print(
        f"2000 steps in {time.perf_counter() - t0:.2f} s; final max ||e_i|| =",
        np.linalg.norm(res["e"][-1], axis=-1).max(),
    )
