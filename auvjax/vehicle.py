"""Horizontal-plane AUV model (3), Table 1 (docs/model.md §3), and its integrators.

Every function works on a fleet of ``M`` followers: positions ``eta`` and velocities
``nu`` are ``(M, 3)`` arrays ``[x, y, psi]`` and ``[u, v, r]``; model coefficients are
``(M, 3)`` so that heterogeneous fleets need nothing special. ``axis`` names the component
axis (the last by default); the engine passes ``axis=1`` so that the same code runs on
batch-minor ``(M, 3, B)`` arrays (:mod:`auvjax.layout`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

from .layout import materialize, reduce_leading
from .trig import SHIFT_LIMIT, sincos, sincos_shift


class Model(NamedTuple):
    """Per-follower model coefficients of the Infante AUV, each ``(M, 3)`` (the built-in vehicle).

    ``M = diag(mass)``, ``D(nu) = diag(damping_linear + damping_quadratic |nu|)``,
    ``g = restoring`` (constant; zero in the horizontal plane).

    A vehicle is its coefficients' NamedTuple: ``from_scenario`` builds them from the
    scenario's ``model`` table and ``lumped`` is its unknown dynamics ``f`` (13), which the
    integrators and metrics call; ``mass`` (known to the controller, docs/model.md §3) is required of
    every vehicle. Another vehicle is another such NamedTuple, registered with
    :func:`auvjax.registry.register_vehicle` and chosen by the scenario key ``"vehicle"``.
    """

    mass: Array
    damping_linear: Array
    damping_quadratic: Array
    restoring: Array

    @classmethod
    def from_scenario(cls, data: Any, m: int, dtype: Any) -> Model:
        model = data["model"]
        per3 = lambda x: jnp.asarray(np.broadcast_to(np.asarray(x, float), (m, 3)), dtype)
        return cls(
            mass=per3(model["m"]),
            damping_linear=per3(model["damping_linear"]),
            damping_quadratic=per3(model["damping_quadratic"]),
            restoring=per3(model.get("restoring", [0.0, 0.0, 0.0])),
        )

    def lumped(self, nu: Array, tau_w: Array, axis: int = -1) -> Array:
        """(13): ``f = C(nu) nu + D(nu) nu + g - tau_w``."""
        return coriolis_times_nu(self, nu, axis) + damping_times_nu(self, nu) + self.restoring - tau_w


def _parts(v: Array, axis: int) -> tuple[Array, Array, Array]:
    return tuple(lax.index_in_dim(v, i, axis, keepdims=False) for i in range(3))


def _rotate(c: Array, s: Array, v: Array, axis: int, sign: float) -> Array:
    vx, vy, vr = _parts(v, axis)
    return jnp.stack([c * vx - sign * s * vy, sign * s * vx + c * vy, vr], axis)


def rotate(psi: Array, v: Array, axis: int = -1) -> Array:
    """``R(psi) v`` (4) for ``psi`` of shape ``(...)`` and ``v`` with its 3 components on ``axis``."""
    s, c = materialize(sincos(psi))
    return _rotate(c, s, v, axis, 1.0)


def rotate_t(psi: Array, v: Array, axis: int = -1) -> Array:
    """``R(psi)^T v``, the earth-to-body rotation."""
    s, c = materialize(sincos(psi))
    return _rotate(c, s, v, axis, -1.0)


def coriolis_times_nu(model: Model, nu: Array, axis: int = -1) -> Array:
    """``C(nu) nu = [-m22 v r, m11 u r, (m22 - m11) u v]`` (Table 1)."""
    u, v, r = _parts(nu, axis)
    m11, m22, _ = _parts(model.mass, axis)
    return jnp.stack([-m22 * v * r, m11 * u * r, (m22 - m11) * u * v], axis)


def damping_times_nu(model: Model, nu: Array) -> Array:
    """``D(nu) nu`` with ``D = diag(d_lin + d_quad |nu|)`` (Table 1)."""
    return (model.damping_linear + model.damping_quadratic * jnp.abs(nu)) * nu


def lumped_dynamics(model: Any, nu: Array, tau_w: Array, axis: int = -1) -> Array:
    """Unknown lumped dynamics (13), ``f = C(nu) nu + D(nu) nu + g - tau_w`` for the built-in
    vehicle: the ``lumped`` method of the vehicle whose coefficients ``model`` holds."""
    return model.lumped(nu, tau_w, axis)


def _derivative_sc(model: Model, sc: tuple[Array, Array], nu: Array, tau: Array, tau_w: Array, axis: int):
    """(3) with the heading's ``(sin psi, cos psi)`` given."""
    s, c = sc
    return _rotate(c, s, nu, axis, 1.0), (tau - lumped_dynamics(model, nu, tau_w, axis)) * (1.0 / model.mass)


def derivative(model: Model, eta: Array, nu: Array, tau: Array, tau_w: Array, axis: int = -1) -> tuple[Array, Array]:
    """Right-hand side of (3): ``eta' = R(psi) nu``, ``M nu' = tau - f``."""
    psi = lax.index_in_dim(eta, 2, axis, keepdims=False)
    return _derivative_sc(model, materialize(sincos(psi)), nu, tau, tau_w, axis)


