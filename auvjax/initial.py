"""Initial conditions as a distribution: a random initial state per seed, and the predictor's
initial value (what a transient comparison of the laws needs to have a spread).

From the scenario's ``initial.eta`` ``η⁰`` and ``initial.nu`` ``ν⁰`` ``(M, 3)`` and the hull
target at ``t = 0``, ``c_i = Σ_k h_ik η_{L,k}(0)`` (the leaders' convex combination that the
containment error (7) measures against, so ``e_i(0) = η⁰_i − c_i``), follower ``i`` starts at

    η_i(0) = η⁰_i + (s − 1)(η⁰_i − c_i) + (ρ_i cos θ_i, ρ_i sin θ_i, h (2 u_{2,i} − 1))
    ν_i(0) = ν⁰_i + v ⊙ (2 u_{3:6,i} − 1)
    ρ_i = r √u_{0,i},  θ_i = 2π u_{1,i}

so the initial containment error is ``s e_i(0)`` plus a point drawn uniformly in the disc of
radius ``r`` (metres, in the earth frame's x-y plane), a heading uniform in ``[−h, h)``
(radians) and body velocities uniform in the box ``[−v, v)`` (``v``: surge, sway in m/s, yaw
rate in rad/s; a number or 3 numbers). Every draw stays within its bound: ``|Δ(x, y)| < r``,
``|Δψ| <= h``, ``|Δν_j| <= v_j``. ``s`` is the *offset scale*: ``0`` starts every follower on its
hull target, ``1`` at the scenario's state, ``2`` twice as far out (the scenario's headings
scale with the rest of ``e_i(0)``).

The uniforms are ``u_{c,i} = U[c M + i]`` of ``U =`` :func:`auvjax.disturbance.stream_uniforms`
``(key, STREAM, 0, 6 M)``: their own stream of the run's key, so a seed's disturbance and
channel draws do not change when the initial state is randomised, every law and cell of a
paired sweep (``common_disturbance``) starts from the same state for a given replicate, and
a seed gives the same state on every run (24-bit uniforms: the same values in float32 and
float64).

The PNDSC predictor starts at ``ν̂(0) = (1 − λ) ν(0) + λ ν_d(0)`` with the *predictor blend*
``λ ∈ [0, 1]``: ``0`` is docs/model.md §7's choice ``ν̂(0) = ν(0)`` (``ν̃(0) = 0``), ``1`` the other
reading ``ν̂(0) = ν_d(0) = α_1(0)``, exactly (the endpoints are selected, not computed).

Scenario keys (all optional, in the ``initial`` table)::

    initial.offset_scale = 1.0               # s >= 0
    initial.random.position_radius = 0.0     # r >= 0, m
    initial.random.heading = 0.0             # h in [0, π], rad
    initial.random.velocity = 0.0            # v >= 0, a number or [surge, sway, yaw]
    initial.predictor_blend = 0.0            # λ in [0, 1]

A scenario that names none of them runs exactly as before (``Params.initial`` is ``()``,
nothing is drawn); with any of them every value is traced, so a sweep varies them by these
keys. With the defaults the state equals the scenario's (``x + 0 (…)``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from .disturbance import stream_uniforms

#: The initial state's random stream (:func:`auvjax.disturbance.stream_uniforms`): "init".
STREAM = 0x696E6974


class InitialParams(NamedTuple):
    """The traced parameters of the family (module docstring) [scenario keys].

    Attributes:
      offset_scale: ``()`` s [``initial.offset_scale``].
      position_radius: ``()`` r in m [``initial.random.position_radius``].
      heading: ``()`` h in rad [``initial.random.heading``].
      velocity: ``(3,)`` v [``initial.random.velocity``].
      predictor_blend: ``()`` λ [``initial.predictor_blend``].
    """

    offset_scale: Array
    position_radius: Array
    heading: Array
    velocity: Array
    predictor_blend: Array


#: Sweepable names (the scenario keys) -> field of :class:`InitialParams`.
FIELDS = {
    "initial.offset_scale": "offset_scale",
    "initial.random.position_radius": "position_radius",
    "initial.random.heading": "heading",
    "initial.random.velocity": "velocity",
    "initial.predictor_blend": "predictor_blend",
}
#: Scenario keys of the family: the ``--set`` keys a scenario may gain.
SCENARIO_KEYS = (*FIELDS, "initial.random")
DEFAULTS = {
    "initial.offset_scale": 1.0,
    "initial.random.position_radius": 0.0,
    "initial.random.heading": 0.0,
    "initial.random.velocity": 0.0,
    "initial.predictor_blend": 0.0,
}
_RANDOM_KEYS = ("position_radius", "heading", "velocity")


def uses_initial(data: Mapping[str, Any]) -> bool:
    """Whether a scenario names any key of the family (its ``initial`` table has
    ``offset_scale``, ``random`` or ``predictor_blend``)."""
    initial = data.get("initial", {})
    return isinstance(initial, Mapping) and any(k in initial for k in ("offset_scale", "random", "predictor_blend"))


def _value(data: Mapping[str, Any], key: str) -> Any:
    node: Any = data
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return DEFAULTS[key]
        node = node[part]
    return node


def initial_params(data: Mapping[str, Any], dtype: Any) -> InitialParams:
    """The family's :class:`InitialParams` of a validated scenario (defaults: module docstring)."""
    scalar = lambda key: jnp.asarray(float(_value(data, key)), dtype)
    velocity = np.broadcast_to(np.asarray(_value(data, "initial.random.velocity"), float), (3,))
    return InitialParams(
        offset_scale=scalar("initial.offset_scale"),
        position_radius=scalar("initial.random.position_radius"),
        heading=scalar("initial.random.heading"),
        velocity=jnp.asarray(velocity, dtype),
        predictor_blend=scalar("initial.predictor_blend"),
    )


