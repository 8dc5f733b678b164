"""Neural DSC baseline, NDSC (Remark 3, docs/model.md §8).

Identical to :class:`~auvjax.laws.pndsc.PNDSC` except that the update law is driven by the
surface error: ``W(t) = kappa W(t - t_d) - Gamma phi z_2^T`` (sign from
``M z_2' = -k2 z_2 + W_tilde^T phi``). The predictor still runs, unused by the control.
"""

from __future__ import annotations

import dataclasses

from jax import Array

from .pndsc import PNDSC


@dataclasses.dataclass(frozen=True)
class NDSC(PNDSC):
    name = "ndsc"

    def learning_signal(self, z2: Array, nu_tilde: Array) -> Array:
        """The error driving the update: ``-z_2``."""
        return -z2
