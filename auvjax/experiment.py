"""The run spec: the run settings that simulate, figures, sweep, study and tune share, parsed
and checked once, by one declarative schema.

Contract::

    parse_run_spec(table, where=..., names=..., base=..., scenario=...) -> RunSpec
    RunSpec.scenario / .law / .feedback / .duration / .dt / .seed / ... / .simulate_kwargs()
    ConfigError                                    # every config refusal (a ScenarioError)

:data:`SETTINGS` is the schema: one :class:`Setting` per key (name, accepted types, default,
help). A sweep, study or tune file (TOML, read with ``tomllib``) gives these keys at its top
level (tune's ``duration``/``dt`` under ``[train]``, the study's ``law``/``feedback`` under
``[controller]``); ``auvjax simulate`` and ``auvjax figures`` map their ``argparse`` options
onto the same keys. Every problem is collected into one :class:`ConfigError`, each named as
the caller's input names it (``names``: ``{"duration": "--duration"}``; ``where``: the
``"FILE: KEY (line N)"`` prefix of a file). Laws and feedbacks are checked against
:mod:`auvjax.registry`, the horizon by :func:`auvjax.scenario.horizon_problems`.

The seed: disturbance seed ``s`` means the PRNG key ``run_key(0, s)`` in :func:`auvjax.simulate`,
replicate ``s`` of a sweep with ``seed = 0`` (``common_disturbance`` or the seed axis), and
tune's seed ``s``. A sweep file's ``seed`` is the sweep seed: run ``r`` uses ``run_key(seed, r)``.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .scenario import (
    ScenarioError,
    apply_overrides,
    horizon_problems,
    load_scenario,
    parse_assignments,
    set_values,
    validate,
)

#: Largest seed: disturbance keys are ``run_key(uint32, uint32)``.
SEED_MAX = 2**32 - 1
#: Integrators of the plant (``auvjax.vehicle``).
INTEGRATORS = ("rk4", "euler")


class ConfigError(ScenarioError):
    """A config (sweep, study or tune file, or command-line run settings) that cannot be run:
    one line on stderr, exit code 2. A :class:`~auvjax.scenario.ScenarioError`."""


@dataclasses.dataclass(frozen=True)
class Setting:
    """One key of the run spec: its name, accepted types, default (``None``: the scenario's), help."""

    name: str
    types: tuple[type, ...]
    default: Any
    help: str


SETTINGS: tuple[Setting, ...] = (
    Setting(
        "scenario",
        (str,),
        "paper",
        "'paper' (built in), a shipped name, fleet:M[,key=value] or a scenario JSON file (relative to the config file)",
    ),
    Setting("set", (dict, list), {}, "scenario overrides: a table of dotted keys, or 'KEY=JSON' strings as --set"),
    Setting("law", (str, list), "pndsc", "a registered law (auvjax.registry.law_names())"),
    Setting("feedback", (str, list), "state", "a feedback the law is registered with (auvjax.registry.combinations())"),
    Setting("duration", (float, int), None, "seconds; default: the scenario's time.duration"),
    Setting("dt", (float, int), None, "step in seconds; default: the scenario's time.dt"),
    Setting("seed", (int,), 0, f"disturbance seed 0..{SEED_MAX}: the key run_key(0, seed) (a sweep: its sweep seed)"),
    Setting("x64", (bool,), False, "float64 (default float32)"),
    Setting("integrator", (str,), "rk4", f"one of {INTEGRATORS}"),
    Setting("disturbance", (bool,), True, "the Gauss-Markov ocean disturbance on or off"),
)
#: The run-spec keys, in schema order.
KEYS = tuple(s.name for s in SETTINGS)
_BY_NAME = {s.name: s for s in SETTINGS}


@dataclasses.dataclass(frozen=True, eq=False)
class RunSpec:
    """Checked run settings (module docstring).

    Attributes:
      scenario: the scenario, overrides applied, validated.
      source: ``"paper"`` or the scenario file as resolved (``None`` when given as a dict).
      overrides: the ``set`` values, ``(dotted_key, value)`` in order.
      controllers: every ``(law, feedback)`` (the product when ``law``/``feedback`` are lists).
      duration, dt: seconds (the scenario's when not given); n_steps: steps of a run.
    """

    scenario: Mapping[str, Any]
    source: str | None
    overrides: tuple[tuple[str, Any], ...]
    controllers: tuple[tuple[str, str], ...]
    duration: float
    dt: float
    n_steps: int
    seed: int
    x64: bool
    integrator: str
    disturbance: bool

    @property
    def law(self) -> str:
        return self.controllers[0][0]

    @property
    def feedback(self) -> str:
        return self.controllers[0][1]

    def overridden(self, key: str) -> bool:
        """Whether ``set`` gives the scenario key ``key``."""
        return any(k == key for k, _ in self.overrides)

    def simulate_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of :func:`auvjax.simulate` for these settings."""
        names = ("seed", "x64", "law", "feedback", "duration", "dt", "integrator", "disturbance")
        return {name: getattr(self, name) for name in names}


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"gains": {"k1": 2.0}}`` -> ``{"gains.k1": 2.0}`` (a TOML ``[set]`` table's dotted keys)."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


#: What each key takes, for its type message (``duration``/``dt``: :func:`auvjax.scenario.horizon_problems`).
_WANTED = {
    "scenario": "'paper' or the path of a scenario JSON file",
    "set": "a table of dotted scenario keys, or a list of 'KEY=JSON' strings",
    "law": "a law name or a non-empty list of them",
    "feedback": "a feedback name or a non-empty list of them",
    "seed": "an integer",
    "x64": "true or false",
    "integrator": f"one of {list(INTEGRATORS)}",
    "disturbance": "true or false",
}


def _type_ok(setting: Setting, value: Any) -> bool:
    if setting.name in ("duration", "dt"):
        return True
    if isinstance(value, bool) and bool not in setting.types:
        return False
    if isinstance(value, list):
        return (
            list in setting.types and (bool(value) or setting.name == "set") and all(isinstance(v, str) for v in value)
        )
    return isinstance(value, setting.types)


def parse_run_spec(
    table: Mapping[str, Any],
    *,
    where: Callable[[str], str] | None = None,
    names: Mapping[str, str] | None = None,
    base: str | Path | None = None,
    scenario: Mapping[str, Any] | None = None,
    defaults: Mapping[str, Any] | None = None,
) -> RunSpec:
    """Check the run-spec keys of ``table`` (:data:`SETTINGS`; others are ignored) and build the
    :class:`RunSpec`; raises one :class:`ConfigError` listing every problem.

    Args:
      where: key -> location prefix of a message (a file's ``"FILE: KEY (line N)"``); none: no prefix.
      names: key -> how the caller's input names it (``{"duration": "--duration"}``).
      base: folder a relative scenario path is looked up in first (the config file's).
      scenario: an already checked scenario to use instead of ``scenario`` and ``set``.
      defaults: defaults other than the schema's (tune: ``x64 = true``).
    """
    names = dict(names or {})
    name = lambda key: names.get(key, key)
    problems: list[str] = []

    def problem(key: str, message: str) -> None:
        problems.append(f"{where(key)}: {message}" if where else message)

    given = {**{s.name: s.default for s in SETTINGS}, **dict(defaults or {})}
    given.update({k: v for k, v in table.items() if k in _BY_NAME and v is not None})
    for key in KEYS:
        if given[key] is not None and not _type_ok(_BY_NAME[key], given[key]):
            problem(name(key), f"{name(key)} must be {_WANTED[key]} (got {given[key]!r})")
    if problems:
        raise ConfigError("; ".join(problems))

    # Scenario and overrides.
    overrides: dict[str, Any] = {}
    source: str | None = None
    if scenario is None:
        source = given["scenario"]
        if source != "paper" and base is not None and not Path(source).is_absolute():
            candidate = Path(base) / source
            source = str(candidate if candidate.exists() else source)
        label = f"{name('set')} " if name("set").startswith("--") else f"{name('set')}."
        key = name("set") if given["set"] else name("scenario")
        try:
            data = load_scenario(source)
        except ScenarioError as exc:
            raise ConfigError(f"{where(name('scenario')) + ': ' if where else ''}{exc}") from None
        try:
            sets = given["set"]
            overrides = parse_assignments(sets) if isinstance(sets, list) else _flatten(sets)
            data = set_values(data, overrides, label) if isinstance(sets, dict) else apply_overrides(data, sets)
            validate(data)
        except ScenarioError as exc:
            raise ConfigError(f"{where(key) + ': ' if where else ''}{exc}") from None
    else:
        data = dict(scenario)
        try:
            validate(data)
        except ScenarioError as exc:
            raise ConfigError(f"{where(name('scenario')) + ': ' if where else ''}{exc}") from None

    # Law and feedback, through the registry.
    from .registry import combinations, law_class

    laws = given["law"] if isinstance(given["law"], list) else [given["law"]]
    feedbacks = given["feedback"] if isinstance(given["feedback"], list) else [given["feedback"]]
    pairs = list(itertools.product(laws, feedbacks))
    for law, feedback in pairs:
        try:
            law_class(law, feedback)
        except ValueError as exc:
            flag = name("law").startswith("--")
            supported = ", ".join(
                f"{name('law')} {a} {name('feedback')} {b}" if flag else f"{a}/{b}" for a, b in combinations()
            )
            problem(name("law"), f"{law}/{feedback}: {exc}; supported: {supported}")

    # Horizon: the given values, or the scenario's.
    horizon = {}
    for key in ("duration", "dt"):
        if given[key] is not None:
            horizon[key] = (given[key], name(key), name(key))
        else:
            place = f"{name('set')}.time.{key}" if f"time.{key}" in overrides else name("scenario")
            horizon[key] = (data["time"][key], f"time.{key}", place)
    (duration, duration_name, duration_key), (dt, dt_name, dt_key) = horizon["duration"], horizon["dt"]
    for bad, message in horizon_problems(duration, dt, duration_name, dt_name):
        problem(duration_key if bad == duration_name else dt_key, message)

    seed = given["seed"]
    if not 0 <= seed <= SEED_MAX:
        problem(
            name("seed"), f"{name('seed')} must lie in 0..{SEED_MAX} (got {seed}): disturbance keys take a uint32 seed"
        )
    if given["integrator"] not in INTEGRATORS:
        problem(
            name("integrator"),
            f"{name('integrator')} must be one of {', '.join(map(repr, INTEGRATORS))} (got {given['integrator']!r})",
        )
    if problems:
        raise ConfigError("; ".join(problems))
    return RunSpec(
        scenario=data,
        source=source,
        overrides=tuple(overrides.items()),
        controllers=tuple((str(a), str(b)) for a, b in pairs),
        duration=float(duration),
        dt=float(dt),
        n_steps=max(1, round(duration / dt)),
        seed=int(seed),
        x64=bool(given["x64"]),
        integrator=str(given["integrator"]),
        disturbance=bool(given["disturbance"]),
    )


#: ``auvjax simulate``/``figures`` options -> run-spec keys (the option's name in messages).
CLI_NAMES = {
    "set": "--set",
    "law": "--law",
    "feedback": "--feedback",
    "duration": "--duration",
    "dt": "--dt",
    "seed": "--seed",
    "integrator": "--integrator",
}


def run_spec_from_args(args: Any) -> RunSpec:
    """The :class:`RunSpec` of an ``argparse`` namespace (``--scenario``, ``--set``, ``--law``, ...):
    the options a command has map onto the keys of :data:`SETTINGS`; the others take their defaults."""
    table = {
        "scenario": getattr(args, "scenario", None),
        "set": list(getattr(args, "overrides", [])),
        "law": getattr(args, "law", None),
        "feedback": getattr(args, "feedback", None),
        "duration": getattr(args, "duration", None),
        "dt": getattr(args, "dt", None),
        "seed": getattr(args, "seed", None),
        "x64": getattr(args, "x64", None),
        "integrator": getattr(args, "integrator", None),
        "disturbance": not args.no_disturbance if hasattr(args, "no_disturbance") else None,
    }
    return parse_run_spec(table, names=CLI_NAMES)