def value_problems(name: str, values: Any) -> list[str]:
    """Problems of the values of one parameter of the family (a scenario's or a batch's), one line each."""
    try:
        arr = np.asarray(values, float)
    except (TypeError, ValueError):
        return [f"{name} must be numbers (got {values!r})"]
    if arr.dtype.kind != "f" or not np.all(np.isfinite(arr)):
        return [f"{name} must be finite numbers (got {values!r})"]
    shown = arr.ravel()[:6].tolist()
    if name == "initial.random.heading" and np.any((arr < 0) | (arr > math.pi)):
        return [f"{name} must lie in [0, π] rad (a heading drawn in [-h, h]; got {shown})"]
    if name == "initial.predictor_blend" and np.any((arr < 0) | (arr > 1)):
        return [f"{name} must lie in [0, 1] (0: ν̂(0) = ν(0), 1: ν̂(0) = ν_d(0); got {shown})"]
    if np.any(arr < 0):
        return [f"{name} must be >= 0 (got {shown})"]
    return []


def scenario_problems(data: Mapping[str, Any]) -> list[str]:
    """Every problem of the family's keys in a scenario's ``initial`` table, one line each."""
    if not uses_initial(data):
        return []
    initial = data["initial"]
    problems: list[str] = []
    random = initial.get("random", {})
    if not isinstance(random, Mapping):
        return [f"initial.random must be a table with keys {list(_RANDOM_KEYS)} (got {random!r})"]
    unknown = sorted(set(random) - set(_RANDOM_KEYS))
    if unknown:
        problems.append(f"initial.random has unknown keys {unknown}; valid: {list(_RANDOM_KEYS)}")
    for key in FIELDS:
        value = _value(data, key)
        shape = np.shape(value) if not isinstance(value, (str, Mapping)) else None
        allowed = [(), (3,)] if key == "initial.random.velocity" else [()]
        if shape not in allowed:
            problems.append(f"{key} must be a number{' or 3 numbers' if len(allowed) > 1 else ''} (got {value!r})")
            continue
        problems += value_problems(key, value)
    return problems


def draw(params: InitialParams, key: Array, eta: Array, nu: Array, target: Array) -> tuple[Array, Array]:
    """``(η(0), ν(0))`` of the family (module docstring) for the run's raw key ``(2, *b)``.

    ``eta``, ``nu``, ``target``: ``(M, 3, *b)`` the scenario's state and the hull target at ``t = 0``.
    """
    m = eta.shape[0]
    u = stream_uniforms(key, STREAM, jnp.zeros((), jnp.int32), 6 * m, eta.dtype)
    u = u.reshape((6, m) + u.shape[1:])  # u[c, i]
    rho = params.position_radius * jnp.sqrt(u[0])
    theta = (2 * math.pi) * u[1]
    offset = jnp.stack([rho * jnp.cos(theta), rho * jnp.sin(theta), params.heading * (2 * u[2] - 1)], axis=1)
    eta0 = eta + (params.offset_scale - 1) * (eta - target) + offset
    nu0 = nu + _per_axis(params.velocity, nu) * (2 * u[3:6].swapaxes(0, 1) - 1)
    return eta0, nu0


def _per_axis(v: Array, like: Array) -> Array:
    """``v`` ``(3, *b)`` aligned with ``(M, 3, *b)`` (per run, ``(3,)`` broadcasts already)."""
    return v if v.ndim == 1 else v[None]


def predictor_start(params: Any, nu: Array, nu_d: Array) -> Array:
    """``ν̂(0) = (1 − λ) ν(0) + λ ν_d(0)`` with the blend of ``params`` (``()``: ``ν(0)``)."""
    if not isinstance(params, InitialParams):
        return nu
    lam = params.predictor_blend
    blended = nu + lam * (nu_d - nu)
    return jnp.where(lam == 0, nu, jnp.where(lam == 1, nu_d, blended))
