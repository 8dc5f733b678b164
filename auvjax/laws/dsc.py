"""Dynamic surface control without learning, DSC: the ablation of the network (docs/model.md §17).

PNDSC (:mod:`auvjax.laws.pndsc`) with ``f_hat_i = 0``: virtual control (11), filter (12) and
``tau_i = -k_i2 o z_i2 + M nu_id'``. No weights, no ring buffer, no predictor. Its ``f_hat``
is the zero estimate, so the NN-error metrics measure ``||0 - f_i||``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from ..channel import StateMessage
from ..graph import Graph
from ..params import Params
from ._common import filter_rate, initial_filter, state_message, surface_error, virtual_control
from .base import LawOutput, View


class FilterState(NamedTuple):
    """Controller state: the filter output ``nu_d`` ``(M, 3)``."""

    nu_d: Array


def tracking_error(nu: Array, nu_d: Array, thrust) -> Array:
    """``z_2 = nu - nu_d`` (``- zeta`` with the anti-windup of docs/model.md §16)."""
    return nu - nu_d if thrust is None or thrust.zeta is None else nu - nu_d - thrust.zeta


@dataclasses.dataclass(frozen=True)
class DSC:
    """DSC with state feedback (docs/model.md §17): PNDSC's surfaces and filter, no estimate of ``f``.

    Attributes:
      buffer_capacity: unused (no weights); kept for the common law interface.
    """

    buffer_capacity: int = 1
    name = "dsc"
    feedback = "state"
    observes = False
    NN_OUTPUTS = ("f_hat",)  # the zero estimate: the NN-error metrics measure ||f||

    def message(self, ctrl: FilterState, eta: Array, nu: Array) -> StateMessage:
        """What a follower sends: ``(eta_j, R(psi_j) nu_j)`` (docs/model.md §15)."""
        return state_message(eta, nu)

    def init(self, params: Params, graph: Graph, eta: Array, nu: Array, view: View) -> FilterState:
        return FilterState(initial_filter(params.gains.k1, graph, eta, nu, view))  # nu_d(0) = alpha_1(0)

    def estimate(self, params: Params, eta: Array, nu: Array) -> Array:
        """``f_hat``: zero."""
        return jnp.zeros_like(nu)

    def step(self, params, graph, ctrl: FilterState, eta, nu, neighbours, k, dt, thrust=None):
        psi = eta[:, 2]
        g = params.gains
        z1 = surface_error(graph, eta, neighbours)
        alpha = virtual_control(g.k1, graph, psi, z1, neighbours)
        nu_d_dot = filter_rate(alpha, ctrl.nu_d, g.gamma_filter)
        z2 = tracking_error(nu, ctrl.nu_d, thrust)
        f_hat = self.estimate(params, eta, nu)
        tau = -g.k2 * z2 + params.model.mass * nu_d_dot + f_hat
        return tau, FilterState(ctrl.nu_d + dt * nu_d_dot), LawOutput(f_hat, nu, None, z1)
