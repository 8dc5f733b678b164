"""Which command runs a config file: ``kind = "sweep" | "study" | "tune"``, declared or recognised.

A config file may declare its kind at the top level (``kind = "study"``); without it, the
kind is the command's. A file given to the wrong command is refused in one line that names
the command that runs it, whether it declares its kind or only shows it by its top-level
keys (:data:`SIGNATURE`: ``[train]`` is a tuning config's, ``seeds`` a study's, ...).
The sweep, study and tune parsers each call :func:`take_kind` before checking their keys.

Also here: ``--set KEY=VALUE`` for config files (:func:`read_with_sets`), which changes one
key of the file for one command, e.g. ``--set duration=2`` for a short trial of a sweep.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from typing import Any

#: The kinds of config file, and the command that runs each (``FILE``: the file's path).
COMMANDS = {
    "sweep": "auvjax sweep FILE --out DIR",
    "study": "auvjax study ultimate-bound FILE --out DIR",
    "tune": "auvjax tune FILE",
}
KINDS = tuple(COMMANDS)

#: Top-level keys that only one kind of file has (keys two kinds share, such as ``law``,
#: ``axes`` or ``duration``, tell nothing).
SIGNATURE = {
    "sweep": ("controllers", "common_disturbance", "save", "disturbance"),
    "study": ("seeds", "controller", "fit", "bound", "compare", "stats", "stress", "contain"),
    "tune": ("train", "gains", "cost", "optimizer", "validation", "report"),
}


def detect_kind(data: Mapping[str, Any]) -> tuple[str | None, list[str]]:
    """``(kind, keys)``: the declared kind (``keys`` empty), or the one kind whose signature keys
    the file has (``keys``: those keys), or ``(None, [])`` when the keys do not tell."""
    if "kind" in data:
        return (data["kind"] if data["kind"] in KINDS else None), []
    found = {kind: [k for k in keys if k in data] for kind, keys in SIGNATURE.items()}
    found = {kind: keys for kind, keys in found.items() if keys}
    if len(found) == 1:
        kind, keys = next(iter(found.items()))
        return kind, keys
    return None, []


def command_for(kind: str, path: str | None) -> str:
    """The command that runs a file of ``kind`` at ``path``."""
    return COMMANDS[kind].replace("FILE", str(path) if path else "FILE")


def take_kind(data: Mapping[str, Any], kind: str, path: str | None, error: type[Exception]) -> dict[str, Any]:
    """``data`` without its ``kind`` key, once checked against ``kind`` (the command's).

    Raises ``error`` (one line) when ``kind`` is not a known kind, or when the file declares
    or shows another kind: the message names the command that runs it."""
    name = str(path) if path else "this file"
    declared = data.get("kind", kind)
    if declared not in KINDS:
        raise error(f"{name}: kind = {declared!r}: give one of {', '.join(repr(k) for k in KINDS)}")
    found, keys = detect_kind(data)
    if found is not None and found != kind:
        why = f'kind = "{found}"' if not keys else f"it has a {found} file's key(s) {', '.join(keys)}"
        command = command_for(found, path)
        if found == "study" and isinstance(data.get("study"), str):  # a stress study: auvjax study comm|actuators
            command = command.replace("ultimate-bound", data["study"])
        raise error(f"{name} is a {found} file ({why}), not a {kind} file: run it with `{command}`")
    return {k: v for k, v in data.items() if k != "kind"}


def parse_sets(sets: Sequence[str], error: type[Exception]) -> list[tuple[list[str], Any]]:
    """``["duration=2", "axes.seed.count=8"]`` -> ``[(["duration"], 2.0), ...]``; the value is read
    as TOML (``2``, ``2.0``, ``[1, 2]``, ``"ndsc"``), or taken as a string when it is not TOML."""
    out = []
    for item in sets:
        key, sep, text = item.partition("=")
        parts = _key_parts(key) if sep else None
        if not parts:
            raise error(
                f"--set {item!r}: expected KEY=VALUE, e.g. --set duration=2, --set axes.seed.count=8 or "
                "--set 'axes.\"comm.delay_steps\"=[0, 5]' (a dotted name in quotes, as in the file)"
            )
        try:
            value = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text
        out.append((parts, value))
    return out


def _key_parts(key: str) -> list[str] | None:
    """The parts of a TOML key, ``axes."comm.delay_steps"`` -> ``["axes", "comm.delay_steps"]``
    (quoted parts as TOML reads them), or ``None`` when it is not a key."""
    try:
        node: Any = tomllib.loads(f"{key} = 0")
    except tomllib.TOMLDecodeError:
        return None
    parts = []
    while isinstance(node, dict) and len(node) == 1:
        ((part, node),) = node.items()
        parts.append(part)
    return parts if parts and node == 0 else None


def apply_sets(data: Mapping[str, Any], sets: Sequence[str], error: type[Exception]) -> dict[str, Any]:
    """A copy of ``data`` with each ``KEY=VALUE`` of ``sets`` set (dotted keys reach into tables)."""
    import copy

    out = copy.deepcopy(dict(data))
    for parts, value in parse_sets(sets, error):
        table = out
        for i, part in enumerate(parts[:-1]):
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                raise error(f"--set {'.'.join(parts)}: {'.'.join(parts[: i + 1])} is not a table in the file")
        table[parts[-1]] = value
    return out


def read_with_sets(path, sets: Sequence[str], error: type[Exception]) -> tuple[str, dict[str, Any]]:
    """``(text, data)`` of the TOML file at ``path`` with ``--set`` values applied; the text gets
    one comment line naming them, so a result folder's manifest records what ran."""
    from .sweep.toml import read_toml

    text, data = read_toml(path)
    if not sets:
        return text, data
    data = apply_sets(data, sets, error)
    return text + "\n# changed on the command line: " + " ".join(f"--set {s}" for s in sets) + "\n", data


def take_top(
    data: Mapping[str, Any],
    kind: str,
    path: str | None,
    allowed: tuple[str, ...],
    error: type[Exception],
    where: Any,
) -> dict[str, Any]:
    """:func:`take_kind`, then refuse top-level keys not in ``allowed`` (one line; ``where(key)``
    locates a key in the file, as the parsers' messages do)."""
    data = take_kind(data, kind, path, error)
    unknown = [k for k in data if k not in allowed]
    if unknown:
        raise error(f"{where(unknown[0])}: unknown key(s) {unknown}; valid top-level keys: {list(allowed)}")
    return data
