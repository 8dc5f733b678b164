"""Large fleets: a fleet scenario generator and its ``fleet:M`` names (docs/model.md §1-2).

The graphs come from the vehicles' start positions (:mod:`auvjax.graph_build`: k nearest
neighbours or communication range, Assumption 1 by repair); their functions are re-exported
here (``auvjax.fleet.knn_adjacency``, ...) where earlier code imported them.

:func:`fleet_scenario` builds a scenario of ``M`` followers on a square grid inside the
regular polygon of the leaders, with the leaders at its vertices (on the perimeter) and a
k-NN or range graph over the start positions; everything else is the base scenario's
(the paper's gains, model, disturbance, leader trajectory and horizon). A spec string
``fleet:M[,key=value,...]`` names such a scenario wherever a scenario name is read
(``auvjax simulate --scenario fleet:100``, a sweep file's ``scenario``,
:func:`auvjax.load_scenario`); ``python -m auvjax.fleet fleet:100 --out fleet100.json``
writes it as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping
from typing import Any

import numpy as np

from .graph_build import (
    TIE_TOLERANCE,
    connecting_range,
    distances,
    geometric_adjacency,
    knn_adjacency,
    node_positions,
    reached_from_leaders,
)
from .scenario import load_scenario, save_scenario, validate

#: Defaults of :func:`fleet_scenario` (the keys of a ``fleet:M,key=value`` spec).
FLEET_DEFAULTS: dict[str, Any] = {
    "leaders": 3,
    "topology": "knn",
    "k": 3,
    "range": None,
    "p": 1.0,
    "seed": 0,
    "spacing": 4.0,
    "margin": None,
    "heading_spread": 0.5,
}
TOPOLOGIES = ("knn", "geometric")


# --------------------------------------------------------------------------- fleet scenarios


def _polygon_normals(n_leaders: int) -> np.ndarray:
    """``(L, 2)`` outward unit normals of the edges of the regular L-gon with a vertex at angle 0."""
    angles = 2 * np.pi * (np.arange(n_leaders) + 0.5) / n_leaders
    return np.stack([np.cos(angles), np.sin(angles)], axis=1)


def follower_grid(n_followers: int, n_leaders: int, spacing: float) -> tuple[np.ndarray, float]:
    """``(M, 2)`` points of the square grid of ``spacing`` (through the origin) in a regular
    ``L``-gon (centred at the origin, a vertex on the +x axis), grown in steps of ``spacing / 16``
    until it holds at least ``M`` of them, keeping the ``M`` innermost (by the polygon's gauge,
    then angle, then x); and the apothem of the smallest such polygon holding those ``M``."""
    normals = _polygon_normals(n_leaders)
    shape = n_leaders * math.tan(math.pi / n_leaders)  # area of the L-gon = shape * apothem^2
    apothem = spacing * math.sqrt(n_followers / shape)
    while True:
        reach = math.ceil(apothem / math.cos(math.pi / n_leaders) / spacing) + 1
        ticks = np.arange(-reach, reach + 1) * spacing
        grid = np.stack(np.meshgrid(ticks, ticks, indexing="ij"), axis=-1).reshape(-1, 2)
        gauge = np.max(grid @ normals.T, axis=1)  # the polygon's apothem at which a point is on the border
        tol = TIE_TOLERANCE * spacing * reach
        inside = gauge <= apothem + tol
        if inside.sum() >= n_followers:
            break
        apothem += spacing / 16
    grid, gauge = grid[inside], gauge[inside]
    angle = np.round(np.arctan2(grid[:, 1], grid[:, 0]) / TIE_TOLERANCE)
    order = np.lexsort((grid[:, 0], angle, np.round(gauge / tol)))
    points = grid[order[:n_followers]]
    return points, float(np.max(gauge[order[:n_followers]]))


def fleet_scenario(
    n_followers: int,
    n_leaders: int = FLEET_DEFAULTS["leaders"],
    *,
    topology: str = FLEET_DEFAULTS["topology"],
    k: int = FLEET_DEFAULTS["k"],
    comm_range: float | None = FLEET_DEFAULTS["range"],
    p: float = FLEET_DEFAULTS["p"],
    seed: int = FLEET_DEFAULTS["seed"],
    spacing: float = FLEET_DEFAULTS["spacing"],
    margin: float | None = FLEET_DEFAULTS["margin"],
    heading_spread: float = FLEET_DEFAULTS["heading_spread"],
    base: Mapping[str, Any] | str = "paper",
) -> dict[str, Any]:
    """A validated scenario of ``n_followers`` followers and ``n_leaders`` (>= 3) leaders.

    Followers start at rest on the square grid of ``spacing`` metres inside the leaders'
    regular polygon (:func:`follower_grid`), at least ``margin`` (default ``spacing / 2``) from
    its edges, with headings ``heading_spread * (2 frac(i g) - 1)`` (``g`` the golden ratio: a
    deterministic spread like the paper's); the leaders' offsets are the polygon's vertices,
    the first on the +x axis as the paper's (10, 0, 0). The graph is ``topology``: ``"knn"``
    (:func:`knn_adjacency`, ``k`` neighbours) or ``"geometric"`` (:func:`geometric_adjacency`,
    ``comm_range`` metres, links kept with probability ``p``; by default the least range of at
    least ``2 * spacing`` at which every leader is in range of a follower and the full range
    graph satisfies Assumption 1), drawn from ``numpy.random.default_rng([seed, 0])``, i.e.
    topology 0 of the sweep family with that seed. Everything else comes from ``base`` (a
    scenario or its name), whose values must not be per follower. Raises ``ValueError`` (one
    line) for bad parameters.
    """
    problems = _parameter_problems(n_followers, n_leaders, topology, k, comm_range, p, seed, spacing, margin)
    if not _num(heading_spread):
        problems.append(f"heading_spread must be a finite number (got {heading_spread!r})")
    if problems:
        raise ValueError("fleet scenario: " + "; ".join(problems))
    margin = spacing / 2 if margin is None else float(margin)
    points, apothem = follower_grid(int(n_followers), int(n_leaders), float(spacing))
    circumradius = (apothem + margin) / math.cos(math.pi / n_leaders)
    angles = 2 * np.pi * np.arange(n_leaders) / n_leaders
    offsets = np.stack([circumradius * np.cos(angles), circumradius * np.sin(angles), np.zeros(n_leaders)], 1)
    golden = (math.sqrt(5) - 1) / 2
    headings = heading_spread * (2 * np.mod(np.arange(1, n_followers + 1) * golden, 1.0) - 1)
    eta = np.concatenate([points, headings[:, None]], axis=1)
    positions = np.concatenate([points, offsets[:, :2]])
    rng = np.random.default_rng([int(seed), 0])
    given_range = comm_range
    if topology == "knn":
        a, repairs = knn_adjacency(positions, int(n_followers), int(k), rng)
        graph = f"k-nearest-neighbour graph, k = {k}"
    else:
        if comm_range is None:  # every leader in range of a follower, every follower connected
            heard = float(distances(positions[:n_followers], positions[n_followers:]).min(axis=0).max())
            comm_range = max(2 * spacing, heard, connecting_range(positions, n_followers)) * (1 + 1e-9)
        comm_range = float(comm_range)
        try:
            a, repairs = geometric_adjacency(positions, int(n_followers), comm_range, float(p), rng)
        except ValueError as exc:
            raise ValueError(f"fleet scenario: {exc}") from None
        graph = f"communication range {comm_range:g} m" + (f", links kept with probability {p:g}" if p < 1 else "")
    data = dict(load_scenario(base) if isinstance(base, str) else base)
    data = json.loads(json.dumps(data))  # a deep, JSON-clean copy
    spec = fleet_spec(
        n_followers,
        leaders=n_leaders,
        topology=topology,
        k=k if topology == "knn" else FLEET_DEFAULTS["k"],
        range=given_range if topology == "geometric" else None,
        p=p if topology == "geometric" else 1.0,
        seed=seed,
        spacing=spacing,
        margin=None if margin == spacing / 2 else margin,
        heading_spread=heading_spread,
    )
    data.update(
        name=spec,
        description=(
            f"Generated fleet ({spec}): {n_followers} followers on a {spacing:g} m grid inside the regular "
            f"{n_leaders}-gon of the leaders (circumradius {circumradius:.4g} m), {graph} over the start "
            f"positions ({repairs} link(s) placed by the leader and Assumption 1 rules of auvjax.fleet); the "
            f"rest is the {data.get('name', 'base')} scenario's. Regenerate it with --scenario and this name."
        ),
        n_followers=int(n_followers),
        n_leaders=int(n_leaders),
        adjacency=a.astype(int).tolist(),
    )
    data.pop("adjacency_note", None)
    data["leaders"] = dict(data["leaders"], offsets=offsets.tolist())
    data["initial"] = dict(data["initial"], eta=eta.tolist(), nu=np.zeros((n_followers, 3)).tolist())
    validate(data)
    return data


def _int(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def _num(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and math.isfinite(x)


def _parameter_problems(m, n_leaders, topology, k, comm_range, p, seed, spacing, margin) -> list[str]:
    problems = []
    if not _int(m) or m < 1:
        problems.append(f"n_followers must be an integer >= 1 (got {m!r})")
    if not _int(n_leaders) or n_leaders < 3:
        problems.append(
            f"leaders must be an integer >= 3, the vertices of the hull the followers start in (got {n_leaders!r})"
        )
    if topology not in TOPOLOGIES:
        problems.append(f"topology must be one of {list(TOPOLOGIES)} (got {topology!r})")
    if topology == "knn" and (not _int(k) or k < 1):
        problems.append(f"k must be an integer >= 1 (got {k!r})")
    elif topology == "knn" and _int(m) and _int(n_leaders) and k > m + n_leaders - 1:
        problems.append(f"k = {k} exceeds the {m + n_leaders - 1} other nodes a follower can hear")
    if topology == "knn" and (comm_range is not None or p != 1.0):
        problems.append("range and p belong to topology = geometric (a k-NN graph has neither)")
    if comm_range is not None and (not _num(comm_range) or comm_range <= 0):
        problems.append(f"range must be a number > 0 (got {comm_range!r})")
    if not _num(p) or not 0 < p <= 1:
        problems.append(f"p must lie in (0, 1] (got {p!r})")
    if not _int(seed) or seed < 0:
        problems.append(f"seed must be an integer >= 0 (got {seed!r})")
    if not _num(spacing) or spacing <= 0:
        problems.append(f"spacing must be a number > 0 (got {spacing!r})")
    if margin is not None and (not _num(margin) or margin < 0):
        problems.append(f"margin must be a number >= 0 (got {margin!r})")
    return problems


# --------------------------------------------------------------------------- fleet:M specs


def fleet_spec(n_followers: int, **params: Any) -> str:
    """The canonical ``fleet:M[,key=value,...]`` name of a fleet (defaults left out)."""
    parts = [f"fleet:{n_followers}"]
    for key, default in FLEET_DEFAULTS.items():
        value = params.get(key, default)
        if value is not None and value != default:
            parts.append(f"{key}={value!r}" if isinstance(value, float) else f"{key}={value}")
    return ",".join(parts)


def is_fleet_spec(name: Any) -> bool:
    return isinstance(name, str) and name.startswith("fleet:")


def parse_fleet_spec(text: str) -> dict[str, Any]:
    """``fleet:M[,key=value,...]`` (keys of :data:`FLEET_DEFAULTS`) -> the generated scenario;
    a bad spec raises ``ValueError`` in one line."""
    body = text.removeprefix("fleet:")
    head, *rest = body.split(",")
    try:
        m = int(head)
    except ValueError:
        raise ValueError(f"{text!r}: expected fleet:M with M the number of followers (got {head!r})") from None
    kwargs: dict[str, Any] = {}
    for item in rest:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or key not in FLEET_DEFAULTS:
            raise ValueError(f"{text!r}: {item!r} is not KEY=VALUE with KEY one of {', '.join(FLEET_DEFAULTS)}")
        try:
            value: Any = json.loads(raw)
        except json.JSONDecodeError:
            value = raw.strip()
        kwargs[{"leaders": "n_leaders", "range": "comm_range"}.get(key, key)] = value
    try:
        return fleet_scenario(m, **kwargs)
    except ValueError as exc:
        raise ValueError(f"{text!r}: {str(exc).removeprefix('fleet scenario: ')}") from None


def main(argv: list[str] | None = None) -> int:
    """``python -m auvjax.fleet fleet:100[,key=value] [--out FILE.json]``: write a fleet scenario."""
    p = argparse.ArgumentParser(prog="python -m auvjax.fleet", description=main.__doc__)
    p.add_argument("spec", help=f"fleet:M[,key=value,...], keys {', '.join(FLEET_DEFAULTS)}")
    p.add_argument("--out", help="scenario JSON file to write (default: stdout)")
    args = p.parse_args(argv)
    if not is_fleet_spec(args.spec):
        p.error(f"{args.spec!r} does not start with fleet:")
    try:
        data = parse_fleet_spec(args.spec)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.out:
        save_scenario(data, args.out)
    else:
        print(json.dumps(data, indent=2))
    return 0


__all__ = [
    "FLEET_DEFAULTS",
    "TIE_TOLERANCE",
    "TOPOLOGIES",
    "connecting_range",
    "distances",
    "fleet_scenario",
    "fleet_spec",
    "follower_grid",
    "geometric_adjacency",
    "is_fleet_spec",
    "knn_adjacency",
    "main",
    "node_positions",
    "parse_fleet_spec",
    "reached_from_leaders",
]

if __name__ == "__main__":
    sys.exit(main())