def _rk4_combine(eta: Array, nu: Array, ks: tuple, dt: float) -> tuple[Array, Array]:
    """The classical RK4 update from the four stages ``ks = ((k1e, k1n), ..., (k4e, k4n))``."""
    (k1e, k1n), (k2e, k2n), (k3e, k3n), (k4e, k4n) = ks
    eta_next = eta + (dt / 6.0) * (k1e + 2.0 * k2e + 2.0 * k3e + k4e)
    nu_next = nu + (dt / 6.0) * (k1n + 2.0 * k2n + 2.0 * k3n + k4n)
    return eta_next, nu_next


def _rk4(model, eta, nu, tau, tau_w, dt, axis):
    """Classical RK4 over one step with ``tau``, ``tau_w`` held (docs/model.md §10 step 9)."""
    k1e, k1n = materialize(derivative(model, eta, nu, tau, tau_w, axis))
    k2e, k2n = materialize(derivative(model, eta + 0.5 * dt * k1e, nu + 0.5 * dt * k1n, tau, tau_w, axis))
    k3e, k3n = materialize(derivative(model, eta + 0.5 * dt * k2e, nu + 0.5 * dt * k2n, tau, tau_w, axis))
    k4 = derivative(model, eta + dt * k3e, nu + dt * k3n, tau, tau_w, axis)
    return _rk4_combine(eta, nu, ((k1e, k1n), (k2e, k2n), (k3e, k3n), k4), dt)


def _rk4_shifted(model, eta, nu, tau, tau_w, dt, axis):
    """:func:`_rk4` with the stages' headings turned from the step's by :func:`sincos_shift`.

    Stage ``j`` needs ``R(psi + d_j)`` with ``d_j = h_j k_{j-1}[psi]`` (``h = dt/2, dt/2, dt``);
    its sine and cosine come from those of ``psi`` (computed once, shared with the law) for
    the runs whose every ``|d_j|`` (all followers) is within :data:`~auvjax.trig.SHIFT_LIMIT`.
    The other runs (a heading rate above ``pi / (4 dt)``, e.g. 785 rad/s at 1 ms, or a NaN)
    take the step of :func:`_rk4`, selected per run::

        (eta, nu)_b = fast_b  if max_{i,j} |d_j[i, b]| <= SHIFT_LIMIT  else  direct_b

    so that a run's step never depends on the other runs of its batch. :func:`_rk4` is
    evaluated only when some run of the batch needs it (``lax.cond``). The two agree to
    rounding (the stage heading ``psi + d_j`` is not rounded before its sine is taken).
    """
    psi = lax.index_in_dim(eta, 2, axis, keepdims=False)
    sc = materialize(sincos(psi))
    k1e, k1n = materialize(_derivative_sc(model, sc, nu, tau, tau_w, axis))
    d2 = (0.5 * dt) * lax.index_in_dim(k1e, 2, axis, keepdims=False)
    k2e, k2n = materialize(_derivative_sc(model, sincos_shift(*sc, d2), nu + 0.5 * dt * k1n, tau, tau_w, axis))
    d3 = (0.5 * dt) * lax.index_in_dim(k2e, 2, axis, keepdims=False)
    k3e, k3n = materialize(_derivative_sc(model, sincos_shift(*sc, d3), nu + 0.5 * dt * k2n, tau, tau_w, axis))
    d4 = dt * lax.index_in_dim(k3e, 2, axis, keepdims=False)
    k4 = _derivative_sc(model, sincos_shift(*sc, d4), nu + dt * k3n, tau, tau_w, axis)
    fast = _rk4_combine(eta, nu, ((k1e, k1n), (k2e, k2n), (k3e, k3n), k4), dt)
    # Per run (the follower axis reduced, the batch axes kept); NaN compares False: direct.
    within = (jnp.abs(d2) <= SHIFT_LIMIT) & (jnp.abs(d3) <= SHIFT_LIMIT) & (jnp.abs(d4) <= SHIFT_LIMIT)
    small = reduce_leading(within, 1, "all")

    def per_run(fast):
        direct = _rk4(model, eta, nu, tau, tau_w, dt, axis)
        pick = jnp.expand_dims(small, (0, axis))  # (1, 1, *b) against (M, 3, *b)
        return jax.tree.map(lambda f, d: jnp.where(pick, f, d), fast, direct)

    return lax.cond(jnp.all(small), lambda fast: fast, per_run, fast)


def plant_step(
    model: Model,
    eta: Array,
    nu: Array,
    tau: Array,
    tau_w: Array,
    dt: float,
    integrator: str = "rk4",
    axis: int = -1,
    rotations: str = "direct",
) -> tuple[Array, Array]:
    """Advance (3) over one step with ``tau`` and ``tau_w`` held (docs/model.md §10 step 9).

    ``integrator`` is static: ``"rk4"`` (classical fourth order, the default) or ``"euler"``.
    ``rotations`` is the RK4 variant, chosen by the caller (the engine: ``"shifted"`` for
    batch-minor CPU arrays): ``"direct"`` evaluates every stage's ``sin``/``cos``,
    ``"shifted"`` turns the step's own by the addition theorem (:func:`_rk4_shifted`); the two
    agree to rounding.
    """
    if integrator == "euler":
        de, dn = derivative(model, eta, nu, tau, tau_w, axis)
        return eta + dt * de, nu + dt * dn
    if integrator != "rk4":
        raise ValueError(f"unknown integrator {integrator!r}: use 'rk4' or 'euler'")
    if rotations == "shifted":
        return _rk4_shifted(model, eta, nu, tau, tau_w, dt, axis)
    if rotations != "direct":
        raise ValueError(f"unknown rotations {rotations!r}: use 'direct' or 'shifted'")
    return _rk4(model, eta, nu, tau, tau_w, dt, axis)
