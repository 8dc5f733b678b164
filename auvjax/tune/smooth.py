"""A smooth surrogate of the thruster limits (docs/model.md §16) for the training rollouts of ``auvjax tune``.

The exact chain (:class:`auvjax.thrusters.Thrusters`) clips twice per step, saturation then
rate limit, so the cost is only piecewise smooth in the gains: it has a kink wherever one
step of one follower's axis enters or leaves a limit. Its gradient is exact (it matches
central differences of 1e-7 in log-gain), but on ``thrust_limited`` the rate limit is active
in 10-40 % of the steps of the first 20 s, and the kinks are then so dense that the exact
gradient says nothing about the cost a step of the optimiser away: on a 10 s run with
anti-windup, central differences of 1e-4, 1e-3 and 1e-2 in log k1 and log K_zeta disagree
with it in sign (for K_zeta also with each other); without the rate limit they agree.
``[train] smooth_limits = true`` trains on this surrogate instead, per follower and axis::

    sat(tau) = tau_max tanh(tau / tau_max)
    u(k)     = u(k-1) + r_max dt tanh((sat(tau(k)) - u(k-1)) / (r_max dt))

(the same bounds, approached smoothly; an ``inf`` limit stays exact). The lag, the anti-windup
and what the predictor sees are those of :class:`~auvjax.thrusters.Thrusters`. On 40 s of
``thrust_limited`` with anti-windup, the surrogate's gradient of the tail RMS in log k1, k2
and K_zeta agrees with central differences of 1e-3 to 3e-2 to 5 % (k1, k2: 0.2 %), that of
the transient part in sign. Only training uses it: the held-out validation
(:mod:`auvjax.tune.validate`) runs the exact limits, where gains may do worse than on the
surrogate (``sweeps/tune/saturated.toml`` says how far they are let move).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from jax import Array

from ..thrusters import ThrusterParams, Thrusters, ThrusterState


def soft_clip(x: Array, bound: Array) -> Array:
    """``bound tanh(x / bound)``: ``x`` where ``bound`` is ``inf`` (with finite gradients there)."""
    finite = jnp.isfinite(bound)
    safe = jnp.where(finite, bound, 1.0)
    return jnp.where(finite, safe * jnp.tanh(x / safe), x)


@dataclasses.dataclass(frozen=True)
class SmoothThrusters(Thrusters):
    """:class:`~auvjax.thrusters.Thrusters` with the saturation and the rate limit smoothed (module docstring)."""

    def _chain(self, params: ThrusterParams, state: ThrusterState, tau: Array, dt: float) -> tuple[Array, Array]:
        saturated = soft_clip(tau, params.tau_max)
        u = state.u + soft_clip(saturated - state.u, params.rate_max * dt)
        return u, state.lag * state.tau_a + (1.0 - state.lag) * u


def smoothed(actuator: Thrusters) -> SmoothThrusters:
    """The surrogate of an exact thruster chain (same static options)."""
    return SmoothThrusters(anti_windup=actuator.anti_windup, predictor_input=actuator.predictor_input)


__all__ = ["SmoothThrusters", "smoothed", "soft_clip"]
