"""Scenarios: load, save, override and validate (docs/model.md §2-6, §12).

A scenario is a plain JSON-compatible dict with the key names of ``paper.json``. The paper
scenario ships inside the package (:func:`paper_scenario`). :func:`validate` checks a
scenario before anything is traced and raises one :class:`ScenarioError` that lists every
problem found.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterable, Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from . import registry, sizes
from .graph import unreachable_followers
from .leaders import PAPER_ETA0
from .sizes import RECORD_ARRAYS, format_bytes, memory_limit, td_buffer_bytes


class ScenarioError(ValueError):
    """A scenario (or an override of it) that cannot be simulated; the message says why."""


def paper_scenario() -> dict[str, Any]:
    """The built-in paper scenario (docs/model.md §12), a fresh dict on each call."""
    text = resources.files("auvjax").joinpath("scenarios/paper.json").read_text()
    return json.loads(text)


def scenario_names() -> list[str]:
    """The scenarios shipped with the package, by name (``paper``, ``thrust_limited``)."""
    return sorted(p.name.removesuffix(".json") for p in resources.files("auvjax").joinpath("scenarios").iterdir())


def load_scenario(name_or_path: str | Path) -> dict[str, Any]:
    """A shipped scenario by name (:func:`scenario_names`), a generated one (a registered
    family's ``prefix:...``: the fleets ``fleet:M[,key=value,...]``,
    :func:`auvjax.fleet.parse_fleet_spec`) or the path of a scenario JSON file."""
    if str(name_or_path) == "paper":
        return paper_scenario()
    path = Path(name_or_path)
    prefix, colon, _ = str(name_or_path).partition(":")
    if colon and not path.is_file() and (build := registry.scenario_family(prefix)) is not None:
        try:
            return build(str(name_or_path))
        except ValueError as exc:
            raise ScenarioError(f"scenario {exc}") from None
    if not path.is_file() and str(name_or_path) in scenario_names():
        text = resources.files("auvjax").joinpath("scenarios", f"{name_or_path}.json").read_text("utf-8")
        return json.loads(text)
    if not path.is_file():
        raise ScenarioError(
            f"scenario {str(name_or_path)!r} is neither a shipped scenario ({', '.join(scenario_names())}) "
            "nor an existing JSON file (nor a generated fleet, fleet:M)"
        )
    try:
        data = json.loads(read_utf8(path))
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno}, column {exc.colno})") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: a scenario must be a JSON object")
    return data


def read_utf8(path: str | Path, error: type[Exception] = ScenarioError) -> str:
    """The text of a UTF-8 file; any other encoding raises ``error`` naming the file, line and byte."""
    raw = Path(path).read_bytes()
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        byte = raw[exc.start : exc.start + 1].hex()
        raise error(
            f"{path}: not UTF-8 text (byte 0x{byte} on line {line}); save the file with UTF-8 encoding"
        ) from None


def save_scenario(data: Mapping[str, Any], path: str | Path) -> None:
    """Write a scenario as JSON with the key names of ``paper.json``."""
    Path(path).write_text(json.dumps(data, indent=2) + "\n")


def _component_keys() -> set[str]:
    """Keys a scenario may gain through ``--set``: those the registered components declare (a
    law's gains, ``vehicle``, the registered vehicles' ``model`` fields, the channel's and the
    thruster limits' tables of docs/model.md §15, §16, the transient window edges, the random initial
    state's keys)."""
    from .comm_scenario import SCENARIO_KEYS as CHANNEL_KEYS
    from .initial import SCENARIO_KEYS as INITIAL_KEYS
    from .registry import param_fields, vehicle, vehicle_names
    from .thrusters import SCENARIO_KEYS as ACTUATOR_KEYS

    keys = {f.key for f in param_fields().values()} | {"vehicle"} | set(CHANNEL_KEYS) | set(ACTUATOR_KEYS)
    keys |= set(INITIAL_KEYS)  # the random initial state and the predictor start (auvjax.initial)
    keys |= {"time.transient_deltas", "time.transient_end"}  # the window metrics of auvjax.transient
    for name in vehicle_names():
        model = vehicle(name)
        renamed = getattr(model, "SCENARIO_KEYS", {})
        keys |= {f"model.{renamed.get(field, field)}" for field in model._fields}
    return keys


def parse_assignments(assignments: Iterable[str]) -> dict[str, Any]:
    """``["gains.kappa=0.5", ...]`` (the CLI's ``--set KEY=JSON``) -> ``{"gains.kappa": 0.5, ...}``."""
    out: dict[str, Any] = {}
    for item in assignments:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise ScenarioError(f"--set {item!r}: expected KEY=JSON_VALUE, e.g. --set gains.kappa=0.5")
        try:
            out[key] = json.loads(raw)
        except json.JSONDecodeError:
            raise ScenarioError(
                f"--set {item!r}: {raw!r} is not a JSON value (numbers as 0.5, lists as [1,2], strings quoted)"
            ) from None
    return out


def set_values(data: Mapping[str, Any], values: Mapping[str, Any], label: str = "--set ") -> dict[str, Any]:
    """A copy of ``data`` with each ``dotted.key: value`` of ``values`` set; a key must exist, or be
    one that a registered component declares (:func:`_component_keys`). Messages name a key as
    ``label + key`` (``"--set gains.k1"``; a sweep file's ``[set]`` passes ``"set."``)."""
    out = copy.deepcopy(dict(data))
    for key, value in values.items():
        node: Any = out
        parts = key.split(".")
        for depth, part in enumerate(parts):
            where = ".".join(parts[:depth]) or "the top level"
            if not isinstance(node, dict):
                raise ScenarioError(
                    f"{label}{key}: {where} is {_brief(node)}, not a table with key {part!r}; set {where} itself"
                )
            if part not in node and key not in _component_keys():
                raise ScenarioError(_unknown_key(label, key, parts, depth, node))
            if part not in node and depth < len(parts) - 1:
                node[part] = {}
            if depth == len(parts) - 1:
                node[part] = copy.deepcopy(value)
            else:
                node = node[part]
    return out


def _unknown_key(label: str, key: str, parts: list[str], depth: int, node: Mapping[str, Any]) -> str:
    """The message for a ``--set`` key that does not exist: under the deepest table it names that a
    component declares (``comm``, ``comm.loss``, ...), or where the scenario's own keys stop."""
    declared = _component_keys()
    for end in range(len(parts) - 1, depth, -1):  # the deepest optional table the key is under
        prefix = ".".join(parts[:end])
        below = {k[len(prefix) + 1 :].split(".")[0] for k in declared if k.startswith(prefix + ".")}
        if below:
            return f"{label}{key}: no key {parts[end]!r} in {prefix}; valid keys there: {sorted(below)}"
    prefix = ".".join(parts[:depth])
    below = {k[len(prefix) + 1 :].split(".")[0] for k in declared if prefix and k.startswith(prefix + ".")}
    top = {k.split(".")[0] for k in declared} if not prefix else set()
    valid = sorted(set(node) | below | top)
    return f"{label}{key}: no key {parts[depth]!r} at {prefix or 'the top level'}; valid keys there: {valid}"


def apply_overrides(data: Mapping[str, Any], assignments: Iterable[str]) -> dict[str, Any]:
    """Apply ``dotted.key=JSON_VALUE`` assignments (the CLI's ``--set``) to a copy: each value is
    read as JSON (:func:`parse_assignments`), then set by :func:`set_values`."""
    out = copy.deepcopy(dict(data))
    for item in assignments:  # one at a time: a later assignment sees the earlier ones
        out = set_values(out, parse_assignments([item]))
    return out


_MISSING = object()

#: Most steps one run may take: the step counter is an int32.
MAX_STEPS = 2**31 - 1


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _numbers(value: Any) -> np.ndarray | None:
    """``value`` as a float array if it is a number or a (nested, rectangular) list of numbers, else None."""

    def leaves_ok(v: Any) -> bool:  # JSON's null, true/false, strings and objects are not numbers
        if isinstance(v, (list, tuple)):
            return all(leaves_ok(x) for x in v)
        return not isinstance(v, (str, bytes, bool, np.bool_, Mapping)) and v is not None and v is not _MISSING

    if not leaves_ok(value):
        return None
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        return None


def _shape(value: Any) -> tuple[int, ...] | None:
    arr = _numbers(value)
    return None if arr is None else arr.shape


def _brief(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _shape_problem(name: str, value: Any, expected: str) -> str:
    """Why ``value`` (at key ``name``) does not have the ``expected`` shape."""
    if value is _MISSING:
        return f"{name} is missing; expected {expected}"
    shape = _shape(value)
    if shape is None:
        return f"{name} must be a number or a list of numbers, {expected} (got {_brief(value)})"
    return f"{name} has shape {shape}; expected {expected}"


def records_bytes(
    n_followers: int, n_leaders: int, n_saved: int, itemsize: int = 4, output_feedback: bool = False
) -> int:
    """Bytes of one run's saved samples: per sample ``t``, the :data:`RECORD_ARRAYS` (``M x 3``
    each, plus ``eta_hat`` with output feedback) and the leaders (``L x 3``)."""
    arrays = len(RECORD_ARRAYS) + (1 if output_feedback else 0)
    return sizes.records_bytes(n_followers, n_leaders, n_saved, itemsize, arrays)


def horizon_problems(
    duration: Any, dt: Any, duration_name: str = "duration", dt_name: str = "dt"
) -> list[tuple[str, str]]:
    """``(key, message)`` for each reason ``duration``/``dt`` cannot be simulated; ``[]`` if they can.

    Both must be finite numbers > 0, ``dt <= duration``, and the run at most :data:`MAX_STEPS`
    steps (the int32 step counter). The names are those of the keys in the caller's input
    (``time.dt``, ``--dt``, a sweep file's ``dt``) so the messages say what to change.
    """
    problems = []
    for name, value in ((duration_name, duration), (dt_name, dt)):
        if not _is_number(value) or value <= 0:
            problems.append((name, f"{name} must be a number > 0 (got {_brief(value)})"))
        elif not math.isfinite(value):
            problems.append((name, f"{name} must be a finite number > 0 (got {value!r})"))
    if problems:
        return problems
    if duration < dt:
        return [(duration_name, f"{duration_name} ({duration:g}) is shorter than one step {dt_name} ({dt:g})")]
    steps = duration / dt
    if not math.isfinite(steps) or round(steps) > MAX_STEPS:
        message = (
            f"{duration_name} {duration:g} s at {dt_name} {dt:g} s is {steps:.3g} steps, more than the "
            f"{MAX_STEPS} a run can take (int32 step counter): shorten {duration_name} or enlarge {dt_name}"
        )
        return [(duration_name, message)]
    return []


def check_horizon(duration: Any, dt: Any, duration_name: str = "duration", dt_name: str = "dt") -> int:
    """Raise :class:`ScenarioError` (one line) for a horizon :func:`horizon_problems` refuses,
    else return its number of steps (as :func:`auvjax.core.n_steps_for`)."""
    problems = horizon_problems(duration, dt, duration_name, dt_name)
    if problems:
        raise ScenarioError("; ".join(message for _, message in problems))
    return max(1, round(duration / dt))


def observer_poles(k1: Any, k2: Any) -> np.ndarray:
    """Poles of ``A_i0 = [[-K1, I], [-K2, 0]]`` per axis: roots of ``s^2 + K1 s + K2`` (docs/model.md §9)."""
    k1, k2 = np.broadcast_arrays(np.asarray(k1, float), np.asarray(k2, float))
    with np.errstate(all="ignore"):  # huge gains: inf/nan poles, no warning on stderr
        disc = np.sqrt((k1 * k1 - 4 * k2).astype(complex))
        return np.stack([(-k1 + disc) / 2, (-k1 - disc) / 2], axis=-1)


def observer_problems(k1: Any, k2: Any, m: int) -> list[str]:
    """Why the observer gains do not make ``A_i0`` Hurwitz (every K1, K2 entry > 0), if they don't."""
    shapes = [(), (3,), (m, 3)]
    if _shape(k1) not in shapes or _shape(k2) not in shapes:
        return [f"gains.K1_observer/K2_observer have shapes {_shape(k1)}/{_shape(k2)}; expected (), (3,) or ({m}, 3)"]
    a, b = np.broadcast_arrays(np.atleast_1d(np.asarray(k1, float)), np.atleast_1d(np.asarray(k2, float)))
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return ["gains.K1_observer/K2_observer must be finite"]
    poles = observer_poles(a, b)
    bad = (a <= 0) | (b <= 0)  # Routh-Hurwitz for s^2 + K1 s + K2 (the poles overflow for huge gains)
    if not np.any(bad):
        return []
    listed = ", ".join(
        f"K1={a[idx]:g}, K2={b[idx]:g}: poles {poles[idx][0]:.3g}, {poles[idx][1]:.3g}" for idx in zip(*np.nonzero(bad))
    )
    what = "gains.K1_observer/K2_observer do not make A_i0 = [[-K1, I], [-K2, 0]] Hurwitz"
    return [f"{what} (need every K1, K2 entry > 0): {listed}"]


def _expected_keys(table: str) -> str:
    keys = paper_scenario().get(table, {})
    return ", ".join(k for k in keys if k != "note") if isinstance(keys, dict) else ""


def graph_problems(a: np.ndarray, m: int, label: str) -> list[str]:
    """Problems of an adjacency ``a`` of ``m`` followers (docs/model.md §2, Assumption 1), each naming ``label``."""
    problems = []
    n = a.shape[0]
    fl = lambda idx: ", ".join(f"F{i + 1}" for i in idx)
    where = "" if label == "adjacency" else f"{label}: "
    if np.any(a < 0):
        problems.append(f"{label} has negative entries; weights must be >= 0")
    loops = [i for i in range(n) if a[i, i] != 0]
    if loops:
        problems.append(f"{label} has self-loops at nodes {[i + 1 for i in loops]}; set a_ii = 0")
    if np.any(a[m:] != 0):
        problems.append(f"{where}leader rows (nodes {m + 1}..{n}) must be zero: leaders hear nobody")
    isolated = [i for i in range(m) if a[i].sum() <= 0]
    if isolated:
        problems.append(f"{where}followers {fl(isolated)} have no neighbour (d_i = 0)")
    unreachable = unreachable_followers(np.where(a > 0, a, 0.0), m)
    if unreachable:
        problems.append(
            f"{where}Assumption 1 violated: followers {fl(unreachable)} have no directed path from any leader"
        )
    return problems


def validate(data: Mapping[str, Any]) -> None:
    """Raise :class:`ScenarioError` listing every problem of a scenario, or return.

    Checked: the type of every entry (a table, a number, a list of numbers), shapes, the
    graph (self-loops, negative weights, non-zero leader rows, followers with no neighbour,
    Assumption 1), positive masses, gains, dt and duration (:func:`horizon_problems`),
    ``0 <= kappa < 1``, integer ``td_steps >= 1`` whose weight ring buffer fits
    :func:`memory_limit` (as float32), the disturbance parameters, the random initial state's
    keys (:mod:`auvjax.initial`). The message is one line.
    """
    if not isinstance(data, Mapping):
        raise ScenarioError(f"a scenario must be a JSON object (got {type(data).__name__} {_brief(data)})")
    problems: list[str] = []
    counts = {}
    for key in ("n_followers", "n_leaders"):
        value = data.get(key, _MISSING)
        if value is _MISSING:
            problems.append(f"{key} is missing; expected an integer >= 1")
        elif not _is_number(value) or not math.isfinite(value) or value != int(value) or not 1 <= value <= MAX_STEPS:
            problems.append(f"{key} must be an integer >= 1 (got {_brief(value)})")
        else:
            counts[key] = int(value)
    tables: dict[str, Mapping[str, Any]] = {}
    for key in ("model", "gains", "time", "disturbance", "initial", "leaders", "nn"):
        value = data.get(key, _MISSING)
        if isinstance(value, Mapping):
            tables[key] = value
        else:
            got = "it is missing" if value is _MISSING else f"got {_brief(value)}"
            problems.append(f"{key} must be a table (JSON object) with keys {_expected_keys(key)} ({got})")
    if len(counts) < 2:
        raise ScenarioError("invalid scenario: " + "; ".join(problems))
    m, n_leaders = counts["n_followers"], counts["n_leaders"]
    n = m + n_leaders

    def per_follower(name: str, value: Any, positive: bool = False, nonneg: bool = False, width: int = 3) -> None:
        shape = _shape(value)
        ok_shapes = [(), (width,), (m, width)] if width > 1 else [(), (m,)]
        if shape is None or shape not in ok_shapes:
            problems.append(_shape_problem(name, value, f"one of {ok_shapes}"))
            return
        arr = np.asarray(value, float)
        if not np.all(np.isfinite(arr)):
            problems.append(f"{name} must be finite")
        elif positive and np.any(arr <= 0):
            problems.append(f"{name} must be > 0 (got {arr.tolist()})")
        elif nonneg and np.any(arr < 0):
            problems.append(f"{name} must be >= 0 (got {arr.tolist()})")

    # Graph (docs/model.md §2).
    adjacency = data.get("adjacency", _MISSING)
    if _shape(adjacency) != (n, n):
        problems.append(_shape_problem("adjacency", adjacency, f"({n}, {n}) for {m} followers + {n_leaders} leaders"))
    elif not np.all(np.isfinite(np.asarray(adjacency, float))):
        problems.append("adjacency must be finite")
    else:
        problems += graph_problems(np.asarray(adjacency, float), m, "adjacency")

    # Communication (docs/model.md §15): the channel's tables, every switching mode checked as the adjacency.
    from .comm_scenario import scenario_problems

    problems += scenario_problems(data, lambda a, label: graph_problems(a, m, label))
    # Actuators (docs/model.md §16).
    from .thrusters import scenario_problems as actuator_problems

    problems += actuator_problems(data)

    # Model (docs/model.md §3).
    if "model" in tables:
        model = tables["model"]
        per_follower("model.m", model.get("m", _MISSING), positive=True)
        per_follower("model.damping_linear", model.get("damping_linear", _MISSING), nonneg=True)
        per_follower("model.damping_quadratic", model.get("damping_quadratic", _MISSING), nonneg=True)
        per_follower("model.restoring", model.get("restoring", [0.0, 0.0, 0.0]))

    # Gains (docs/model.md §7, §9).
    td: Any = None
    if "gains" in tables:
        g = tables["gains"]
        for key in ("k1", "k2", "xi"):
            per_follower(f"gains.{key}", g.get(key, _MISSING), positive=True)
        k1, k2 = g.get("K1_observer", _MISSING), g.get("K2_observer", _MISSING)
        if _shape(k1) is None or _shape(k2) is None:
            name, value = ("gains.K1_observer", k1) if _shape(k1) is None else ("gains.K2_observer", k2)
            problems.append(_shape_problem(name, value, f"one of {[(), (3,), (m, 3)]}"))
        else:
            problems.extend(observer_problems(k1, k2, m))
        for key in ("Gamma", "gamma_filter"):
            per_follower(f"gains.{key}", g.get(key, _MISSING), positive=True, width=1)
        kappa = g.get("kappa", _MISSING)
        per_follower("gains.kappa", kappa, width=1)
        if _shape(kappa) in [(), (m,)] and np.all(np.isfinite(np.asarray(kappa, float))):
            k = np.asarray(kappa, float)
            if np.any((k < 0) | (k >= 1)):
                problems.append(f"gains.kappa must lie in [0, 1) (got {k.tolist()})")
        td = g.get("td_steps", _MISSING)
        if not isinstance(td, int) or isinstance(td, bool) or td < 1:
            problems.append(
                f"gains.td_steps must be an integer >= 1 (got {'nothing' if td is _MISSING else _brief(td)})"
            )
            td = None

    # Time (docs/model.md §10-11).
    if "time" in tables:
        time = tables["time"]
        dt, duration = time.get("dt", _MISSING), time.get("duration", _MISSING)
        problems.extend(message for _, message in horizon_problems(duration, dt, "time.duration", "time.dt"))
        tail = time.get("tail_window", 20.0)
        if not _is_number(tail) or not math.isfinite(tail) or tail <= 0:
            problems.append(f"time.tail_window must be a number > 0 (got {_brief(tail)})")
        end = time.get("transient_end", 5.0)  # the window metrics of auvjax.transient
        deltas = time.get("transient_deltas", [0.01, 0.05, 0.1])
        if not _is_number(end) or not math.isfinite(end) or end <= 0:
            problems.append(f"time.transient_end must be a number > 0 (seconds; got {_brief(end)})")
        elif not isinstance(deltas, list) or not all(_is_number(d) and 0 <= d < end for d in deltas):
            problems.append(
                f"time.transient_deltas must be a list of window starts in seconds, each in [0, "
                f"time.transient_end = {end:g}) (got {_brief(deltas)})"
            )

    # Disturbance (docs/model.md §4), leaders (§5), NN (§6), initial state.
    if "disturbance" in tables:
        dist = tables["disturbance"]
        per_follower("disturbance.rate_c", dist.get("rate_c", _MISSING), positive=True)
        per_follower("disturbance.stationary_std", dist.get("stationary_std", _MISSING), nonneg=True)
    if "leaders" in tables:
        leaders = tables["leaders"]
        if leaders.get("eta0") != PAPER_ETA0:
            problems.append(f"leaders.eta0 must be the paper trajectory {PAPER_ETA0!r} (the only one supported)")
        offsets = leaders.get("offsets", _MISSING)
        if _shape(offsets) != (n_leaders, 3):
            problems.append(_shape_problem("leaders.offsets", offsets, f"({n_leaders}, 3)"))
        elif not np.all(np.isfinite(np.asarray(offsets, float))):
            problems.append("leaders.offsets must be finite")
    if "nn" in tables:
        nn = tables["nn"]
        n_hidden = nn.get("n_hidden", _MISSING)
        weights = nn.get("input_weights", _MISSING)
        if not isinstance(n_hidden, int) or isinstance(n_hidden, bool) or n_hidden < 1:
            problems.append(
                f"nn.n_hidden must be an integer >= 1 (got {'nothing' if n_hidden is _MISSING else _brief(n_hidden)})"
            )
        elif _shape(weights) != (n_hidden, 7):
            problems.append(
                _shape_problem("nn.input_weights", weights, f"({n_hidden}, 7) for nn.n_hidden = {n_hidden}")
            )
        elif not np.all(np.isfinite(np.asarray(weights, float))):
            problems.append("nn.input_weights must be finite")
        elif td is not None:
            need, limit = td_buffer_bytes(m, n_hidden, td), memory_limit()
            if need > limit:
                problems.append(
                    f"gains.td_steps = {td} needs a {format_bytes(need)} weight ring buffer (td_steps x {m} followers "
                    f"x {n_hidden + 1} weights x 3 x 4 bytes), more than half this machine's memory "
                    f"({format_bytes(limit)}): use a smaller gains.td_steps"
                )
    if "initial" in tables:
        initial = tables["initial"]
        for key in ("eta", "nu"):
            value = initial.get(key, _MISSING)
            if _shape(value) != (m, 3):
                problems.append(_shape_problem(f"initial.{key}", value, f"({m}, 3)"))
            elif not np.all(np.isfinite(np.asarray(value, float))):
                problems.append(f"initial.{key} must be finite")
        from .initial import scenario_problems as initial_problems

        problems += initial_problems(data)  # the random initial state, the predictor start

    # Components: the gains of registered laws (auvjax.registry), the vehicle's name.
    from .registry import param_fields, vehicle_names

    for f in param_fields().values():
        node: Any = data
        for part in f.key.split("."):
            node = node.get(part, _MISSING) if isinstance(node, Mapping) else _MISSING
        if node is not _MISSING and node is not None:  # null: the gain's default
            per_follower(f.key, node, positive=f.positive, width=3 if f.shape == "per3" else 1)
    name = data.get("vehicle", "infante")
    if name not in vehicle_names():
        problems.append(f"vehicle {_brief(name)} is not registered: choose one of {vehicle_names()}")

    if problems:
        raise ScenarioError("invalid scenario: " + "; ".join(problems))
