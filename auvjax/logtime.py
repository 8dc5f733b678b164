"""Records on a log-spaced time grid, as a reducer of the engine's loop.

A plot on a log time axis from ``dt`` to the end of a run needs samples that are dense
early and sparse late: the NN error of NDSC changes by orders of magnitude within the first
milliseconds and hardly at all over the last tens of seconds. Saving every step of a 100 s
run at ``dt = 1 ms`` for many seeds costs ``10^5`` records per run; the strided records of
:class:`~auvjax.core.RunConfig` (``save_every``) are too sparse early. :func:`log_schedule`
gives the steps to keep (every step up to ``dense`` seconds, then ``per_decade`` steps per
decade of time up to the last step), and :class:`LogRecords` keeps the chosen signals at
those steps only, beside the metrics in the same loop::

    steps = log_schedule(cfg.n_steps, cfg.dt)
    res = simulate_batch(scenario, seeds=seeds, reducers=(LogRecords(steps),))
    res.metrics["logrec_nn_err"]       # (B, K): max_i ‖f̂_i − f_i‖ at t = steps * dt

Signals (values at ``t_k``, as the step's :class:`~auvjax.metrics.Sample` holds them):

- ``nn_err``: ``max_i ‖f̂_i − f_i‖`` (the NN error of docs/model.md §11, worst follower),
- ``tau``: ``max_i ‖τ_i‖``; ``e``: ``max_i ‖e_i‖``,
- ``f``, ``f_hat``: ``f`` (13) and ``Ŵᵀφ`` of one follower (``follower``), ``(K, 3)`` per run.

Outputs are named ``logrec_{signal}``; a step not reached (a run stopped by ``hold``) stays NaN.
Nothing else in the run changes: the reducer only reads the samples.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .core import RunConfig, SimState, StepData
from .layout import reduce_leading
from .metrics import Sample, component_sq
from .params import Params

#: Every step is kept up to this time (seconds).
DENSE = 0.01
#: Steps per decade of time after the dense start.
PER_DECADE = 40
#: The signals :class:`LogRecords` can keep.
SIGNALS = ("nn_err", "tau", "e", "f", "f_hat")
PREFIX = "logrec_"


def log_schedule(n_steps: int, dt: float, dense: float = DENSE, per_decade: int = PER_DECADE) -> np.ndarray:
    """Sorted unique step indices in ``[0, n_steps)``: every step ``k <= ceil(dense / dt)``, then
    ``round`` of a geometric progression with ``per_decade`` points per decade up to ``n_steps - 1``
    (the last step is always kept; consecutive kept steps differ by one step or by a ratio of at
    most ``10 ** (1 / per_decade)`` up to rounding)."""
    if n_steps < 1 or not dt > 0 or not dense >= 0 or per_decade < 1:
        raise ValueError(
            f"log_schedule needs n_steps >= 1, dt > 0, dense >= 0, per_decade >= 1 "
            f"(got {n_steps}, {dt}, {dense}, {per_decade})"
        )
    last = n_steps - 1
    start = min(last, max(1, math.ceil(dense / dt - 1e-9)))
    steps = np.arange(start + 1)
    if last > start:
        count = math.ceil(per_decade * math.log10(last / start)) + 1
        steps = np.concatenate([steps, np.round(np.geomspace(start, last, count)).astype(np.int64)])
    return np.unique(steps.astype(np.int64))


def _value(signal: str, s: Sample, follower: int) -> Array:
    if s.f_hat is None and signal in ("nn_err", "f_hat"):
        raise ValueError(f"the signal {signal!r} needs an estimate of f: the law has none (NN_OUTPUTS)")
    if signal in ("nn_err", "tau", "e"):
        x = {"nn_err": s.f_hat - s.f if signal == "nn_err" else None, "tau": s.tau, "e": s.e}[signal]
        return jnp.sqrt(reduce_leading(component_sq(x), 1, "max"))  # (*b)
    return (s.f if signal == "f" else s.f_hat)[follower]  # (3, *b)


@dataclasses.dataclass(frozen=True)
class LogRecords:
    """Reducer keeping ``signals`` at the steps ``steps`` (module docstring).

    Attributes:
      steps: sorted unique step indices (e.g. :func:`log_schedule`), as a tuple (static).
      signals: names from :data:`SIGNALS`.
      follower: the follower of ``f`` and ``f_hat`` (0-based).
    """

    steps: tuple[int, ...]
    signals: tuple[str, ...] = ("nn_err",)
    follower: int = 0

    def __post_init__(self) -> None:
        steps = np.asarray(self.steps)
        if steps.ndim != 1 or steps.size == 0 or np.any(np.diff(steps) <= 0) or steps[0] < 0:
            raise ValueError("LogRecords.steps must be a non-empty increasing sequence of step indices >= 0")
        unknown = sorted(set(self.signals) - set(SIGNALS))
        if unknown or not self.signals:
            raise ValueError(f"LogRecords.signals must be names from {SIGNALS} (got {list(self.signals)})")
        object.__setattr__(self, "steps", tuple(int(k) for k in steps))

    def init(self, cfg: RunConfig, params: Params, state: SimState) -> dict[str, Array]:
        if self.steps[-1] >= cfg.n_steps:
            raise ValueError(f"LogRecords: step {self.steps[-1]} is beyond the run's {cfg.n_steps} steps")
        if not 0 <= self.follower < state.eta.shape[0]:
            raise ValueError(f"LogRecords: follower {self.follower} out of range (0..{state.eta.shape[0] - 1})")
        batch, n = state.eta.shape[2:], len(self.steps)
        return {
            q: jnp.full((n,) + ((3,) if q in ("f", "f_hat") else ()) + batch, jnp.nan, state.eta.dtype)
            for q in self.signals
        }

    def update(self, cfg: RunConfig, params: Params, acc: dict[str, Array], data: StepData) -> dict[str, Array]:
        steps = jnp.asarray(self.steps, jnp.int32)
        pos = jnp.minimum(jnp.searchsorted(steps, data.k), len(self.steps) - 1)
        hit = steps[pos] == data.k
        out = {}
        for q, old in acc.items():
            here = jax.lax.dynamic_index_in_dim(old, pos, 0, keepdims=False)
            new = jnp.where(hit, _value(q, data.sample, self.follower).astype(old.dtype), here)
            out[q] = jax.lax.dynamic_update_index_in_dim(old, new, pos, 0)
        return out

    def finalize(self, cfg: RunConfig, params: Params, acc: dict[str, Array], dead: Array | None) -> dict[str, Array]:
        return {PREFIX + q: v for q, v in acc.items()}


def times(steps: np.ndarray | tuple[int, ...], dt: float, dtype=np.float32) -> np.ndarray:
    """The times ``t_k = k dt`` of ``steps``, computed as the step computes them (in ``dtype``)."""
    return np.asarray(steps).astype(dtype) * np.asarray(dt, dtype)
