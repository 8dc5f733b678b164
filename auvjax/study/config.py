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
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from . import kind
from .kind import RUN_KEYS, SCENARIO_KEYS, CheckedStudy, StudyFile, read_file, where

TOP_KEYS = (*SCENARIO_KEYS, *RUN_KEYS, "controller", "axes", "topologies", "fit", "bound", "compare", "stats")
#: Metrics whose paired differences the law comparison reports by default.
COMPARE_METRICS = ("nn_err_transient_max", "w_dot_l2", "e_tail_max", "tau_peak")
#: Metrics summarised per point (median and 95 % quantile with bootstrap CIs).
POINT_METRICS = ("e_tail_max", "settle_time", "hull_dist_tail_max")
#: A study file that cannot be run (one line on stderr, exit code 2): the one config error type.
StudyError = kind.StudyError
DEFAULT_COMPARE = (
    {"law": "pndsc", "feedback": "state"},
    {"law": "ndsc", "feedback": "state"},
    {"law": "pndsc", "feedback": "output"},
)


@dataclasses.dataclass(frozen=True, eq=False, kw_only=True)
class Study(CheckedStudy):
    """A checked study (module docstring). ``sweeps`` maps a part name to its sweep-file dict."""

    kind: str = "ultimate-bound"
    fit_axes: tuple[str, ...]
    quantiles: tuple[float, ...]
    sup_seeds: int
    forms: tuple[str, ...]
    compare_metrics: tuple[str, ...]
    n_boot: int
    level: float

    @property
    def axes(self) -> tuple[str, ...]:
        return tuple(k for k in self.sweeps if k != "compare")


_where = where


def load_study(path: str | Path) -> Study:
    """Read and check the study file at ``path``."""
    text, data = read_file(path)
    return study_from_dict(data, path=str(path), text=text)


def study_from_dict(data: Mapping[str, Any], path: str | None = None, text: str | None = None) -> Study:
    """Check a parsed study file and build its sub-sweeps (module docstring)."""
    f = StudyFile(data, path, text)
    err = f.err
    # kind = "study" (or the command for another kind), and no unknown top-level key
    f.take_top(TOP_KEYS)
    data = f.data

    seeds = f.seeds(100, per="point")
    axes = data.get("axes")
    if not isinstance(axes, dict) or not axes:
        raise err("axes", "a study needs an [axes] table, e.g. k1 = [3.5, 5.0, 7.0, 10.0]")
    if "seed" in axes:
        raise err("axes.seed", "the seed axis is implicit: give the number of seeds as seeds = N")
    controller = f.table("controller", ("law", "feedback"))
    fit = f.table("fit", ("axes", "quantiles"))
    bound = f.table("bound", ("sup_seeds", "forms"))
    compare = f.table("compare", ("controllers", "metrics"))
    f.table("stats", ("n_boot", "level"))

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
    metrics = f.metrics("compare.metrics", compare.get("metrics", list(COMPARE_METRICS)))
    n_boot, level = f.stats()

    common = f.horizon(("scenario", "set", "duration", "dt", "seed", "x64", "integrator"))
    run = f.run_spec(  # the scenario is loaded and checked once, for every part
        {**common, "law": controller.get("law", "pndsc"), "feedback": controller.get("feedback", "state")},
        names={"law": "controller.law", "feedback": "controller.feedback"},
    )
    common["common_disturbance"] = True
    if "topologies" in data:
        common["topologies"] = data["topologies"]
    name = f.name("study")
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
    study = f.study(
        Study,
        name,
        seeds,
        sweeps,
        fit_axes=tuple(fit_axes),
        quantiles=tuple(float(q) for q in quantiles),
        sup_seeds=sup_seeds,
        forms=tuple(forms),
        compare_metrics=tuple(metrics),
        n_boot=n_boot,
        level=float(level),
    )
    f.check_parts(study, scenario=run.scenario)  # every sub-sweep checked by the sweep engine before anything runs
    return study
