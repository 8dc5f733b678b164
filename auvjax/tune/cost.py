"""The smooth containment cost that gain tuning minimises.

Per run, three running sums are folded in at every step ``t_k`` (values at ``t_k``, as the
engine's metrics, docs/model.md §11) and turned into three *parts*:

- ``tail_rms``: ``sqrt( (1 / (n_tail M)) sum_{k in tail} sum_i ||e_i(t_k)||^2 )``, the RMS
  of the containment error (7) over the tail window ``[T - T_tail, T]`` [m];
- ``energy``: ``int_0^T ||tau(t)||^2 dt`` (``dt sum_k``), the engine's ``tau_energy`` [N^2 s];
- ``transient``: ``( int_0^T (1/M) sum_i ||e_i(t)||^p dt )^(1/p)``, the L^p norm in time of
  the error, a smooth penalty of large or slow transients (``p >= 2``; large ``p``
  approaches the peak error) [m s^(1/p)].

The cost of a run is ``J = sum_j coef_j part_j`` with ``coef_j = weight_j / scale_j`` (see
:func:`coefficients`), so with the scales set to the parts of the initial gains the initial
cost is ``sum_j weight_j``. Every one of these is smooth in the gains, unlike the engine's
max-type metrics (``e_tail_max``), whose gradients are those of a single sample.

A batch cost is the mean over runs that did not diverge (:func:`masked_mean`): diverged
runs are masked so that they add neither value nor NaN gradient.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from ..layout import reduce_leading
from ..metrics import component_sq

#: Names of the cost parts, in the order of :class:`Parts` and of the coefficients.
PART_NAMES = ("tail_rms", "energy", "transient")


@dataclasses.dataclass(frozen=True)
class CostSpec:
    """Static structure of the cost (hashable; the weights and scales are traced).

    Attributes:
      tail_window: tail length ``T_tail`` in seconds for ``tail_rms``.
      transient_power: the exponent ``p >= 2`` of the ``transient`` part.
    """

    tail_window: float = 20.0
    transient_power: float = 2.0

    def __post_init__(self) -> None:
        if not self.tail_window > 0:
            raise ValueError(f"tail_window must be > 0, got {self.tail_window}")
        if not self.transient_power >= 2:
            raise ValueError(f"transient_power must be >= 2 (smooth at e = 0), got {self.transient_power}")

    def tail_start(self, n_steps: int, dt: float) -> int:
        """First step of the tail window (the engine's rule, :attr:`RunConfig.windows`)."""
        return max(0, math.ceil((n_steps * dt - self.tail_window) / dt - 1e-9))


class Sums(NamedTuple):
    """Running sums of one run (scalars)."""

    tail_sq: Array
    energy: Array
    transient: Array


class Parts(NamedTuple):
    """The cost parts of one run (or ``(B,)`` arrays for a batch), see the module docstring."""

    tail_rms: Array
    energy: Array
    transient: Array


def init_sums(dtype, batch_shape: tuple[int, ...] = ()) -> Sums:
    z = jnp.zeros(batch_shape, dtype)
    return Sums(z, z, z)


def update_sums(spec: CostSpec, sums: Sums, e: Array, tau: Array, in_tail: Array, dt: float) -> Sums:
    """Fold in step ``k``: ``e`` and ``tau`` are ``(M, 3)`` at ``t_k`` (trailing batch axes
    allowed, :mod:`auvjax.layout`), ``in_tail`` is ``k >= tail_start``."""
    m = e.shape[0]
    e_sq = component_sq(e)  # ||e_i||^2, (M, *b)
    e_pow = e_sq ** (0.5 * spec.transient_power)  # ||e_i||^p, smooth for p >= 2
    return Sums(
        tail_sq=sums.tail_sq + jnp.where(in_tail, reduce_leading(e_sq, 1), 0.0),
        energy=sums.energy + dt * reduce_leading(tau * tau, 2),
        transient=sums.transient + dt * (reduce_leading(e_pow, 1) / m),
    )


def finalize(spec: CostSpec, sums: Sums, n_tail: int, n_followers: int) -> Parts:
    """Turn the running sums into :class:`Parts`."""
    return Parts(
        tail_rms=jnp.sqrt(sums.tail_sq / max(n_tail * n_followers, 1)),
        energy=sums.energy,
        transient=sums.transient ** (1.0 / spec.transient_power),
    )


def coefficients(weights: tuple[float, float, float], scales: tuple[float, float, float]) -> Array:
    """``coef_j = weight_j / scale_j`` for the parts of :data:`PART_NAMES`."""
    return jnp.asarray([w / s for w, s in zip(weights, scales, strict=True)])


def run_cost(parts: Parts, coef: Array) -> Array:
    """``J = sum_j coef_j part_j`` per run."""
    return sum(c * p for c, p in zip(coef.astype(parts.energy.dtype), parts))


def reduce_costs(values: Array, dead: Array, objective: tuple = ("mean",)) -> tuple[Array, Array]:
    """The batch objective of the per-run costs ``values`` ``(B,)``; ``(value, ok)``.

    ``objective`` (static): ``("mean",)`` is :func:`masked_mean`; ``("cvar", alpha)`` the mean
    of the ``ceil(alpha B)`` largest costs (CVaR at level ``alpha``; fewer when runs are masked);
    ``("worst", C)`` the mean over consecutive groups of ``C`` runs (a seed's perturbation
    set) of each group's largest cost. Masked runs (diverged, or a non-finite cost) take no
    part and get a zero cotangent; a group with no run left is dropped.
    """
    kind = objective[0]
    if kind == "mean":
        return masked_mean(values, dead)
    ok = ~dead & jnp.isfinite(values)
    low = jnp.asarray(-jnp.inf, values.dtype)
    masked = jnp.where(ok, values, low)
    if kind == "cvar":
        k = max(1, math.ceil(float(objective[1]) * values.shape[0] - 1e-9))
        top = jax.lax.top_k(masked, k)[0]
    elif kind == "worst":
        top = jnp.max(masked.reshape(-1, int(objective[1])), axis=1)
    else:
        raise ValueError(f"unknown objective {objective!r}")
    keep = jnp.isfinite(top)
    n = jnp.maximum(jnp.sum(keep), 1).astype(values.dtype)
    return jnp.sum(jnp.where(keep, top, 0.0)) / n, ok


def masked_mean(values: Array, dead: Array) -> tuple[Array, Array]:
    """Mean of ``values`` ``(B,)`` over runs that are alive with a finite value; ``(mean, ok)``.

    The masked entries get a zero cotangent; that this zero never meets a NaN inside the
    run is the job of the first ``where`` of the pair, in the rollout
    (:func:`auvjax.tune.diffrollout.run_sums`), which holds a diverged run's state and
    sanitises its samples. With no run left the mean is 0 (and its gradient 0).
    """
    ok = ~dead & jnp.isfinite(values)
    n_ok = jnp.maximum(jnp.sum(ok), 1).astype(values.dtype)
    return jnp.sum(jnp.where(ok, values, 0.0)) / n_ok, ok
