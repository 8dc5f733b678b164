"""Leader trajectories of the paper example (Section 5.2, docs/model.md §5).

``eta0(t) = [0.1 t, 6 sin(0.1 t), atan2(0.6 cos(0.1 t), 0.1)]`` and leader ``l`` is
``eta0(t) + o_l`` with a fixed earth-frame offset. Velocities are analytic.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import Array

#: The only reference trajectory supported; scenarios must name it verbatim.
PAPER_ETA0 = "[0.1 t, 6 sin(0.1 t), atan2(0.6 cos(0.1 t), 0.1)]"
#: The leaders' peak speed per axis, ``max_t |eta0'(t)|`` (m/s, m/s, rad/s): ``0.1``, ``0.6`` and,
#: where ``cos(0.1 t) = 0``, ``0.006 / 0.01``.
PEAK_SPEED = (0.1, 0.6, 0.6)


def leader_states(t: Array, offsets: Array) -> tuple[Array, Array]:
    """Positions ``phi_l(t)`` and velocities ``phi_l'(t)``, each ``(L, 3)``."""
    s, c = jnp.sin(0.1 * t), jnp.cos(0.1 * t)
    y_rate = 0.6 * c
    eta0 = jnp.stack([0.1 * t, 6.0 * s, jnp.arctan2(y_rate, 0.1)])
    psi_rate = 0.1 * (-0.06 * s) / (y_rate**2 + 0.01)
    eta0_dot = jnp.stack([jnp.full_like(t, 0.1), y_rate, psi_rate])
    pos = eta0[None, :] + offsets
    vel = jnp.broadcast_to(eta0_dot[None, :], offsets.shape)
    return pos, vel


def leader_states_batched(t: Array, offsets: Array) -> tuple[Array, Array]:
    """:func:`leader_states` for offsets with trailing batch axes, ``(L, 3, *b)`` (:mod:`auvjax.layout`)."""
    fn = lambda o: leader_states(t, o)
    for _ in range(offsets.ndim - 2):
        fn = jax.vmap(fn, in_axes=-1, out_axes=-1)
    return fn(offsets)
