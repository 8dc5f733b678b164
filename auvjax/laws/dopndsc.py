"""Distributed hull-target observer + local PNDSC, DOPNDSC (docs/model.md §17).

Each follower estimates its own containment target ``phi_di`` with an observer its
neighbours help to run, and tracks the estimate with PNDSC by itself: neighbours exchange
observer states, not vehicle states. Per follower, at ``t_k``, with the held copies
``(chi~_j, w~_j)`` of its neighbours' messages and the leaders' ``(phi_l, phi_l')``:

- residual ``s_i = d_i chi_i(k) - sum_j a_ij chi~_j - sum_l a_il phi_l``;
- rate ``w_i(k) = sat( (w_i(k-1) + (sum_j a_ij w~_j + sum_l a_il phi_l' - c o s_i) / d_i) / 2 )``,
  the lazy Jacobi step, saturated elementwise to ``+-gains.obs_rate_max`` (no limit by default);
- ``chi_i(k+1) = chi_i(k) + dt w_i(k)``; the message at ``k`` is ``(chi_i(k), w_i(k-1))``;
  ``chi_i(0) = eta_i(0)``, ``w_i(-1) = 0``;
- local tracking: PNDSC (docs/model.md §7) with ``z_i1 = R^T(psi_i) (eta_i - chi_i(k))`` and
  ``alpha_i1 = -k_i1 o z_i1 + R^T(psi_i) w_i(k)``; filter, control (16), predictor (17) and
  update law (18) unchanged, ``nu_d(0) = alpha_1(0)``.

Before a run, :meth:`DOPNDSC.check` refuses an observer that cannot converge (the spectral
radius of its unsaturated step, :func:`observer_radius`, at or above 1 on a graph) and a
rate limit at or below the leaders' peak speed on an axis. It reports
``obs_err_target_tail_max`` (the tail maximum of ``max_i ||chi_i - phi_di||``) and records ``chi``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from ..basis import nn_basis
from ..declarations import Diagnostic, ParamField
from ..graph import Graph
from ..initial import predictor_start
from ..layout import materialize, mix
from ..leaders import PEAK_SPEED, leader_states_batched
from ..params import Params
from ..vehicle import rotate_t
from ._common import filter_rate, init_weight_buffer, iterative_update
from .base import LawOutput, View
from .dsc import tracking_error


class ObserverMessage(NamedTuple):
    """What a follower sends: its target estimate ``chi_i(k)`` and its last rate ``w_i(k-1)``, ``(M, 3)`` each."""

    chi: Array
    w: Array


class ObserverState(NamedTuple):
    """Controller state: the observer's ``chi``, ``w(k-1)``; PNDSC's ``nu_d``, ``nu_hat``, weight ring buffer."""

    chi: Array
    w: Array
    nu_d: Array
    nu_hat: Array
    weights: Array


def observer_rate(params: Params, graph: Graph, chi: Array, w_prev: Array, neighbours) -> Array:
    """``w_i(k)``: the lazy, saturated observer rate (module docstring)."""
    g = params.gains.extra
    s = graph.degree[:, None] * chi - neighbours.ff.chi - neighbours.pos_fl
    bracket = 0.5 * (w_prev + (neighbours.ff.w + neighbours.vel_fl - g["c_obs"] * s) * (1.0 / graph.degree[:, None]))
    limit = g["obs_rate_max"]
    return jnp.clip(bracket, -limit, limit)


def observer_radius(adjacency: np.ndarray, n_followers: int, c: np.ndarray, dt: float) -> float:
    """Spectral radius of the unsaturated observer's step on ``(chi, w(k-1))`` for one axis:
    ``G = [[I - dt C (I - P), dt P], [-C (I - P), P]]``, ``P = (I + D^-1 A_ff) / 2``,
    ``C = diag(c)`` (``c`` per follower or one value)."""
    a = np.asarray(adjacency, float)
    m = n_followers
    d = a[:m].sum(1)
    p = 0.5 * (np.eye(m) + a[:m, :m] / d[:, None])
    cm = np.diag(np.broadcast_to(np.asarray(c, float), (m,)))
    g = np.block([[np.eye(m) - dt * cm @ (np.eye(m) - p), dt * p], [-cm @ (np.eye(m) - p), p]])
    return float(np.max(np.abs(np.linalg.eigvals(g))))


def largest_stable_gain(adjacency: np.ndarray, n_followers: int, dt: float) -> float:
    """The largest one-value ``c`` with :func:`observer_radius` < 1 (bisection, 4 digits)."""
    lo, hi = 0.0, 1.0
    while observer_radius(adjacency, n_followers, hi, dt) < 1.0 and hi < 1e12:
        lo, hi = hi, 2.0 * hi
    while hi - lo > 1e-4 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if observer_radius(adjacency, n_followers, mid, dt) < 1.0 else (lo, mid)
    return lo


@dataclasses.dataclass(frozen=True)
class DOPNDSC:
    """Distributed hull-target observer with local PNDSC tracking (module docstring).

    Attributes:
      buffer_capacity: static ring-buffer length of the weights; every run needs ``td_steps <= capacity``.
    """

    buffer_capacity: int = 1
    name = "dopndsc"
    feedback = "state"
    observes = False
    PARAMS = (
        ParamField("c_obs", "gains.c_obs", default=20.0, units="s-1", long_name="DOPNDSC observer gain c"),
        ParamField(
            "obs_rate_max",
            "gains.obs_rate_max",
            default=math.inf,
            long_name="DOPNDSC observer rate limit (m s-1, m s-1, rad s-1; null: none)",
        ),
    )
    DIAGNOSTICS = (
        Diagnostic(
            "obs_err_target_tail_max", "tail_max", units="m", long_name="max over the tail of max_i |chi_i - phi_di|"
        ),
    )
    #: Per-step values saved with the records: the target estimate ``chi`` ``(M, 3)``.
    RECORDS = ("chi",)

    def __post_init__(self) -> None:
        if self.buffer_capacity < 1:
            raise ValueError(f"buffer_capacity must be >= 1, got {self.buffer_capacity}")

    def message(self, ctrl: ObserverState, eta: Array, nu: Array) -> ObserverMessage:
        """``(chi_i(k), w_i(k-1))``: the estimate, not the vehicle's state."""
        return ObserverMessage(ctrl.chi, ctrl.w)

    def init(self, params: Params, graph: Graph, eta: Array, nu: Array, view: View) -> ObserverState:
        chi, w_prev = eta, jnp.zeros_like(eta)  # chi_i(0) = eta_i(0), w_i(-1) = 0
        w = observer_rate(params, graph, chi, w_prev, view(ObserverMessage(chi, w_prev)))
        nu_d = rotate_t(eta[:, 2], w, axis=1)  # nu_d(0) = alpha_1(0), z_1(0) = 0
        nu_hat = predictor_start(params.initial, nu, nu_d)
        n_basis = params.input_weights.shape[0] + 1
        buffer = init_weight_buffer(self.buffer_capacity, eta.shape[0], n_basis, eta.dtype, eta.shape[2:])
        return ObserverState(chi, w_prev, nu_d, nu_hat, buffer)

    def step(self, params, graph, ctrl: ObserverState, eta, nu, neighbours, k, dt, thrust=None):
        psi = eta[:, 2]
        g = params.gains
        mass, k2 = params.model.mass, g.k2
        w = observer_rate(params, graph, ctrl.chi, ctrl.w, neighbours)
        z1 = rotate_t(psi, eta - ctrl.chi, axis=1)
        alpha = -g.k1 * z1 + rotate_t(psi, w, axis=1)
        nu_d_dot = filter_rate(alpha, ctrl.nu_d, g.gamma_filter)
        z2 = tracking_error(nu, ctrl.nu_d, thrust)
        phi = nn_basis(params.input_weights, eta, nu)
        nu_tilde = ctrl.nu_hat - nu
        buffer, f_hat, w_step_sq = iterative_update(ctrl.weights, k, g.td_steps, g.kappa, g.Gamma, phi, nu_tilde)
        tau = materialize(-k2 * z2 + mass * nu_d_dot + f_hat)
        seen = tau if thrust is None else thrust.applied(tau)  # the predictor's input (docs/model.md §16)
        nu_hat_dot = (seen - f_hat - (k2 + g.xi_gain) * nu_tilde) * (1.0 / mass)
        leaders, _ = leader_states_batched(k.astype(eta.dtype) * dt, params.leader_offsets)
        gap = ctrl.chi - mix(graph.hull_weights, leaders)
        err = jnp.sqrt(gap[:, 0] * gap[:, 0] + gap[:, 1] * gap[:, 1] + gap[:, 2] * gap[:, 2])
        new = ObserverState(ctrl.chi + dt * w, w, ctrl.nu_d + dt * nu_d_dot, ctrl.nu_hat + dt * nu_hat_dot, buffer)
        diagnostics = {"obs_err_target_tail_max": err, "chi": ctrl.chi}
        return tau, new, LawOutput(f_hat, ctrl.nu_hat, None, z1, w_step_sq, diagnostics)

    def check(self, scenario: Any, batch: dict, dt: float) -> None:
        """Refuse (``ValueError``, one line) an observer that cannot converge on a graph of the run
        (the scenario's, a batch's, a switching mode's) or a rate limit that cannot follow the leaders."""
        m = int(scenario["n_followers"])
        gains = scenario.get("gains", {})
        limits = _rows(batch, "obs_rate_max", _value(gains.get("obs_rate_max"), math.inf))
        for axis, name in enumerate(("surge (x)", "sway (y)", "yaw (psi)")):
            if np.any(limits[:, axis] <= PEAK_SPEED[axis]):
                raise ValueError(
                    f"gains.obs_rate_max = {float(np.min(limits[:, axis])):g} on the {name} axis is at or below the "
                    f"leaders' peak speed {PEAK_SPEED[axis]:g}: the estimate could not follow them; raise it or "
                    "set it to null (no limit)"
                )
        per_axis = np.unique(_rows(batch, "c_obs", _value(gains.get("c_obs"), 20.0)), axis=0)
        graphs = [("the scenario's graph", scenario["adjacency"])]
        if "adjacency" in batch:
            graphs = [(f"the graph of run {b}", a) for b, a in enumerate(np.asarray(batch["adjacency"], float))]
        modes = (scenario.get("switching") or {}).get("modes")
        if modes:
            graphs += [(f"switching mode {i + 1}", a) for i, a in enumerate(modes)]
        for label, adjacency in graphs:
            for row in per_axis:
                for value in np.unique(row):
                    radius = observer_radius(adjacency, m, value, dt)
                    if not radius < 1.0:
                        best = largest_stable_gain(adjacency, m, dt)
                        raise ValueError(
                            f"gains.c_obs = {value:g}: DOPNDSC's observer diverges on {label} (spectral radius "
                            f"{radius:.5g} >= 1 at dt = {dt:g}); the largest stable c there is {best:.4g}"
                        )

    def time_constant(self, scenario: Any, dt: float) -> float:
        """``dt / (1 - rho(G))``: the observer's slowest time constant on the scenario's graph (s)."""
        c = np.asarray(_value(scenario.get("gains", {}).get("c_obs"), 20.0), float)
        radius = max(observer_radius(scenario["adjacency"], int(scenario["n_followers"]), v, dt) for v in np.unique(c))
        return dt / (1.0 - radius) if radius < 1.0 else math.inf


def _rows(batch: dict, name: str, value: Any) -> np.ndarray:
    """The per-axis values of a ``per3`` gain as ``(K, 3)`` rows: each run's of a batch (leading
    axis), else the scenario's ``value`` (one value, 3 values or ``(M, 3)``)."""
    runs = [np.asarray(v, float) for v in batch[name]] if name in batch else [np.asarray(value, float)]
    return np.concatenate(
        [
            np.broadcast_to(r.reshape(-1, 3) if r.size % 3 == 0 else r.reshape(-1, 1), (max(1, r.size // 3), 3))
            for r in runs
        ]
    )


def _value(value: Any, default: float) -> Any:
    """A scenario's gain, ``default`` where it is absent or null."""
    return default if value is None else value
