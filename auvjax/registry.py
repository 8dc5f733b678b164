"""The registries of components: the single lists of names that the CLI, the sweep and tune
files and the scenario read.

Contract::

    register_law(name, law_class, feedback="state")     # a law: make_law(name, feedback) builds it
    register_vehicle(name, vehicle)                      # a plant: scenario key "vehicle" = name
    register_actuator(name, actuator_class)              # thrusters: make_config(actuator=name)
    register_channel(name, channel_class)                # communication: make_config(channel=name)
    register_scenario_family(prefix, build)              # scenario names prefix:... (fleet:M)
    law_class(name, feedback) -> type; vehicle(name) -> Vehicle
    law_names() / feedbacks(name) / vehicle_names() / combinations() -> list
    param_fields() -> {name: ParamField}                 # the extra gains the registered laws declare
    registered(...)                                      # context manager: register, then restore
    load_entry_points()                                  # the installed packages' components (once)

A name is registered once: registering a second component under a taken name (a law with
the same feedback, a vehicle, an actuator, a channel) raises ``ValueError``; pass
``replace=True`` to replace one deliberately (:func:`registered` does, for a block).
Registering the same object again is a no-op.

A component declares what it adds (:mod:`auvjax.declarations`), so that one new law is one
new file plus one ``register_law`` line:

* a law class may set ``PARAMS``: a tuple of :class:`ParamField` (its own gains, read from the
  scenario at ``key`` with a ``default``, batched and swept by ``name``: they live in
  ``Params.extra``), and ``DIAGNOSTICS``: a tuple of :class:`Diagnostic` (what its step reports
  in ``LawOutput.diagnostics``, folded into metrics by the rollout);
* a vehicle (:mod:`auvjax.vehicle`) builds its own coefficients from the scenario's ``model``
  table and integrates its own dynamics.

The built-in components are listed in one table, :mod:`auvjax.builtins`, which the package
imports first (so they are registered whatever module of ``auvjax`` is imported); the
components themselves never import this module. Components of other installed packages
are found through **entry points**, loaded on the first look-up (:func:`load_entry_points`):
in the groups ``auvjax.laws``, ``auvjax.vehicles``, ``auvjax.channels`` and
``auvjax.actuators``, an entry point's name is the component's name and its object is the
component itself (a law class, whose ``feedback`` attribute says its feedback, ``"state"``
if it has none; a vehicle; a channel or actuator class), e.g. in a ``pyproject.toml``::

    [project.entry-points."auvjax.laws"]
    pd = "my_package.pd_law:PDContainment"

An entry point that fails to load, or that takes a registered name, raises
:class:`EntryPointError` (one line naming the entry point).

Nothing here initialises a JAX backend, so the CLI can list names before ``--devices`` is
applied.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
from collections.abc import Iterator
from typing import Any

from .declarations import REDUCTIONS, Diagnostic, ParamField


class EntryPointError(ValueError):
    """An installed package's entry point that cannot be loaded or registered."""


_LAWS: dict[str, dict[str, type]] = {}
_VEHICLES: dict[str, Any] = {}
#: Components chosen by name in the run's static structure: kind -> {name: class}.
_COMPONENTS: dict[str, dict[str, type]] = {"actuator": {}, "channel": {}}
#: The entry point groups, by kind of component.
GROUPS = {
    "law": "auvjax.laws",
    "vehicle": "auvjax.vehicles",
    "channel": "auvjax.channels",
    "actuator": "auvjax.actuators",
}
_loaded = False
#: Generated scenarios: name prefix -> ``build(name) -> scenario`` (``fleet`` for ``fleet:M``).
_FAMILIES: dict[str, Any] = {}


def _claim(table: dict[str, Any], key: str, obj: Any, what: str, replace: bool) -> None:
    """``table[key] = obj``, unless ``key`` holds another object and ``replace`` is false."""
    if key in table and table[key] is not obj and not replace:
        raise ValueError(
            f"{what} is already registered ({table[key]!r}): choose another name, "
            "or pass replace=True to replace it deliberately"
        )
    table[key] = obj


def register_law(name: str, law_class: type, feedback: str = "state", *, replace: bool = False) -> None:
    """Make ``make_law(name, feedback)`` build ``law_class`` (``replace=True`` replaces a registered one)."""
    _claim(_LAWS.setdefault(name, {}), feedback, law_class, f"law {name!r} with {feedback} feedback", replace)


def register_vehicle(name: str, vehicle: Any, *, replace: bool = False) -> None:
    """Make the scenario key ``"vehicle": name`` select ``vehicle`` (a :class:`~auvjax.vehicle.Vehicle`)."""
    _claim(_VEHICLES, name, vehicle, f"vehicle {name!r}", replace)


def register_component(kind: str, name: str, cls: type, *, replace: bool = False) -> None:
    """Make ``component(kind, name)`` build ``cls`` (kinds: ``"actuator"``, ``"channel"``)."""
    _claim(_COMPONENTS[kind], name, cls, f"{kind} {name!r}", replace)


