"""State-feedback predictor-based neural DSC, PNDSC (Section 3, docs/model.md §7).

Per follower, at ``t_k`` (docs/model.md §10 steps 2-8, 10):

- virtual control (11) and filter (12): ``gamma nu_d' = alpha_1 - nu_d``;
- ``z_2 = nu - nu_d``; basis ``phi(xi)`` with ``xi = [1, eta, nu]``;
- update law (18): ``W(t) = kappa W(t - t_d) + Gamma phi nu_tilde^T``, ``nu_tilde = nu_hat - nu``;
- control (16): ``tau = -k2 z_2 + M nu_d' + W^T phi``;
- predictor (17): ``M nu_hat' = tau - W^T phi - (k2 + xi_gain) nu_tilde``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

from jax import Array

from ..basis import nn_basis
from ..channel import StateMessage
from ..graph import Graph
from ..initial import predictor_start
from ..layout import materialize
from ..params import Params
from ._common import (
    filter_rate,
    init_weight_buffer,
    initial_filter,
    iterative_update,
    state_message,
    surface_error,
    virtual_control,
)
from .base import LawOutput, View


class StateFeedbackState(NamedTuple):
    """Controller state: filter output ``nu_d``, predictor ``nu_hat`` (each ``(M, 3)``),
    weight ring buffer ``(cap, M, s, 3)``."""

    nu_d: Array
    nu_hat: Array
    weights: Array


@dataclasses.dataclass(frozen=True)
class PNDSC:
    """PNDSC with state feedback.

    Attributes:
      buffer_capacity: static ring-buffer length; every run needs ``td_steps <= capacity``.
      predictor_init: ``"nu"`` for ``nu_hat(0) = nu(0)`` (default, docs/model.md §7 [choice]) or
        ``"nu_d"`` for ``nu_hat(0) = nu_d(0)`` (the other reading of the extracted text). With
        ``"nu"``, a scenario's traced ``initial.predictor_blend`` λ gives
        ``nu_hat(0) = (1 - λ) nu(0) + λ nu_d(0)`` (:func:`auvjax.initial.predictor_start`), so a
        sweep varies the start between the two readings.
    """

    buffer_capacity: int = 1
    predictor_init: str = "nu"
    name = "pndsc"
    feedback = "state"
    observes = False

    def __post_init__(self) -> None:
        if self.predictor_init not in ("nu", "nu_d"):
            raise ValueError(f"predictor_init must be 'nu' or 'nu_d', got {self.predictor_init!r}")
        if self.buffer_capacity < 1:
            raise ValueError(f"buffer_capacity must be >= 1, got {self.buffer_capacity}")

    def check(self, scenario: Any, batch: dict, dt: float) -> None:
        """Refuse (``ValueError``, one line) a predictor start set twice: ``predictor_init = "nu_d"``
        with ``initial.predictor_blend`` (which it would ignore)."""
        initial = scenario.get("initial") if isinstance(scenario.get("initial"), dict) else {}
        if self.predictor_init == "nu_d" and ("initial.predictor_blend" in batch or "predictor_blend" in initial):
            raise ValueError(
                "initial.predictor_blend blends nu_hat(0) between nu(0) and nu_d(0), and predictor_init = 'nu_d' "
                "(--predictor-init nu_d) would ignore it: drop one (initial.predictor_blend = 1 is nu_hat(0) = nu_d(0))"
            )

    def learning_signal(self, z2: Array, nu_tilde: Array) -> Array:
        """The error driving (18): the prediction error ``nu_tilde``."""
        return nu_tilde

    def message(self, ctrl: StateFeedbackState, eta: Array, nu: Array) -> StateMessage:
        """What a follower sends: ``(eta_j, R(psi_j) nu_j)`` (docs/model.md §15)."""
        return state_message(eta, nu)

    def init(self, params: Params, graph: Graph, eta: Array, nu: Array, view: View) -> StateFeedbackState:
        nu_d = initial_filter(params.gains.k1, graph, eta, nu, view)  # nu_d(0) = alpha_1(0)
        nu_hat = predictor_start(params.initial, nu, nu_d) if self.predictor_init == "nu" else nu_d
        n_basis = params.input_weights.shape[0] + 1
        return StateFeedbackState(
            nu_d, nu_hat, init_weight_buffer(self.buffer_capacity, eta.shape[0], n_basis, eta.dtype, eta.shape[2:])
        )

    def step(self, params, graph, ctrl: StateFeedbackState, eta, nu, neighbours, k, dt, thrust=None):
        psi = eta[:, 2]
        g = params.gains
        mass, k2 = params.model.mass, g.k2
        z1 = surface_error(graph, eta, neighbours)
        alpha = virtual_control(g.k1, graph, psi, z1, neighbours)
        nu_d_dot = filter_rate(alpha, ctrl.nu_d, g.gamma_filter)
        z2 = (
            nu - ctrl.nu_d if thrust is None or thrust.zeta is None else nu - ctrl.nu_d - thrust.zeta
        )  # docs/model.md §16
        phi = nn_basis(params.input_weights, eta, nu)
        nu_tilde = ctrl.nu_hat - nu
        buffer, f_hat, w_step_sq = iterative_update(
            ctrl.weights, k, g.td_steps, g.kappa, g.Gamma, phi, self.learning_signal(z2, nu_tilde)
        )
        tau = materialize(-k2 * z2 + mass * nu_d_dot + f_hat)  # stored once: the predictor and the plant read it
        seen = tau if thrust is None else thrust.applied(tau)  # the predictor's input (docs/model.md §16)
        nu_hat_dot = (seen - f_hat - (k2 + g.xi_gain) * nu_tilde) * (1.0 / mass)
        new = StateFeedbackState(ctrl.nu_d + dt * nu_d_dot, ctrl.nu_hat + dt * nu_hat_dot, buffer)
        return tau, new, LawOutput(f_hat, ctrl.nu_hat, None, z1, w_step_sq)
