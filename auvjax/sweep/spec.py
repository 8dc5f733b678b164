"""A sweep: base scenario, controllers, run settings and axes, parsed from a TOML file.

Contract::

    load_sweep(path) -> Sweep                     # read and check a sweep file
    sweep_from_dict(data, path=None, text=None)   # the same from an already parsed dict

Everything is checked here, before JAX runs anything; a problem raises
:class:`~auvjax.sweep.toml.SweepError` naming the file, key and line. The runs of a sweep
are the Cartesian product ``controllers x axis_1 x ... x axis_n`` in that order, flattened
in C order: run ``r`` has multi-index ``numpy.unravel_index(r, sweep.shape)``.

File keys (all optional but ``[axes]``)::

    kind = "sweep"                # the file's kind (auvjax.configkind): a study or tune file is refused
    name = "paper_gains"          # default: the file name
    description = "..."
    scenario = "paper"            # or a scenario JSON path, relative to the sweep file
    law = "pndsc"                 # or a list, e.g. ["pndsc", "ndsc"] (product with feedback)
    feedback = "state"            # "state" | "output" | a list
    duration = 100.0              # seconds; default: the scenario's time.duration
    dt = 0.001                    # default: the scenario's time.dt
    seed = 0                      # sweep seed (0 .. 2**32-1): run r's disturbance key is run_key(seed, r)
    common_disturbance = false    # true: key run_key(seed, replicate), the seed-axis entry, so
                                  # every other axis sees the same realisation (paired runs)
    x64 = false                   # float64
    integrator = "rk4"            # or "euler"
    disturbance = true            # the Gauss-Markov disturbance on or off

    [set]                         # scenario overrides, as simulate's --set
    gains.td_steps = 2

    [[controllers]]               # instead of law/feedback: explicit combinations;
    law = "pndsc"                 # other keys are law options
    feedback = "state"
    predictor_init = "nu"

    [save]                        # records: every `every`-th step of every `runs`-th run
    every = 0                     # 0: save nothing
    runs = 1                      # at most MAX_SAVED_RUNS runs may save records

    [axes]                        # one entry per axis, see auvjax.sweep.axes
    k1 = { linspace = [1.0, 10.0, 10] }

    [topologies]                  # named graphs for the topology axis
    ring = "F1<-L6; F2<-F1; F3<-F2; F4<-F3; F5<-F4"

Sizes are checked too, before anything is allocated: the disturbance keys are uint32
(``seed`` and every run index or seed-axis entry at most ``MAX_KEY``, so at most 2**32 runs
unless ``common_disturbance``), a run has at most ``MAX_STEPS`` steps (the step counter is
int32), an axis at most ``auvjax.sweep.axes.MAX_AXIS_BYTES`` of entries, and float32 sweeps
take no value beyond float32. Memory (per run, per chunk, merged results) is checked by
:mod:`auvjax.sweep.plan`, which knows the machine.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..configkind import take_top
from ..experiment import RunSpec, parse_run_spec
from ..laws import make_law
from ..registry import ignored_gain
from .axes import MAX_KEY, MAX_TD_STEPS, Axis, Context, build_axis
from .toml import SweepError, where

#: Most steps of a run (``duration / dt``): the engine's step counter is int32.
MAX_STEPS = 2**31 - 1
#: Most runs of any sweep (run ids and sizes stay exact in int64 and float64 arithmetic).
MAX_RUNS = 2**53
#: Most runs that may save records (``[save]``): their records and positions are held in memory.
MAX_SAVED_RUNS = 2**24

TOP_KEYS = (
    "name",
    "description",
    "scenario",
    "set",
    "law",
    "feedback",
    "controllers",
    "duration",
    "dt",
    "seed",
    "common_disturbance",
    "x64",
    "integrator",
    "disturbance",
    "save",
    "axes",
    "topologies",
)


@dataclasses.dataclass(frozen=True)
class Controller:
    """A law and feedback with its options: one static configuration (one compile)."""

    law: str
    feedback: str
    options: tuple[tuple[str, Any], ...] = ()

    @property
    def label(self) -> str:
        extra = ",".join(f"{k}={v}" for k, v in self.options)
        return f"{self.law}/{self.feedback}" + (f"[{extra}]" if extra else "")

    @property
    def metrics(self) -> tuple[str, ...]:
        """The metrics its runs report (docs/model.md §11; a law without an NN output lacks its metrics)."""
        from ..laws.base import nn_outputs
        from ..metrics import metric_names
        from ..registry import law_class

        cls = law_class(self.law, self.feedback)
        return metric_names(getattr(cls, "observes", self.feedback == "output"), nn_outputs(cls))


@dataclasses.dataclass(frozen=True, eq=False)
class Sweep:
    """A checked sweep (module docstring). ``data`` is the parsed file, ``text`` its source."""

    name: str
    description: str
    path: str | None
    text: str | None
    data: Mapping[str, Any]
    scenario: Mapping[str, Any]
    controllers: tuple[Controller, ...]
    axes: tuple[Axis, ...]
    duration: float
    dt: float
    seed: int
    common_disturbance: bool
    x64: bool
    integrator: str
    disturbance: bool
    save_every: int
    save_stride: int
    #: How the runs are laid out in compiled calls, shared with other sweeps so that they share
    #: one compile (a study's parts, :mod:`auvjax.study.runner`): fields batched in every call
    #: at the scenario's value where no axis of this sweep varies them, and the weight ring
    #: buffer's capacity (default: the largest ``td_steps``). Not part of :attr:`identity`: the
    #: results do not depend on them (tested bit for bit).
    batch_fields: tuple[str, ...] = ()
    buffer_capacity: int | None = None

    @property
    def min_period(self) -> int | None:
        """The least ``comm.period_steps`` a run of the sweep has, when an axis varies it (it
        sizes the channel's buffer, one for every chunk), else ``None`` (the scenario's)."""
        for axis in self.axes:
            if "comm.period_steps" in axis.fields:
                return max(1, int(np.min(axis.fields["comm.period_steps"])))
        return None

    @property
    def dims(self) -> tuple[str, ...]:
        return ("controller",) + tuple(a.name for a in self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        return (len(self.controllers),) + tuple(a.size for a in self.axes)

    @property
    def n_runs(self) -> int:
        return math.prod(self.shape)

    @property
    def n_steps(self) -> int:
        from ..core import n_steps_for

        return n_steps_for(self.duration, self.dt)

    @property
    def sha256(self) -> str | None:
        """Hash of the file's text (``None`` for a sweep built from a dict)."""
        return hashlib.sha256(self.text.encode()).hexdigest() if self.text is not None else None

    @property
    def identity(self) -> str:
        """Hash of what determines the runs: the parsed file (less name and description) and the scenario."""
        body = {k: v for k, v in self.data.items() if k not in ("name", "description")}
        blob = json.dumps({"sweep": body, "scenario": self.scenario}, sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()

    def axis(self, name: str) -> Axis:
        return next(a for a in self.axes if a.name == name)


def load_sweep(path: str | Path, sets: tuple[str, ...] = ()) -> Sweep:
    """Read and check the sweep file at ``path`` (module docstring), with ``sets`` (``"KEY=VALUE"``,
    as ``auvjax sweep --set``) changing keys of the file (:func:`auvjax.configkind.read_with_sets`)."""
    from ..configkind import read_with_sets

    text, data = read_with_sets(path, sets, SweepError)
    return sweep_from_dict(data, path=str(path), text=text)


def _controllers(data: Mapping[str, Any], run: RunSpec, err) -> tuple[Controller, ...]:
    if "controllers" in data:
        if "law" in data or "feedback" in data:
            raise err("controllers", "give either controllers or law/feedback, not both")
        tables = data["controllers"]
        if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
            raise err("controllers", "controllers must be a non-empty list of tables with law and feedback")
        items = [
            (
                t.get("law", "pndsc"),
                t.get("feedback", "state"),
                {k: v for k, v in t.items() if k not in ("law", "feedback")},
            )
            for t in tables
        ]
        key = "controllers"
    else:  # law x feedback, checked against the registry by the run spec
        items = [(law, fb, {}) for law, fb in run.controllers]
        key = "law"
    out = []
    for law, feedback, options in items:
        try:
            make_law(law, feedback, buffer_capacity=1, **options)
        except (ValueError, TypeError) as exc:
            raise err(key, f"{law}/{feedback}: {exc}") from None
        out.append(Controller(str(law), str(feedback), tuple(sorted(options.items()))))
    labels = [c.label for c in out]
    if len(set(labels)) != len(labels):
        raise err(key, f"controllers repeat: {labels}")
    return tuple(out)


def sweep_from_dict(
    data: Mapping[str, Any],
    path: str | None = None,
    text: str | None = None,
    scenario: Mapping[str, Any] | None = None,
) -> Sweep:
    """Check a parsed sweep file and build the :class:`Sweep` (module docstring). ``scenario``: an
    already loaded scenario dict to use instead of the file's ``scenario`` and ``[set]`` (the
    study's, parsed once; tune's with its tuned gains)."""

    def err(key: str, problem: str) -> SweepError:
        return SweepError(f"{where(path, text, key)}: {problem}")

    # kind = "sweep" (or the command for another kind), and no unknown top-level key
    data = take_top(data, "sweep", path, TOP_KEYS, SweepError, lambda key: where(path, text, key))
    run = parse_run_spec(
        data, where=lambda key: where(path, text, key), base=Path(path).parent if path else None, scenario=scenario
    )
    scenario = run.scenario
    controllers = _controllers(data, run, err)
    common = data.get("common_disturbance", False)
    if not isinstance(common, bool):
        raise err("common_disturbance", f"common_disturbance must be true or false (got {common!r})")
    values: dict[str, Any] = {
        "duration": run.duration,
        "dt": run.dt,
        "seed": run.seed,
        "common_disturbance": common,
        "x64": run.x64,
        "disturbance": run.disturbance,
        "integrator": run.integrator,
    }
    base_td = int(scenario["gains"]["td_steps"])
    if base_td > MAX_TD_STEPS:
        raise err(
            "set.gains.td_steps" if run.overridden("gains.td_steps") else "scenario",
            f"gains.td_steps = {base_td}: at most {MAX_TD_STEPS} (2**31-1: the step counter is int32)",
        )
    save = data.get("save", {})
    if not isinstance(save, dict) or set(save) - {"every", "runs"}:
        raise err("save", "save is a table with 'every' (steps between samples, 0: none) and 'runs' (every S-th run)")
    every, stride = save.get("every", 0), save.get("runs", 1)
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in (every, stride)) or every < 0 or stride < 1:
        raise err(
            "save", f"save.every must be an integer >= 0 and save.runs an integer >= 1 (got {every!r}, {stride!r})"
        )
    axes_spec = data.get("axes")
    if not isinstance(axes_spec, dict) or not axes_spec:
        raise err("axes", "a sweep needs an [axes] table with at least one axis, e.g. k1 = [2.0, 5.0, 10.0]")
    topologies = data.get("topologies", {})
    if not isinstance(topologies, dict):
        raise err("topologies", 'topologies is a table: name = "F1<-L6,F2; ..." or an adjacency matrix')
    ctx = Context(scenario, topologies, path, text)
    axes = tuple(build_axis(name, spec, ctx) for name, spec in axes_spec.items())
    owners: dict[str, str] = {}
    for axis in axes:
        for field in axis.fields:
            if field in owners:
                raise err(f"axes.{axis.name}", f"sets {field}, which axis {owners[field]!r} already sets")
            owners[field] = axis.name
    for axis in axes:  # a gain belongs to the laws that declare it: no axis that changes nothing
        ignored = [why for c in controllers for f in axis.fields if (why := ignored_gain(f, c.law, c.feedback))]
        if ignored:
            fix = "sweep it with the laws that declare it (law = ... or [[controllers]]), or drop the axis"
            raise err(f"axes.{axis.name}", f"{ignored[0]}, so its runs would not differ: {fix}")
    fields = {name: values for axis in axes for name, values in axis.fields.items()}
    for c in controllers:  # a law's own conditions on the scenario and every value the axes give it
        law = make_law(c.law, c.feedback, buffer_capacity=1, **dict(c.options))
        if hasattr(law, "check"):
            try:
                law.check(scenario, fields, run.dt)
            except ValueError as exc:
                raise err(
                    "axes" if set(fields) & {"c_obs", "obs_rate_max", "adjacency"} else "scenario", str(exc)
                ) from None
    _check_sizes(controllers, axes, values, every, stride, err)
    name = data.get("name", Path(path).stem if path else "sweep")
    source = {"path": path, "text": text, "data": data, "scenario": scenario}
    saving = {"save_every": every, "save_stride": stride}
    description = str(data.get("description", ""))
    return Sweep(
        name=str(name), description=description, controllers=controllers, axes=axes, **source, **saving, **values
    )