def register_actuator(name: str, actuator_class: type, *, replace: bool = False) -> None:
    """Make ``make_config(..., actuator=name)`` build ``actuator_class`` (:mod:`auvjax.actuator`)."""
    register_component("actuator", name, actuator_class, replace=replace)


def register_channel(name: str, channel_class: type, *, replace: bool = False) -> None:
    """Make ``make_config(..., channel=name)`` build ``channel_class`` (:mod:`auvjax.channel`)."""
    register_component("channel", name, channel_class, replace=replace)


def register_scenario_family(prefix: str, build: Any, *, replace: bool = False) -> None:
    """Make a scenario name ``prefix:...`` (e.g. ``fleet:100``) load as ``build(name)``, which
    returns the scenario or raises ``ValueError`` in one line (:func:`auvjax.load_scenario`)."""
    _claim(_FAMILIES, prefix, build, f"scenario family {prefix!r}", replace)


def scenario_family(prefix: str) -> Any:
    """The ``build`` registered for the scenario names ``prefix:...``, or ``None``."""
    return _FAMILIES.get(prefix)


def _register(kind: str, name: str, obj: Any) -> None:
    if kind == "law":
        register_law(name, obj, getattr(obj, "feedback", "state"))
    elif kind == "vehicle":
        register_vehicle(name, obj)
    else:
        register_component(kind, name, obj)


def load_entry_points() -> None:
    """Register the components that installed packages declare as entry points (module
    docstring); the look-ups call it once. Raises :class:`EntryPointError` in one line."""
    global _loaded
    found = []
    for kind, group in GROUPS.items():
        for ep in importlib.metadata.entry_points(group=group):
            where = f"entry point {ep.name} = {ep.value} (group {group})"
            try:
                found.append((kind, ep.name, ep.load(), where))
            except Exception as exc:  # noqa: BLE001 - any failure of a foreign package, said in one line
                detail = str(exc).splitlines()[0] if str(exc) else ""
                raise EntryPointError(f"{where} failed to load: {type(exc).__name__}: {detail}") from None
    for kind, name, obj, where in found:
        try:
            _register(kind, name, obj)
        except ValueError as exc:
            raise EntryPointError(f"{where}: {exc}") from None
    _loaded = True


def _discover() -> None:
    """Before a look-up: the entry points' components, once (the built-ins are registered by
    :mod:`auvjax.builtins` when the package is imported)."""
    if not _loaded:
        load_entry_points()


def component_names(kind: str) -> list[str]:
    _discover()
    return list(_COMPONENTS[kind])


def component(kind: str, name: str, **options: Any) -> Any:
    """The registered ``kind`` component ``name`` (an actuator, a channel) with its static ``options``."""
    _discover()
    if name not in _COMPONENTS[kind]:
        raise ValueError(f"unknown {kind} {name!r}: choose one of {component_names(kind)}")
    return _COMPONENTS[kind][name](**options)


def law_names() -> list[str]:
    _discover()
    return list(_LAWS)


def feedbacks(name: str) -> list[str]:
    _discover()
    return list(_LAWS.get(name, {}))


def combinations() -> list[tuple[str, str]]:
    """Every registered ``(law, feedback)``."""
    _discover()
    return [(law, fb) for law, table in _LAWS.items() for fb in table]


def law_class(name: str, feedback: str = "state") -> type:
    _discover()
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
    _discover()
    return list(_VEHICLES)


def vehicle(name: str) -> Any:
    _discover()
    if name not in _VEHICLES:
        raise ValueError(f"unknown vehicle {name!r}: choose one of {vehicle_names()}")
    return _VEHICLES[name]


def param_fields() -> dict[str, ParamField]:
    """The gains declared by the registered laws (``PARAMS``), by name (one list for all laws)."""
    _discover()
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
    _discover()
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
    ``components`` ``(kind, name, class)`` for a block (replacing any of the same name), then
    restore the tables as they were."""
    _discover()
    saved = ({k: dict(v) for k, v in _LAWS.items()}, dict(_VEHICLES), {k: dict(v) for k, v in _COMPONENTS.items()})
    for name, cls, feedback in laws:
        register_law(name, cls, feedback, replace=True)
    for name, veh in vehicles:
        register_vehicle(name, veh, replace=True)
    for kind, name, cls in components:
        register_component(kind, name, cls, replace=True)
    try:
        yield
    finally:
        _LAWS.clear()
        _LAWS.update(saved[0])
        _VEHICLES.clear()
        _VEHICLES.update(saved[1])
        _COMPONENTS.clear()
        _COMPONENTS.update(saved[2])


__all__ = [
    "GROUPS",
    "REDUCTIONS",
    "Diagnostic",
    "EntryPointError",
    "ParamField",
    "combinations",
    "component",
    "component_names",
    "feedbacks",
    "law_class",
    "law_names",
    "load_entry_points",
    "param_fields",
    "register_actuator",
    "register_channel",
    "register_component",
    "register_law",
    "register_scenario_family",
    "register_vehicle",
    "registered",
    "scenario_family",
    "vehicle",
    "vehicle_names",
]
