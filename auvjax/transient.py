"""Time-resolved transient metrics, as a reducer of the engine's loop (what a transient
comparison of the laws rests on).

``nn_err_transient_max`` (docs/model.md §11) is one maximum over ``[0, 5 s]``: for NDSC it is set by
the update at ``t = 0``. :class:`TransientWindows` reports, for three signals of step ``k``
(at ``t_k``),

- ``nn_err``: ``‖f̂_i − f_i‖`` (the NN error of docs/model.md §11),
- ``tau``: ``‖τ_i‖`` (the applied control),
- ``e``: ``‖e_i‖`` (the containment error),

the L2 norm over the transient window, ``sqrt(Σ_k Σ_i ‖q_i(t_k)‖² dt)`` over ``0 <= t_k <=
end`` (``{q}_l2_transient``), and for every ``δ`` of ``deltas`` the same L2 norm and the
maximum ``max_k max_i ‖q_i(t_k)‖`` over ``δ <= t_k <= end`` (``{q}_l2_after_{δ}ms``,
``{q}_max_after_{δ}ms``). A window holds the samples ``k`` with ``ceil(δ/dt) <= k <=
floor(end/dt)``, as docs/model.md §11's transient window does (``end = 5 s``). The edges are static
(set per reducer; :func:`from_scenario` reads them from the scenario's ``time`` section:
``time.transient_end`` and ``time.transient_deltas``, in seconds). A scenario that names
either key gets these metrics in every run (``simulate``, sweeps and their store, studies):
``--set time.transient_deltas=[0.01,0.05,0.1]``.

Usage::

    simulate_batch(scenario, fields, reducers=(TransientWindows(),))   # beside the docs/model.md §11 metrics

and :func:`crossover_time`, the time after which one series stays below another (a study
output: when one law's NN error drops below the other's for good).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import jax.numpy as jnp
import numpy as np
from jax import Array

from .core import RunConfig, SimState, StepData
from .layout import reduce_leading
from .metrics import component_sq
from .params import Params

#: The signals of the window metrics: name -> the per-follower squared norm of the sample.
SIGNALS = ("nn_err", "tau", "e")
#: Default window edges in seconds (δ = 10, 50, 100 ms; docs/model.md §11's 5 s window).
DELTAS = (0.01, 0.05, 0.1)
END = 5.0


def _ms(delta: float) -> str:
    return f"{delta * 1e3:g}ms"


def metric_names(deltas: tuple[float, ...] = DELTAS) -> tuple[str, ...]:
    """The names :class:`TransientWindows` reports, in order."""
    out = []
    for q in SIGNALS:
        out.append(f"{q}_l2_transient")
        for d in deltas:
            out += [f"{q}_l2_after_{_ms(d)}", f"{q}_max_after_{_ms(d)}"]
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class TransientWindows:
    """Reducer of the window metrics (module docstring). ``deltas`` and ``end`` in seconds."""

    deltas: tuple[float, ...] = DELTAS
    end: float = END

    def __post_init__(self) -> None:
        if not self.end > 0 or any(not 0 <= d < self.end for d in self.deltas):
            raise ValueError(f"window edges need 0 <= delta < end (got deltas {self.deltas}, end {self.end})")

    def _edges(self, dt: float) -> tuple[int, tuple[int, ...]]:
        last = math.floor(self.end / dt + 1e-9)
        return last, tuple(math.ceil(d / dt - 1e-9) for d in self.deltas)

    def init(self, cfg: RunConfig, params: Params, state: SimState) -> dict[str, Array]:
        zeros = jnp.zeros(state.eta.shape[2:], state.eta.dtype)
        acc = {}
        for q in SIGNALS:
            acc[f"{q}_sq"] = zeros
            for j in range(len(self.deltas)):
                acc[f"{q}_sq_{j}"] = zeros
                acc[f"{q}_max_{j}"] = zeros
        return acc

    def update(self, cfg: RunConfig, params: Params, acc: dict[str, Array], data: StepData) -> dict[str, Array]:
        s, k = data.sample, data.k
        if s.f_hat is None:
            raise ValueError(
                f"the transient profile needs an estimate of f: law {cfg.law.name!r} has none (NN_OUTPUTS)"
            )
        last, starts = self._edges(cfg.dt)
        squares = {"nn_err": component_sq(s.f_hat - s.f), "tau": component_sq(s.tau), "e": component_sq(s.e)}
        inside = k <= last
        out = {}
        for q, sq in squares.items():  # sq: (M, *b)
            total = reduce_leading(sq, 1)
            peak = jnp.sqrt(reduce_leading(sq, 1, "max"))
            out[f"{q}_sq"] = jnp.where(inside, acc[f"{q}_sq"] + cfg.dt * total, acc[f"{q}_sq"])
            for j, start in enumerate(starts):
                here = inside & (k >= start)
                out[f"{q}_sq_{j}"] = jnp.where(here, acc[f"{q}_sq_{j}"] + cfg.dt * total, acc[f"{q}_sq_{j}"])
                out[f"{q}_max_{j}"] = jnp.where(here, jnp.maximum(acc[f"{q}_max_{j}"], peak), acc[f"{q}_max_{j}"])
        return out

    def finalize(self, cfg: RunConfig, params: Params, acc: dict[str, Array], dead: Array | None) -> dict[str, Array]:
        out = {}
        for q in SIGNALS:
            out[f"{q}_l2_transient"] = jnp.sqrt(acc[f"{q}_sq"])
            for j, d in enumerate(self.deltas):
                out[f"{q}_l2_after_{_ms(d)}"] = jnp.sqrt(acc[f"{q}_sq_{j}"])
                out[f"{q}_max_after_{_ms(d)}"] = acc[f"{q}_max_{j}"]
        if dead is not None:
            out = {k: jnp.where(dead, jnp.nan, v) for k, v in out.items()}
        return out


def uses_windows(scenario: Mapping[str, Any]) -> bool:
    """Whether the scenario asks for the window metrics (its ``time`` section names an edge);
    :func:`auvjax.simulation.simulate_batch` then adds :func:`from_scenario`'s reducer."""
    time = scenario.get("time", {})
    return "transient_deltas" in time or "transient_end" in time


def from_scenario(scenario: Mapping[str, Any]) -> TransientWindows:
    """The reducer with the window edges of the scenario's ``time`` section (defaults otherwise)."""
    time = scenario.get("time", {})
    deltas = tuple(float(d) for d in time.get("transient_deltas", DELTAS))
    return TransientWindows(deltas=deltas, end=float(time.get("transient_end", END)))


def crossover_time(t: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The time from which ``a`` stays below ``b``: the first ``t[k]`` with ``a[j] < b[j]`` for every
    ``j >= k`` (``t[0]`` when ``a`` is always below, NaN when ``a`` is not below at the last sample).

    ``a``, ``b``: ``(..., K)`` series on the times ``t`` ``(K,)``; NaN in either counts as not below.
    """
    t = np.asarray(t, float)
    below = np.asarray(a, float) < np.asarray(b, float)  # NaN compares False
    # stays[k]: below at every j >= k (a reversed cumulative AND)
    stays = np.flip(np.logical_and.accumulate(np.flip(below, -1), axis=-1), -1)
    first = np.argmax(stays, axis=-1)
    return np.where(stays[..., -1], t[first], np.nan)
