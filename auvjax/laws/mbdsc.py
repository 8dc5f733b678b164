"""Model-based DSC, MBDSC: the network replaced by the follower's own model (docs/model.md §17).

:class:`~auvjax.laws.dsc.DSC` with ``f_hat_i = (1 + eps_i) (C_i(nu_i) nu_i + D_i(nu_i) nu_i + g_i)``:
the plant's coefficients of that follower (heterogeneous fleets included), never the
disturbance ``tau_wi``. ``eps`` is ``gains.model_error`` (a relative model error, default 0,
per follower or one value; a sweep axis). No weights, no predictor; the NN-error metrics
measure ``||f_hat_i - f_i||`` (the disturbance, when ``eps = 0``).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from jax import Array

from ..declarations import ParamField
from ..params import Params
from ..vehicle import lumped_dynamics
from .dsc import DSC


@dataclasses.dataclass(frozen=True)
class MBDSC(DSC):
    """DSC with the follower's own model as the estimate of ``f`` (docs/model.md §17)."""

    name = "mbdsc"
    PARAMS = (
        ParamField(
            "model_error",
            "gains.model_error",
            default=0.0,
            shape="per1",
            positive=False,
            long_name="relative model error of MBDSC's f_hat",
        ),
    )

    def estimate(self, params: Params, eta: Array, nu: Array) -> Array:
        """``(1 + eps) f(nu)`` without the disturbance."""
        eps = params.gains.extra["model_error"]
        return (1.0 + eps[:, None]) * lumped_dynamics(params.model, nu, jnp.zeros_like(nu), axis=1)
