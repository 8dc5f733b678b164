"""Actuators: what the thrusters deliver of the commanded control (a component; docs/model.md §10, §16).

An actuator is a frozen (static, hashable) dataclass, registered by name
(:func:`auvjax.registry.register_actuator`) and chosen by ``RunConfig.actuator``, with its
own state NamedTuple and its own parameters (``Params.actuator``) and pure methods::

    init(params, tau_shape, dtype, dt) -> state
    step(params, state, tau_cmd, dt, mass) -> (state, tau_applied, diagnostics)   # tau held over [t_k, t_k + dt]
    thrust(params, state, dt) -> Thrust                          # optional: what the law sees (docs/model.md §16)

:func:`auvjax.core.step` calls it between the law (docs/model.md §10 step 7, ``tau_cmd``) and the
plant (step 9, ``tau_applied``); the metrics and records report the applied thrust. The
ideal actuator here is the identity, which is docs/model.md §7-10 exactly; thruster limits (docs/model.md
§16) are :class:`auvjax.thrusters.Thrusters`, whose ``thrust`` gives the law the applied
thrust (for its predictor or observer) and the anti-windup state.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

from jax import Array


class NoState(NamedTuple):
    """The state of an actuator that keeps none."""


@dataclasses.dataclass(frozen=True)
class IdealActuator:
    """The thrusters deliver the commanded ``tau`` exactly (docs/model.md §7, (16))."""

    name = "ideal"

    def init(self, params: Any, shape: tuple[int, ...], dtype: Any, dt: float) -> NoState:
        return NoState()

    def step(self, params: Any, state: NoState, tau: Array, dt: float, mass: Array) -> tuple[NoState, Array, dict]:
        return state, tau, {}
