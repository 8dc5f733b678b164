"""Output-feedback PNDSC with the neural observer (Section 4, docs/model.md §9).

Only ``eta`` is measured. Per follower, at ``t_k``, with ``eta_tilde = eta_hat - eta``:

- virtual control (55) on the neighbours' observed velocities, filter (56);
- ``z2_hat = nu_hat - nu_d``; basis ``phi(xi_hat)``, ``xi_hat = [1, eta_hat, nu_hat]``;
- update law (47): ``W(t) = kappa W(t - t_d) + Gamma phi (R^T(psi) eta_tilde)^T`` (sign ``+``,
  docs/model.md §9; ``update_sign=-1`` exists only to test that the wrong sign diverges);
- control (58): ``tau = -k2 z2_hat + W^T phi + M nu_d' + M (K2 R^T(psi) eta_tilde)``;
- observer (39): ``eta_hat' = -K1 eta_tilde + R(psi) nu_hat``,
  ``nu_hat' = -K2 R^T(psi) eta_tilde + M^{-1} (tau - W^T phi)``.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from ..basis import nn_basis
from ..channel import StateMessage
from ..graph import Graph
from ..layout import materialize
from ..params import Params
from ..vehicle import rotate, rotate_t
from ._common import filter_rate, init_weight_buffer, iterative_update, surface_error, virtual_control
from .base import LawOutput, View


class OutputFeedbackState(NamedTuple):
    """Controller state: filter ``nu_d``, observer ``eta_hat``, ``nu_hat`` (each ``(M, 3)``),
    weight ring buffer ``(cap, M, s, 3)``."""

    nu_d: Array
    eta_hat: Array
    nu_hat: Array
    weights: Array


@dataclasses.dataclass(frozen=True)
class OutputPNDSC:
    """PNDSC with output feedback through the neural observer.

    Attributes:
      buffer_capacity: static ring-buffer length (``td_steps <= capacity``).
      eta_hat_init: ``"eta"`` (default, ``eta_hat(0) = eta(0)``) or ``"zero"``.
      nu_hat_init: ``"zero"`` (default, ``nu_hat(0) = 0``) or ``"nu"`` (``nu_hat(0) = nu(0)``).
      update_sign: ``+1`` (docs/model.md §9); ``-1`` is a test-only switch for the wrong sign.
    """

    buffer_capacity: int = 1
    eta_hat_init: str = "eta"
    nu_hat_init: str = "zero"
    update_sign: float = 1.0
    name = "pndsc"
    feedback = "output"
    observes = True  # positions only: velocities come from the observer

    def __post_init__(self) -> None:
        if self.eta_hat_init not in ("eta", "zero"):
            raise ValueError(f"eta_hat_init must be 'eta' or 'zero', got {self.eta_hat_init!r}")
        if self.nu_hat_init not in ("zero", "nu"):
            raise ValueError(f"nu_hat_init must be 'zero' or 'nu', got {self.nu_hat_init!r}")
        if self.buffer_capacity < 1:
            raise ValueError(f"buffer_capacity must be >= 1, got {self.buffer_capacity}")

    def message(self, ctrl: OutputFeedbackState, eta: Array, nu: Array) -> StateMessage:
        """What a follower sends: ``(eta_j, R(psi_j) nu_hat_j)``, its observer's velocity (docs/model.md §15)."""
        return StateMessage(eta, rotate(eta[:, 2], ctrl.nu_hat, axis=1))

    def init(self, params: Params, graph: Graph, eta: Array, nu: Array, view: View) -> OutputFeedbackState:
        psi = eta[:, 2]
        eta_hat = eta if self.eta_hat_init == "eta" else jnp.zeros_like(eta)
        nu_hat = jnp.zeros_like(nu) if self.nu_hat_init == "zero" else nu
        neighbours = view(StateMessage(eta, rotate(psi, nu_hat, axis=1)))
        z1 = surface_error(graph, eta, neighbours)
        nu_d = virtual_control(params.gains.k1, graph, psi, z1, neighbours)  # nu_d(0) = alpha_2(0)
        n_basis = params.input_weights.shape[0] + 1
        buffer = init_weight_buffer(self.buffer_capacity, eta.shape[0], n_basis, eta.dtype, eta.shape[2:])
        return OutputFeedbackState(nu_d, eta_hat, nu_hat, buffer)

    def step(self, params, graph, ctrl: OutputFeedbackState, eta, nu, neighbours, k, dt, thrust=None):
        del nu  # output feedback: velocities are not measured
        psi = eta[:, 2]
        g = params.gains
        mass, k2 = params.model.mass, g.k2
        eta_tilde = ctrl.eta_hat - eta
        body_err = rotate_t(psi, eta_tilde, axis=1)
        z1 = surface_error(graph, eta, neighbours)
        alpha = virtual_control(g.k1, graph, psi, z1, neighbours)
        nu_d_dot = filter_rate(alpha, ctrl.nu_d, g.gamma_filter)
        z2_hat = ctrl.nu_hat - ctrl.nu_d
        if thrust is not None and thrust.zeta is not None:  # anti-windup (docs/model.md §16)
            z2_hat = z2_hat - thrust.zeta
        phi = nn_basis(params.input_weights, ctrl.eta_hat, ctrl.nu_hat)
        buffer, f_hat, w_step_sq = iterative_update(
            ctrl.weights, k, g.td_steps, g.kappa, g.Gamma, phi, self.update_sign * body_err
        )
        tau = materialize(-k2 * z2_hat + f_hat + mass * nu_d_dot + mass * (g.K2_observer * body_err))  # read twice
        eta_hat_dot = -g.K1_observer * eta_tilde + rotate(psi, ctrl.nu_hat, axis=1)
        seen = tau if thrust is None else thrust.applied(tau)  # the observer's input (docs/model.md §16)
        nu_hat_dot = -g.K2_observer * body_err + (seen - f_hat) * (1.0 / mass)
        new = OutputFeedbackState(
            ctrl.nu_d + dt * nu_d_dot, ctrl.eta_hat + dt * eta_hat_dot, ctrl.nu_hat + dt * nu_hat_dot, buffer
        )
        return tau, new, LawOutput(f_hat, ctrl.nu_hat, ctrl.eta_hat, z1, w_step_sq)
