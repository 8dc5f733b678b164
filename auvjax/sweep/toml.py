"""Reading sweep files: TOML text to a dict, and errors that name the file, key and line.

``tomllib`` reports the line of a syntax error but keeps no positions for keys, so
:func:`line_of` finds the line of a dotted key by scanning the text for its table header
and assignment (enough for the flat, hand-written files of ``sweeps/``).
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

from ..experiment import ConfigError

#: A sweep file that cannot be run (one line on stderr, exit code 2): the one config error type.
SweepError = ConfigError


_HEADER = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
_ASSIGN = re.compile(r"^\s*([A-Za-z0-9_.\"' -]+?)\s*=")


def _clean(key: str) -> str:
    return ".".join(part.strip().strip("\"'") for part in key.split("."))


def line_of(text: str, key: str) -> int | None:
    """1-based line where the dotted ``key`` (e.g. ``axes.k1``) is assigned or opened, if found."""
    table = ""
    for number, line in enumerate(text.splitlines(), 1):
        header = _HEADER.match(line)
        if header:
            table = _clean(header.group(1))
            if table == key:
                return number
            continue
        assign = _ASSIGN.match(line)
        if assign:
            full = _clean(f"{table}.{assign.group(1)}" if table else assign.group(1))
            if full == key or key.startswith(full + "."):
                return number
    return None


def where(path: str | Path | None, text: str | None, key: str) -> str:
    """``"FILE: KEY (line N)"`` prefix for an error about ``key``."""
    line = line_of(text, key) if text else None
    place = f"{key} (line {line})" if line else key
    return f"{path}: {place}" if path else place


def read_toml(path: str | Path) -> tuple[str, dict[str, Any]]:
    """``(text, data)`` of a TOML file; syntax errors name the file and line."""
    path = Path(path)
    if not path.is_file():
        raise SweepError(
            f"sweep file {str(path)!r} does not exist (give the path of a .toml file, e.g. sweeps/sweep/paper_gains.toml)"
        )
    from ..scenario import read_utf8

    text = read_utf8(path, SweepError)  # TOML is UTF-8; anything else is one line naming the byte
    return text, parse_toml(text, path)


def parse_toml(text: str, path: str | Path | None = None) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{path or '<sweep>'}: invalid TOML: {exc}") from None
