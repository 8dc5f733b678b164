"""Ultimate-bound study files (TOML): what to sweep, how many seeds, what to fit and compare.

Contract::

    load_study(path) -> Study           # read and check a study file; nothing runs
    study_from_dict(data, path, text)   # the same from a parsed dict

A study is a set of one-at-a-time sweeps around the base scenario: every ``[axes]`` entry
is swept alone (the other gains keep the scenario's values), each point over the same
``seeds`` disturbance realisations (the sweep engine's ``common_disturbance``: replicate
``j`` uses ``run_key(seed, j)`` in every sub-sweep, so points and laws are paired). Axis
syntax is the sweep engine's (:mod:`auvjax.sweep.axes`).

File keys::

    name, description
    scenario = "paper"                 # or a scenario JSON (relative to the study file)
    [set]                              # scenario overrides, e.g. time.tail_window = 10.0
    duration, dt                       # default: the scenario's time
    seed = 0; seeds = 100              # sweep seed; disturbance seeds per point (>= 2)
    x64 = false; integrator = "rk4"
    [controller]                       # the law of the gain sweeps (default PNDSC, state)
    law = "pndsc"; feedback = "state"
    [axes]                             # swept one at a time, e.g. k1 = [3.5, 5, 7, 10, 14]
    [topologies]                       # named graphs for a topology axis
    [fit]   axes = ["k1", ...]; quantiles = [0.5, 0.95]      # log-log scaling laws
    [bound] sup_seeds = 8; forms = ["axiswise", "scalar"]     # Theorem 1 (docs/model.md §14)
    [compare] controllers = [{ law, feedback }, ...]; metrics = [...]   # paired laws
    [stats] n_boot = 2000; level = 0.95
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..configkind import take_top
from ..experiment import ConfigError, parse_run_spec
from ..scenario import ScenarioError

TOP_KEYS = (
    "name",
    "description",
    "scenario",
    "set",
    "duration",
    "dt",
    "seed",
    "seeds",
    "x64",
    "integrator",
    "controller",
    "axes",
    "topologies",
    "fit",
    "bound",
    "compare",
    "stats",
)  # fmt: skip (a list of names: two lines, not one a line)
#: Metrics whose paired differences the law comparison reports by default.
COMPARE_METRICS = ("nn_err_transient_max", "w_dot_l2", "e_tail_max", "tau_peak")
#: Metrics summarised per point (median and 95 % quantile with bootstrap CIs).
POINT_METRICS = ("e_tail_max", "settle_time", "hull_dist_tail_max")
DEFAULT_COMPARE = (
    {"law": "pndsc", "feedback": "state"},
    {"law": "ndsc", "feedback": "state"},
    {"law": "pndsc", "feedback": "output"},
)


#: A study file that cannot be run (one line on stderr, exit code 2): the one config error type.
StudyError = ConfigError


@dataclasses.dataclass(frozen=True, eq=False)
class Study:
    """A checked study (module docstring). ``sweeps`` maps a part name to its sweep-file dict."""

    name: str
    description: str
    path: str | None
    text: str | None
    data: Mapping[str, Any]
    seeds: int
    fit_axes: tuple[str, ...]
    quantiles: tuple[float, ...]
    sup_seeds: int
    forms: tuple[str, ...]
    compare_metrics: tuple[str, ...]
    n_boot: int
    level: float
    sweeps: Mapping[str, Mapping[str, Any]]
    checked: Mapping[str, Any] = dataclasses.field(default_factory=dict, repr=False)

    @property
    def axes(self) -> tuple[str, ...]:
        return tuple(k for k in self.sweeps if k != "compare")

    @property
    def identity(self) -> str:
        blob = json.dumps({k: v for k, v in self.data.items() if k not in ("name", "description")}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()

    def sweep(self, part: str):
        """The checked :class:`~auvjax.sweep.Sweep` of one part (an axis name or ``"compare"``),
        built once by :func:`study_from_dict`."""
        if part not in self.checked:
            from ..sweep import sweep_from_dict

            return sweep_from_dict(self.sweeps[part], path=self.path, text=self.text)
        return self.checked[part]


def _where(path: str | None, text: str | None, key: str) -> str:
    from ..sweep.toml import where

    return where(path, text, key)


def load_study(path: str | Path) -> Study:
    """Read and check the study file at ``path``."""
    from ..sweep.toml import read_toml

    try:
        text, data = read_toml(path)
    except ScenarioError as exc:
        raise StudyError(str(exc).replace("sweep file", "study file")) from None
    return study_from_dict(data, path=str(path), text=text)


def study_from_dict(data: Mapping[str, Any], path: str | None = None, text: str | None = None) -> Study:
    """Check a parsed study file and build its sub-sweeps (module docstring)."""

    def err(key: str, problem: str) -> StudyError:
        return StudyError(f"{_where(path, text, key)}: {problem}")

    # kind = "study" (or the command for another kind), and no unknown top-level key
    data = take_top(data, "study", path, TOP_KEYS, StudyError, lambda key: _where(path, text, key))

    def table(key: str, allowed: tuple[str, ...]) -> dict[str, Any]:
        value = data.get(key, {})
        if not isinstance(value, dict):
            raise err(key, f"{key} must be a table")
        extra = sorted(set(value) - set(allowed))
        if extra:
            raise err(key, f"unknown key(s) {extra} in [{key}]; valid: {list(allowed)}")
        return value

    seeds = data.get("seeds", 100)
    if not isinstance(seeds, int) or isinstance(seeds, bool) or seeds < 2:
        raise err("seeds", f"seeds must be an integer >= 2 (disturbance seeds per point; got {seeds!r})")
    axes = data.get("axes")
    if not isinstance(axes, dict) or not axes:
        raise err("axes", "a study needs an [axes] table, e.g. k1 = [3.5, 5.0, 7.0, 10.0]")
    if "seed" in axes:
        raise err("axes.seed", "the seed axis is implicit: give the number of seeds as seeds = N")
    controller = table("controller", ("law", "feedback"))
    fit = table("fit", ("axes", "quantiles"))
    bound = table("bound", ("sup_seeds", "forms"))
    compare = table("compare", ("controllers", "metrics"))
    stats = table("stats", ("n_boot", "level"))

    fit_axes = fit.get("axes", [a for a in axes if a != "topology"])
    if not isinstance(fit_axes, list) or any(a not in axes or a == "topology" for a in fit_axes):
        raise err("fit.axes", f"fit.axes lists numeric axes of [axes] (got {fit_axes!r}; axes: {list(axes)})")
    quantiles = fit.get("quantiles", [0.5, 0.95])
    if not isinstance(quantiles, list) or not all(isinstance(q, (int, float)) and 0 < q < 1 for q in quantiles):
        raise err("fit.quantiles", f"quantiles must be numbers in (0, 1) (got {quantiles!r})")
    sup_seeds = bound.get("sup_seeds", min(8, seeds))
    if not isinstance(sup_seeds, int) or not 1 <= sup_seeds <= seeds:
        raise err("bound.sup_seeds", f"sup_seeds must be an integer in [1, seeds={seeds}] (got {sup_seeds!r})")
    forms = bound.get("forms", ["axiswise", "scalar"])
    if not isinstance(forms, list) or not forms or any(f not in ("axiswise", "scalar") for f in forms):
        raise err("bound.forms", f"forms lists 'axiswise' and/or 'scalar' (got {forms!r})")
    metrics = compare.get("metrics", list(COMPARE_METRICS))
    if not isinstance(metrics, list) or not metrics or not all(isinstance(m, str) for m in metrics):
        raise err("compare.metrics", f"metrics must be a list of metric names (got {metrics!r})")
    n_boot = stats.get("n_boot", 2000)
    level = stats.get("level", 0.95)
    if not isinstance(n_boot, int) or n_boot < 100:
        raise err("stats.n_boot", f"n_boot must be an integer >= 100 (got {n_boot!r})")
    if not isinstance(level, float) or not 0 < level < 1:
        raise err("stats.level", f"level must be a number in (0, 1) (got {level!r})")

    common = {k: data[k] for k in ("scenario", "set", "duration", "dt", "seed", "x64", "integrator") if k in data}
    run = parse_run_spec(  # the scenario is loaded and checked once, for every part
        {**common, "law": controller.get("law", "pndsc"), "feedback": controller.get("feedback", "state")},
        where=lambda key: _where(path, text, key),
        names={"law": "controller.law", "feedback": "controller.feedback"},
        base=Path(path).parent if path else None,
    )
    common["common_disturbance"] = True
    if "topologies" in data:
        common["topologies"] = data["topologies"]
    name = str(data.get("name", Path(path).stem if path else "study"))
    sweeps: dict[str, dict[str, Any]] = {}
    for axis, spec in axes.items():
        sweeps[axis] = {
            "name": f"{name}-{axis}",
            **common,
            "law": controller.get("law", "pndsc"),
            "feedback": controller.get("feedback", "state"),
            "axes": {axis: spec, "seed": {"count": seeds}},
        }
    controllers = compare.get("controllers", [dict(c) for c in DEFAULT_COMPARE])
    if not isinstance(controllers, list) or len(controllers) < 2:
        raise err(
            "compare.controllers", "give at least two controllers to compare, e.g. [{law = 'pndsc'}, {law = 'ndsc'}]"
        )
    sweeps["compare"] = {
        "name": f"{name}-compare",
        **common,
        "controllers": controllers,
        "axes": {"seed": {"count": seeds}},
    }
    study = Study(
        name=name,
        description=str(data.get("description", "")),
        path=path,
        text=text,
        data=data,
        seeds=seeds,
        fit_axes=tuple(fit_axes),
        quantiles=tuple(float(q) for q in quantiles),
        sup_seeds=sup_seeds,
        forms=tuple(forms),
        compare_metrics=tuple(metrics),
        n_boot=n_boot,
        level=float(level),
        sweeps=sweeps,
    )
    from ..sweep import sweep_from_dict

    for part, sub in sweeps.items():  # every sub-sweep is checked by the sweep engine before anything runs
        study.checked[part] = sweep_from_dict(sub, path=path, text=text, scenario=run.scenario)
    return study
