"""A plain PD containment law, defined outside auvjax as a user would, with its own gain.

``alpha_i = (1/d_i) [-kp o z_i1 + R^T (sum_j a_ij R_j nu_j + sum_l a_il phi_l')]`` is the
desired velocity (the virtual control (11) with ``kp`` in place of ``k1``) and
``tau_i = -k2 o (nu_i - alpha_i)``: proportional on the surface error, derivative on the
velocity error, no neural network (``NN_OUTPUTS = ()``: its runs have no NN-error metrics).
It reports ``pd_speed_peak``, the peak ``max_i ||alpha_i||``.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from auvjax.channel import StateMessage
from auvjax.laws import LawOutput
from auvjax.laws._common import surface_error, virtual_control
from auvjax.registry import Diagnostic, ParamField, register_law
from auvjax.vehicle import rotate


@dataclasses.dataclass(frozen=True)
class PDContainment:
    buffer_capacity: int = 1
    name = "pd"
    feedback = "state"
    observes = False
    NN_OUTPUTS = ()  # no estimate of f, no weights
    PARAMS = (ParamField("kp", "gains.kp", default=2.0, units="s-1", long_name="PD proportional gain"),)
    DIAGNOSTICS = (Diagnostic("pd_speed_peak", "max", units="m s-1", long_name="peak desired speed"),)

    def message(self, ctrl, eta, nu):
        return StateMessage(eta, rotate(eta[:, 2], nu, axis=1))  # (eta_j, R(psi_j) nu_j)

    def init(self, params, graph, eta, nu, view):
        return ()

    def step(self, params, graph, ctrl, eta, nu, neighbours, k, dt, thrust=None):
        psi = eta[:, 2]
        z1 = surface_error(graph, eta, neighbours)
        alpha = virtual_control(params.gains.extra["kp"], graph, psi, z1, neighbours)
        tau = -params.gains.k2 * (nu - alpha)
        speed = jnp.sqrt(alpha[:, 0] ** 2 + alpha[:, 1] ** 2 + alpha[:, 2] ** 2)
        return tau, ctrl, LawOutput(nu_hat=nu, z1=z1, diagnostics={"pd_speed_peak": speed})


def register() -> None:
    register_law("pd", PDContainment, "state")
