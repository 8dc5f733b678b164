"""The registries of components: the single lists of names that the CLI, the sweep and tune
files and the scenario read.

Contract::

    register_law(name, law_class, feedback="state")     # a law: make_law(name, feedback) builds it
    register_vehicle(name, vehicle)                      # a plant: scenario key "vehicle" = name
    register_actuator(name, actuator_class)              # thrusters: make_config(actuator=name)
    register_channel(name, channel_class)                # communication: make_config(channel=name)
    law_class(name, feedback) -> type; vehicle(name) -> Vehicle
    law_names() / feedbacks(name) / vehicle_names() / combinations() -> list
    param_fields() -> {name: ParamField}                 # the extra gains the registered laws declare
    registered(...)                                      # context manager: register, then restore

A component declares what it adds, so that one new law is one new file plus one
``register_law`` line:

* a law class may set ``PARAMS``: a tuple of :class:`ParamField` (its own gains, read from the
  scenario at ``key`` with a ``default``, batched and swept by ``name``: they live in
  ``Params.extra``), and ``DIAGNOSTICS``: a tuple of :class:`Diagnostic` (what its step reports
  in ``LawOutput.diagnostics``, folded into metrics by the rollout);
* a vehicle (:mod:`auvjax.vehicle`) builds its own coefficients from the scenario's ``model``
  table and integrates its own dynamics.

Importing this module imports no JAX (the built-in components are imported, and registered,
on the first look-up), and nothing here initialises a JAX backend, so the CLI can list names
before ``--devices`` is applied.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator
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


_LAWS: dict[str, dict[str, type]] = {}
_VEHICLES: dict[str, Any] = {}
#: Components chosen by name in the run's static structure: kind -> {name: class}.
_COMPONENTS: dict[str, dict[str, type]] = {"actuator": {}, "channel": {}}


def register_law(name: str, law_class: type, feedback: str = "state") -> None:
    """Make ``make_law(name, feedback)`` build ``law_class`` (replaces an earlier registration)."""
    _LAWS.setdefault(name, {})[feedback] = law_class


def register_vehicle(name: str, vehicle: Any) -> None:
    """Make the scenario key ``"vehicle": name`` select ``vehicle`` (a :class:`~auvjax.vehicle.Vehicle`)."""
    _VEHICLES[name] = vehicle


def register_component(kind: str, name: str, cls: type) -> None:
    """Make ``component(kind, name)`` build ``cls`` (kinds: ``"actuator"``, ``"channel"``)."""
    _COMPONENTS[kind][name] = cls


def register_actuator(name: str, actuator_class: type) -> None:
    """Make ``make_config(..., actuator=name)`` build ``actuator_class`` (:mod:`auvjax.actuator`)."""
    register_component("actuator", name, actuator_class)


def register_channel(name: str, channel_class: type) -> None:
    """Make ``make_config(..., channel=name)`` build ``channel_class`` (:mod:`auvjax.channel`)."""
    register_component("channel", name, channel_class)


def _builtins() -> None:
    from . import actuator as _actuator  # noqa: F401 - registers the ideal actuator
    from . import channel as _channel  # noqa: F401 - registers the perfect channel
    from . import laws as _laws  # noqa: F401 - registers the built-in laws
    from . import vehicle as _vehicle  # noqa: F401 - registers the built-in vehicle


def component_names(kind: str) -> list[str]:
    _builtins()
    return list(_COMPONENTS[kind])


def component(kind: str, name: str, **options: Any) -> Any:
    """The registered ``kind`` component ``name`` (an actuator, a channel) with its static ``options``."""
    _builtins()
    if name not in _COMPONENTS[kind]:
        raise ValueError(f"unknown {kind} {name!r}: choose one of {component_names(kind)}")
    return _COMPONENTS[kind][name](**options)


def law_names() -> list[str]:
    _builtins()
    return list(_LAWS)


def feedbacks(name: str) -> list[str]:
    _builtins()
    return list(_LAWS.get(name, {}))


def combinations() -> list[tuple[str, str]]:
    """Every registered ``(law, feedback)``."""
    _builtins()
    return [(law, fb) for law, table in _LAWS.items() for fb in table]


def law_class(name: str, feedback: str = "state") -> type:
    _builtins()
    if name not in _LAWS:
        raise ValueError(f"unknown law {name!r}: choose one of {law_names()}")
    table = _LAWS[name]
    if feedback not in table:
        known = sorted({fb for _, fb in combinations()})
        if feedback not in known:
            raise ValueError(f"unknown feedback {feedback!r}: choose one of {known}")
        having = [law for law, fb in combinations() if fb == feedback]
        raise ValueError(f"{feedback} feedback exists for law {' or '.join(map(repr, having))} only (got {name!r})")
    return table[feedback]


def vehicle_names() -> list[str]:
    _builtins()
    return list(_VEHICLES)


def vehicle(name: str) -> Any:
    _builtins()
    if name not in _VEHICLES:
        raise ValueError(f"unknown vehicle {name!r}: choose one of {vehicle_names()}")
    return _VEHICLES[name]


def param_fields() -> dict[str, ParamField]:
    """The gains declared by the registered laws (``PARAMS``), by name (one list for all laws)."""
    _builtins()
    out: dict[str, ParamField] = {}
    for table in _LAWS.values():
        for cls in table.values():
            for field in getattr(cls, "PARAMS", ()):
                out.setdefault(field.name, field)
    return out


def ignored_gain(name: str, law: str, feedback: str = "state") -> str | None:
    """Why ``law``/``feedback`` ignores the gain ``name`` (one declared by other laws' ``PARAMS``),
    or ``None`` when it declares it or the gain is no law's own (a built-in gain, a model field):
    a gain belongs to the laws that declare it."""
    _builtins()
    owners = [
        f"{other}/{fb}"
        for other, table in _LAWS.items()
        for fb, cls in table.items()
        if any(f.name == name for f in getattr(cls, "PARAMS", ()))
    ]
    if not owners or any(f.name == name for f in getattr(law_class(law, feedback), "PARAMS", ())):
        return None
    return f"{name!r} is a gain of law {', '.join(owners)} only: law {law}/{feedback} ignores it"


@contextlib.contextmanager
def registered(
    laws: tuple[tuple[str, type, str], ...] = (),
    vehicles: tuple[tuple[str, Any], ...] = (),
    components: tuple[tuple[str, str, type], ...] = (),
) -> Iterator[None]:
    """Register ``laws`` ``(name, class, feedback)``, ``vehicles`` ``(name, vehicle)`` and
    ``components`` ``(kind, name, class)`` for a block."""
    _builtins()
    saved = ({k: dict(v) for k, v in _LAWS.items()}, dict(_VEHICLES), {k: dict(v) for k, v in _COMPONENTS.items()})
    for name, cls, feedback in laws:
        register_law(name, cls, feedback)
    for name, veh in vehicles:
        register_vehicle(name, veh)
    for kind, name, cls in components:
        register_component(kind, name, cls)
    try:
        yield
    finally:
        _LAWS.clear()
        _LAWS.update(saved[0])
        _VEHICLES.clear()
        _VEHICLES.update(saved[1])
        _COMPONENTS.clear()
        _COMPONENTS.update(saved[2])
