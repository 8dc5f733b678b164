"""The differentiable rollout: the engine's one loop with the cost's sums as a reducer.

The cost's running sums (:mod:`auvjax.tune.cost`) are a reducer (:class:`CostSums`) of
:func:`auvjax.core.rollout`, run with ``hold=True`` and nested checkpointing, on the
batch-minor engine (:func:`auvjax.engine.run_batch`) for a batch::

    run_sums(cfg, spec, params, key, chunk) -> RunOut(sums, parts, dead, metrics)        # one run
    batch_sums(cfg, spec, params, in_axes, keys, chunk) -> RunOut (leading batch axis)   # a batch

Time is one ``lax.scan`` (``chunk=None``: reverse mode stores every step's residuals,
memory linear in ``T``) or two nested scans: an outer scan over ``T // chunk`` chunks, each
an inner scan of ``chunk`` steps wrapped in ``jax.checkpoint``. Reverse mode then stores
only the carry at each chunk boundary and recomputes one chunk at a time, so memory is
``O(T / chunk + chunk)``, least at ``chunk ~ sqrt(T)`` (:func:`default_chunk`), for about
one extra forward pass of compute. On CPU chunks of at least
:data:`auvjax.core.REMAT_WIDTH` runs, the recomputed chunk stores only each step's carry (and the run's ``dead`` flag),
and each step is recomputed once more in the backward pass (faster there than storing and
reloading the step's intermediates).

Divergence (the engine's flag of docs/model.md §11, or a non-finite state) is handled with the
double-``where`` pattern: from the step where a run diverges its state is held at the last
good value (the loop's ``hold``) and its samples are replaced by zeros *before* they enter
the sums (:meth:`CostSums.update`), so the run's cotangents stay finite;
:func:`auvjax.tune.cost.masked_mean` then drops it from the batch mean. The engine's
metrics ride along under ``stop_gradient`` (they are not smooth and not differentiated); a
diverged run reports NaN metrics, like the engine.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from ..core import MetricsReducer, RunConfig, SimState, StepData, rollout
from ..engine import run_batch
from ..params import Params
from .cost import PART_NAMES, CostSpec, Parts, Sums, finalize, init_sums, update_sums

_SUMS = tuple(f"cost_{name}" for name in Sums._fields)


class RunOut(NamedTuple):
    """Result of differentiable runs (per run, or with a leading batch axis).

    Attributes:
      sums: the running sums at ``T``; parts: :class:`~auvjax.tune.cost.Parts`.
      dead: bool, the run diverged (its sums stop at the step before).
      metrics: the engine's metrics (docs/model.md §11), NaN where ``dead``.
    """

    sums: Sums
    parts: Parts
    dead: Array
    metrics: dict[str, Array]


def default_chunk(n_steps: int) -> int:
    """Chunk length of the checkpointed scan: ``round(sqrt(T))`` steps (at least 1)."""
    return max(1, round(math.sqrt(n_steps)))


@dataclasses.dataclass(frozen=True)
class CostSums:
    """The cost's running sums as a reducer of the engine's loop (reports ``cost_*``)."""

    spec: CostSpec

    def init(self, cfg: RunConfig, params: Params, state: SimState) -> Sums:
        return init_sums(state.eta.dtype, state.eta.shape[2:])

    def update(self, cfg: RunConfig, params: Params, acc: Sums, data: StepData) -> Sums:
        e, tau = data.record["e"], data.record["tau"]
        if data.dead is not None:  # double where, part 2: zero a stopped run's samples before the sums
            dead = data.dead[None, None]
            e, tau = jnp.where(dead, 0.0, e), jnp.where(dead, 0.0, tau)
        in_tail = data.k >= self.spec.tail_start(cfg.n_steps, cfg.dt)
        return update_sums(self.spec, acc, e, tau, in_tail, cfg.dt)

    def finalize(self, cfg: RunConfig, params: Params, acc: Sums, dead: Array | None) -> dict[str, Array]:
        return dict(zip(_SUMS, acc))


def _reducers(spec: CostSpec) -> tuple:
    return (MetricsReducer(stop_gradient=True), CostSums(spec))


def _run_out(cfg: RunConfig, spec: CostSpec, outputs: dict[str, Array], m: int) -> RunOut:
    sums = Sums(*(outputs.pop(name) for name in _SUMS))
    n_tail = cfg.n_steps - spec.tail_start(cfg.n_steps, cfg.dt)
    return RunOut(sums, finalize(spec, sums, n_tail, m), outputs["diverged"], outputs)


def run_sums(cfg: RunConfig, spec: CostSpec, params: Params, key: Array, chunk: int | None = None) -> RunOut:
    """One run of ``cfg.n_steps`` steps with the cost's sums; ``chunk=None`` is the plain scan.

    With ``chunk`` set, the scan is nested: ``n_steps // chunk`` checkpointed chunks of
    ``chunk`` steps, then one checkpointed chunk of the remainder.
    """
    outputs, _ = rollout(cfg, params, key, _reducers(spec), hold=True, checkpoint=chunk)
    return _run_out(cfg, spec, outputs, params.eta_init.shape[0])


def batch_sums(
    cfg: RunConfig, spec: CostSpec, params: Params, in_axes: Params, keys: Array, chunk: int | None = None
) -> RunOut:
    """:func:`run_sums` of a batch on the batch-minor engine (``in_axes`` as for ``run_batch``)."""
    outputs, _ = run_batch(cfg, params, in_axes, keys, reducers=_reducers(spec), hold=True, checkpoint=chunk)
    return _run_out(cfg, spec, outputs, params.eta_init.shape[0])


__all__ = ["PART_NAMES", "CostSums", "RunOut", "batch_sums", "default_chunk", "run_sums"]
