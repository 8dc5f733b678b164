"""Neural-network basis of Assumption 2 (docs/model.md §6).

``f_i ~ W_i^T phi(xi_i)`` with ``phi(xi) = [1, sigma(V xi)]``,
``sigma(x) = (1 - e^{-x}) / (1 + e^{-x}) = tanh(x / 2)`` and NN input
``xi_i = [1, eta_i, nu_i]``.

Shapes are per run, followers first; trailing batch axes are allowed (:mod:`auvjax.layout`).
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array

from .layout import materialize, sum_terms


def nn_basis(input_weights: Array, eta: Array, nu: Array) -> Array:
    """Basis ``phi(xi)`` of shape ``(M, s)``, ``s = n_hidden + 1``, for ``(M, 3)`` inputs and ``V`` ``(n_hidden, 7)``."""
    ones = jnp.ones_like(eta[:, :1])
    nn_input = jnp.concatenate([ones, eta, nu], axis=1)  # xi, (M, 7)
    pre = sum_terms(nn_input.shape[1], lambda c: input_weights[None, :, c] * nn_input[:, None, c])  # V xi
    return materialize(jnp.concatenate([ones, jnp.tanh(0.5 * pre)], axis=1))  # read by the update and W^T phi


def nn_output(weights: Array, phi: Array) -> Array:
    """``W^T phi`` per follower: ``(M, s, 3), (M, s) -> (M, 3)`` (multiply-adds over ``s``)."""
    return sum_terms(weights.shape[1], lambda j: weights[:, j] * phi[:, j, None])
