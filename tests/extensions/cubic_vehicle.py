"""A second vehicle, defined outside auvjax: other coefficients and a cubic damping law.

``f = C(nu) nu + (d_lin + d_cub nu^2) nu - tau_w`` (per axis), with the Coriolis term of
Table 1 and no restoring force; ``mass`` is known to the controller as for every vehicle.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from auvjax.registry import register_vehicle
from auvjax.vehicle import coriolis_times_nu


class CubicDamping(NamedTuple):
    mass: Array
    damping_linear: Array
    damping_cubic: Array

    # Class attributes, not fields (no annotation: NamedTuple makes annotated names fields).
    SCENARIO_KEYS = MappingProxyType({"mass": "m"})  # model.<key> of each field (default: the field name)
    DEFAULTS = MappingProxyType({"damping_cubic": 40.0})

    @classmethod
    def from_scenario(cls, data: Any, m: int, dtype: Any) -> CubicDamping:
        model = data["model"]
        per3 = lambda x: jnp.asarray(np.broadcast_to(np.asarray(x, float), (m, 3)), dtype)
        return cls(per3(model["m"]), per3(model["damping_linear"]), per3(model.get("damping_cubic", 40.0)))

    def lumped(self, nu: Array, tau_w: Array, axis: int = -1) -> Array:
        return coriolis_times_nu(self, nu, axis) + (self.damping_linear + self.damping_cubic * nu * nu) * nu - tau_w


def register() -> None:
    register_vehicle("cubic", CubicDamping)
