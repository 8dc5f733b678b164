"""A law whose followers exchange estimates, not states, defined outside auvjax as a user would.

Each follower runs an observer of its own containment target ``phi_di = sum_l h_il phi_l``
that its neighbours help to run (the lazy distributed observer of docs/model.md §17), and
tracks its estimate with a PD law (no neural network). Observer state ``(chi_i, w_i)``:

- ``s_i = d_i chi_i - sum_j a_ij chi~_j - sum_l a_il phi_l``;
- ``w_i(k) = (w_i(k-1) + (sum_j a_ij w~_j + sum_l a_il phi_l' - c s_i) / d_i) / 2``;
- ``chi_i(k+1) = chi_i(k) + dt w_i(k)``;

its message is ``(chi_i(k), w_i(k-1))``, and the tracking is ``alpha_i = -kp z_i1 + R^T w_i(k)``
with ``z_i1 = R^T (eta_i - chi_i)``, ``tau_i = -k2 (nu_i - alpha_i)``. Its gain ``obs_gain``
is ``c``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from auvjax.laws import LawOutput
from auvjax.registry import ParamField, register_law
from auvjax.vehicle import rotate_t


class Estimate(NamedTuple):
    """What a follower sends, and what it keeps: its target estimate and its last rate, ``(M, 3)`` each."""

    chi: Array
    w: Array


@dataclasses.dataclass(frozen=True)
class ObserverPD:
    buffer_capacity: int = 1
    name = "observer_pd"
    feedback = "state"
    observes = False
    NN_OUTPUTS = ()
    PARAMS = (ParamField("obs_gain", "gains.obs_gain", default=20.0, units="s-1", long_name="observer gain c"),)

    def message(self, ctrl: Estimate, eta, nu) -> Estimate:
        return ctrl  # (chi_i(k), w_i(k-1)): the estimate, not the vehicle's state

    def init(self, params, graph, eta, nu, view) -> Estimate:
        return Estimate(eta, jnp.zeros_like(eta))  # chi_i(0) = eta_i(0), w_i(-1) = 0

    def step(self, params, graph, ctrl: Estimate, eta, nu, neighbours, k, dt, thrust=None):
        c = params.gains.extra["obs_gain"]
        inv_d = 1.0 / graph.degree[:, None]
        s = graph.degree[:, None] * ctrl.chi - neighbours.ff.chi - neighbours.pos_fl
        w = 0.5 * (ctrl.w + (neighbours.ff.w + neighbours.vel_fl - c * s) * inv_d)
        z1 = rotate_t(eta[:, 2], eta - ctrl.chi, axis=1)
        alpha = -params.gains.k1 * z1 + rotate_t(eta[:, 2], w, axis=1)
        tau = -params.gains.k2 * (nu - alpha)
        return tau, Estimate(ctrl.chi + dt * w, w), LawOutput(nu_hat=nu, z1=z1)


def register() -> None:
    register_law("observer_pd", ObserverPD, "state")
