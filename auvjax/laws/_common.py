"""Pieces shared by the containment laws (docs/model.md §7-9).

Each function works on one run's fleet: ``(M, 3)`` states, ``(M, s, 3)`` weights, with
optional trailing batch axes (:mod:`auvjax.layout`).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array, lax

from ..basis import nn_output
from ..channel import Neighbours, StateMessage
from ..graph import Graph
from ..layout import materialize, reduce_leading, sum_terms
from ..vehicle import rotate, rotate_t


def surface_error(graph: Graph, eta: Array, neighbours: Neighbours) -> Array:
    """``z_i1 = R^T(psi_i) [sum_j a_ij (eta_i - eta_j) + sum_l a_il (eta_i - phi_l)]`` (docs/model.md §7).

    The neighbours' ``eta_j``, ``phi_l`` are follower i's held copies (:mod:`auvjax.channel`);
    its own ``eta_i`` is its current state (docs/model.md §15).
    """
    consensus = graph.degree[:, None] * eta - neighbours.pos_ff - neighbours.pos_fl
    return rotate_t(eta[:, 2], consensus, axis=1)


def virtual_control(k1: Array, graph: Graph, psi: Array, z1: Array, neighbours: Neighbours) -> Array:
    """Virtual control (11)/(55): ``(1/d_i)[-k1 z1 + R^T(psi_i)(sum_j a_ij R(psi_j) nu_j + sum_l a_il phi_l')]``.

    The neighbours' velocities are ``R(psi_j) nu_j`` (state feedback, (11)) or
    ``R(psi_j) nu_hat_j`` (output feedback, (55)), as the law's ``message`` sends them.
    """
    feedforward = rotate_t(psi, neighbours.vel_ff + neighbours.vel_fl, axis=1)
    return (-k1 * z1 + feedforward) * (1.0 / graph.degree[:, None])  # one division per run, not per step


def state_message(eta: Array, nu: Array) -> StateMessage:
    """What a state-feedback follower sends: ``(eta_j, R(psi_j) nu_j)`` (docs/model.md §15)."""
    return StateMessage(eta, rotate(eta[:, 2], nu, axis=1))


def initial_filter(k1: Array, graph: Graph, eta: Array, velocity: Array, view) -> Array:
    """``nu_d(0) = alpha(0)``: the virtual control over the initial messages ``(eta_j, R(psi_j) v_j)``
    (``v`` the velocity the law sends: ``nu`` or ``nu_hat``; ``view`` of :meth:`~auvjax.laws.base.Law.init`)."""
    psi = eta[:, 2]
    neighbours = view(StateMessage(eta, rotate(psi, velocity, axis=1)))
    return virtual_control(k1, graph, psi, surface_error(graph, eta, neighbours), neighbours)


def filter_rate(alpha: Array, nu_d: Array, gamma_filter: Array) -> Array:
    """First-order DSC filter (12)/(56): ``gamma nu_d' = alpha - nu_d``."""
    return (alpha - nu_d) * (1.0 / gamma_filter[:, None])


def init_weight_buffer(capacity: int, n_followers: int, n_basis: int, dtype, batch_shape: tuple = ()) -> Array:
    """Ring buffer of the last ``capacity`` weight matrices, zero before t = 0: ``(cap, M, s, 3, *batch)``."""
    return jnp.zeros((capacity, n_followers, n_basis, 3) + tuple(batch_shape), dtype)


def _read_slot(buffer: Array, slot: Array) -> Array:
    """``buffer[slot]``; ``slot`` is a scalar or one slot per run (trailing batch shape)."""
    if slot.size == 1:
        return lax.dynamic_index_in_dim(buffer, slot.reshape(()), keepdims=False)
    # One slot per run: select among the (few) slots, which keeps the batch axis innermost.
    out = buffer[0]
    for c in range(1, buffer.shape[0]):
        out = jnp.where(slot == c, buffer[c], out)
    return out


def iterative_update(
    buffer: Array, k: Array, td_steps: Array, kappa: Array, Gamma: Array, phi: Array, signal: Array
) -> tuple[Array, Array, Array]:
    """Iterative update law (18)/(47): ``W(t_k) = kappa W(t_k - t_d) + Gamma phi signal^T``.

    ``buffer[j]`` holds ``W(t_i)`` for the latest ``i = j (mod cap)``; ``W(t_k - t_d)`` is read
    from slot ``(k - td_steps) mod cap`` (zero before t = 0) and ``W(t_k)`` written to slot
    ``k mod cap``, so any ``1 <= td_steps <= cap`` works with one static buffer size. With
    ``cap = 1`` the buffer is just the previous weights (no indexing at all).
    Returns ``(buffer, W(t_k)^T phi, sum_i ||W_i(t_k) - W_i(t_{k-1})||_F^2)``.

    The NN output and the step norm are taken from the update's rank-one form,
    ``W(t_k)^T phi = kappa W(t_k - t_d)^T phi + Gamma |phi|^2 signal`` and (``cap = 1``)
    ``W(t_k) - W(t_{k-1}) = (kappa - 1) W(t_{k-1}) + Gamma phi signal^T`` (``td_steps = 1``, any
    ``cap``: the results do not depend on the buffer size), so that each reads
    the old weights rather than the new ones (equal up to rounding): on batch-minor arrays
    the new weights are then written once and never read back within the step.
    """
    cap = buffer.shape[0]
    if cap == 1:
        delayed = previous = buffer[0]
    else:
        delayed = _read_slot(buffer, (k - td_steps) % cap)
        previous = lax.dynamic_index_in_dim(buffer, (k - 1) % cap, keepdims=False)
    gain_phi = Gamma[:, None] * phi  # (M, s)
    update = gain_phi[:, :, None] * signal[:, None, :]  # Gamma phi signal^T, (M, s, 3)
    weights = kappa[:, None, None] * delayed + update
    if cap == 1:
        buffer = weights[None]
        diff = (kappa[:, None, None] - 1.0) * previous + update
    else:
        buffer = lax.dynamic_update_index_in_dim(buffer, weights, k % cap, 0)
        # td_steps = 1 reads W(t_{k-1}) as the delayed weights: the cap = 1 form, bit for bit,
        # so that a run's result does not depend on the buffer size it runs with.
        diff = jnp.where(td_steps == 1, (kappa[:, None, None] - 1.0) * previous + update, weights - previous)
    phi_sq = sum_terms(phi.shape[1], lambda j: phi[:, j] * phi[:, j])
    f_hat = kappa[:, None] * nn_output(delayed, phi) + (Gamma * phi_sq)[:, None] * signal
    per_axis = sum_terms(diff.shape[1], lambda j: diff[:, j] * diff[:, j])  # over the basis first, as W^T phi
    step_sq = reduce_leading(per_axis, 2)
    return buffer, materialize(f_hat), step_sq  # f_hat: read by the control and the predictor
