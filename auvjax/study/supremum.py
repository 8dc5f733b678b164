"""The run suprema Theorem 1 needs, as a reducer of the engine's loop (docs/model.md §14).

``q̄_i1`` bounds the DSC filter error ``‖ν_id − α_i1‖`` and ``W̄`` bounds ``‖W_i(t)‖_F``;
the metrics do not report them, so the study re-runs the same runs (same parameters, same
PRNG keys, so the same trajectories) on the batch-minor engine with :class:`Suprema` beside
the metrics (``simulate_batch(..., reducers=(Suprema(),))``), which folds in, per follower:

- the filter error at ``t_k``, read from the law's own Euler update of (12)/(56):
  ``ν_id(t_{k+1}) = ν_id(t_k) + dt (α_i − ν_id(t_k))/γ`` gives
  ``‖ν_id − α_i‖ = γ ‖ν_id(t_{k+1}) − ν_id(t_k)‖ / dt`` for any law with a ``nu_d`` state;
- ``‖Ŵ_i(t_k)‖_F``, from the slot ``k mod cap`` of the weight ring buffer just written.

Each is kept over the whole run (``*_sup``) and over the tail window (``*_tail_sup``). The
same pass reports the metrics, so a caller can check it reproduced the runs it was asked
about (``e_tail_max`` equal to the stored one).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array

from ..core import RunConfig, SimState, StepData
from ..metrics import component_norm
from ..params import Params

#: Names of the suprema returned (each ``(M,)`` per run).
SUP_NAMES = ("filter_err_sup", "filter_err_tail_sup", "w_norm_sup", "w_norm_tail_sup")


def _current_weights(ctrl: Any, k: Array) -> Array:
    buf = ctrl.weights  # (cap, M, s, 3, *b)
    if buf.shape[0] == 1:
        return buf[0]
    return jax.lax.dynamic_index_in_dim(buf, k % buf.shape[0], keepdims=False)


@dataclasses.dataclass(frozen=True)
class Suprema:
    """Reducer of the suprema of :data:`SUP_NAMES` (module docstring)."""

    def init(self, cfg: RunConfig, params: Params, state: SimState) -> tuple[Array, ...]:
        zeros = jnp.zeros(state.eta.shape[:1] + state.eta.shape[2:], state.eta.dtype)  # (M, *b)
        return (zeros,) * len(SUP_NAMES)

    def update(self, cfg: RunConfig, params: Params, acc: tuple[Array, ...], data: StepData) -> tuple[Array, ...]:
        fe, fe_tail, wn, wn_tail = acc
        filt = params.gains.gamma_filter * component_norm(data.new.ctrl.nu_d - data.prev.ctrl.nu_d) * (1.0 / cfg.dt)
        w = _current_weights(data.new.ctrl, data.k)
        wnorm = jnp.sqrt(jnp.sum(w * w, axis=(1, 2)))
        tail = data.k >= cfg.windows.tail_start
        return (
            jnp.maximum(fe, filt),
            jnp.where(tail, jnp.maximum(fe_tail, filt), fe_tail),
            jnp.maximum(wn, wnorm),
            jnp.where(tail, jnp.maximum(wn_tail, wnorm), wn_tail),
        )

    def finalize(self, cfg: RunConfig, params: Params, acc: tuple[Array, ...], dead: Array | None) -> dict[str, Array]:
        return dict(zip(SUP_NAMES, acc))
