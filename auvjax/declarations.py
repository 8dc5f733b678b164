"""What a component declares about itself: its gains (:class:`ParamField`) and what it reports
(:class:`Diagnostic`, folded by one of the :data:`REDUCTIONS`).

A leaf module: it imports nothing of the package, so a law, a vehicle, a channel or an
actuator can declare its fields without importing the registry (which the built-in table,
:mod:`auvjax.builtins`, fills). ``auvjax.registry`` re-exports these names.
"""

from __future__ import annotations

import dataclasses
from typing import Any


@dataclasses.dataclass(frozen=True)
class ParamField:
    """A gain a component declares.

    Attributes:
      name: the short name (batch field, sweep axis, tuned gain), e.g. ``"kp"``.
      key: dotted scenario key, e.g. ``"gains.kp"``.
      default: its value when the scenario does not set it.
      shape: ``"per3"`` (``(M, 3)``: scalar, 3-vector or per follower), ``"per1"`` (``(M,)``).
      positive: values must be > 0 (checked by :func:`auvjax.scenario.validate` and sweeps).
      units, long_name: CF metadata of the sweep coordinate.
    """

    name: str
    key: str
    default: Any
    shape: str = "per3"
    positive: bool = True
    units: str = "1"
    long_name: str = ""

    def __post_init__(self) -> None:
        if self.shape not in ("per3", "per1"):
            raise ValueError(f"ParamField {self.name}: shape must be 'per3' or 'per1', got {self.shape!r}")


#: How a :class:`Diagnostic` is folded over the steps of a run.
REDUCTIONS = ("max", "min", "tail_max", "integral", "sum", "rate", "mean", "ratio", "max_per_axis")


@dataclasses.dataclass(frozen=True)
class Diagnostic:
    """A per-step value a law reports (``(M, *b)`` per follower, or ``(*b)``), folded into a metric.

    Attributes:
      name: the metric's name.
      reduce: ``"max"`` or ``"min"`` (over the run and the per-run axes), ``"tail_max"`` (over
        the tail window), ``"integral"`` (``sum_k dt * sum_i value``), ``"sum"`` (``sum_k sum_i
        value``), ``"rate"`` (``sum_k sum_i value / T``), ``"mean"`` (``sum_k sum_i value / N``),
        ``"ratio"`` (the value is a pair ``(num, den)``: ``sum_k num / sum_k den``, NaN when the
        denominator stays 0), or ``"max_per_axis"`` (an ``(M, 3)`` value: the max over the
        run and the followers of each axis, a 3-vector).
      units, long_name: CF metadata in the result store.
    """

    name: str
    reduce: str = "max"
    units: str = "1"
    long_name: str = ""

    def __post_init__(self) -> None:
        if self.reduce not in REDUCTIONS:
            raise ValueError(f"Diagnostic {self.name}: reduce must be one of {REDUCTIONS}, got {self.reduce!r}")