def _check_sizes(controllers, axes, values, every: int, stride: int, err) -> None:
    """Run count, saved runs and float32 range (module docstring), before any run is planned."""
    shape = (len(controllers),) + tuple(a.size for a in axes)
    n_runs = math.prod(shape)
    dims = " x ".join(f"{d} {s}" for d, s in zip(("controller",) + tuple(a.name for a in axes), shape))
    if n_runs > MAX_RUNS:
        raise err(
            "axes", f"sweep has {n_runs:.3g} runs ({dims}), more than any sweep can hold ({MAX_RUNS:.3g}); reduce axes"
        )
    if n_runs > MAX_KEY + 1 and not values["common_disturbance"]:
        raise err(
            "axes",
            f"sweep has {n_runs:.3g} runs ({dims}): run r's disturbance key is run_key(seed, r) with a "
            f"uint32 r, so at most {MAX_KEY + 1} runs; reduce axes (or set common_disturbance = true "
            "to key the runs by their seed-axis entry)",
        )
    if every:
        saved = -(-n_runs // stride)
        if saved > MAX_SAVED_RUNS:
            raise err(
                "save",
                f"[save] runs = {stride} saves records of {saved} of the {n_runs} runs; at most "
                f"{MAX_SAVED_RUNS} may save records: raise save.runs to {-(-n_runs // MAX_SAVED_RUNS)} "
                "or more, or set save.every = 0",
            )
    if not values["x64"]:
        top = float(np.finfo(np.float32).max)
        for axis in axes:
            for field, v in axis.fields.items():
                if np.asarray(v).dtype.kind == "f" and np.max(np.abs(v)) > top:
                    raise err(
                        f"axes.{axis.name}",
                        f"{field}: {float(np.max(np.abs(v))):.3g} overflows float32 "
                        f"(largest {top:.3g}); use smaller values or x64 = true",
                    )


def axis_labels(sweep: Sweep, runs: np.ndarray) -> dict[str, np.ndarray]:
    """Coordinate labels of ``runs`` on every dimension (``controller`` and each axis)."""
    multi = np.unravel_index(np.asarray(runs), sweep.shape)
    out = {"controller": np.asarray([c.label for c in sweep.controllers])[multi[0]]}
    for axis, idx in zip(sweep.axes, multi[1:]):
        out[axis.name] = axis.labels[idx]
    return out
