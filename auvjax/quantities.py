"""The units and meaning of auvjax's quantities, read from ``quantities.toml`` (package data).

One declarative table per kind of name, each entry a TOML table::

    [metrics.<name>]      units, long_name, comment?, short?, short_units?   (docs/model.md §11 and beyond)
    [records.<name>]      units, long_name, comment?                         (saved samples)
    [parameters.<name>]   key?, shape?, units, long_name                     (sweep axes, built-in fields)
    [coords.<name>]       units, long_name                                   (other store coordinates)

``units`` are UDUNITS strings as CF 1.10 writes them (``"1"`` dimensionless); ``short`` and
``short_units`` are what ``figures.md`` prints. The result store's attributes
(:mod:`auvjax.sweep.cf`), the built-in parameters' scenario keys
(:mod:`auvjax.sweep.fields`) and the figures' metric table read it; a component's own
quantities (a registered law's gains and diagnostics) carry theirs in their declarations.
"""

from __future__ import annotations

import functools
import tomllib
from importlib import resources
from typing import Any


@functools.cache
def _tables() -> dict[str, dict[str, dict[str, Any]]]:
    return tomllib.loads(resources.files("auvjax").joinpath("quantities.toml").read_text("utf-8"))


def table(kind: str) -> dict[str, dict[str, Any]]:
    """``{name: entry}`` of ``kind`` (``"metrics"``, ``"records"``, ``"parameters"``, ``"coords"``), in file order."""
    return _tables()[kind]


def cf_attrs(kind: str, name: str) -> tuple[str, str, str] | None:
    """``(units, long_name, comment)`` of ``name``, or ``None`` when the table has no entry."""
    entry = table(kind).get(name)
    return None if entry is None else (entry["units"], entry["long_name"], entry.get("comment", ""))
