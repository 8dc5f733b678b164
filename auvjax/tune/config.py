"""The tuning configuration: a TOML file (``tomllib``), checked before anything is traced.

Layout (every key optional except ``train.seeds`` and ``validation.seeds``; defaults shown
in :data:`SECTIONS`)::

    scenario = "paper"            # a shipped name (paper, thrust_limited) or a JSON path, relative
                                  # to this file
    set = ["gains.kappa=0.02"]    # scenario overrides, as the CLI's --set (or a [set] table)
    law = "pndsc"                 # pndsc | ndsc
    feedback = "state"            # state | output
    x64 = true
    integrator = "rk4"

    [train]      duration, dt, seeds, topologies, perturb, iterations, chunk, checkpoint_every,
                 keep_checkpoints, smooth_limits
    [gains]      tune = [...names of auvjax.tune.gains.tunable()], share = "fleet" | "follower"
    [cost]       tail_window, transient_power, w_tail, w_energy, w_transient,
                 scale_tail, scale_energy, scale_transient  (a number, or "auto")
    [optimizer]  name, learning_rate, schedule, clip_norm, warmup_steps, final_fraction,
                 decay_rate, options = {...}
    [validation] seeds, duration, save_points, min_cost_improvement, max_energy_ratio
    [report]     memory_compare

``train.topologies`` is a list of adjacency matrices; default: the scenario's.
``train.perturb`` maps a positive gain to a list of factors that contains 1, e.g.
``perturb = { Gamma = [1.0, 1.5] }``: every run is repeated with the tuned gain times each
factor, so the gains are tuned for the nominal and the perturbed loops together (robust
tuning; validation then reports both). The training batch is seeds x topologies x the
product of the perturbation lists. ``train.smooth_limits = true`` (a scenario with thruster
limits, SPEC §16, e.g. ``scenario = "thrust_limited"``) trains on a smooth surrogate of the
saturation and rate limit (:mod:`auvjax.tune.smooth`); validation always runs the exact
limits. Every problem is collected into one
:class:`ConfigError` naming the key and what to write instead. The run settings (scenario,
set, law, feedback, x64, integrator, ``[train]`` duration and dt) are checked by the one
run-spec schema, :func:`auvjax.experiment.parse_run_spec`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import optax

from ..configkind import take_kind
from ..experiment import ConfigError, RunSpec, parse_run_spec
from .gains import POSITIVE, SHARES, tunable

#: Learning-rate schedules (see :func:`auvjax.tune.optim.make_schedule`).
SCHEDULES = ("constant", "cosine", "warmup_cosine", "exponential")

_AUTO = "auto"

#: Keys added after tuning folders were first written: left out of :meth:`TuneConfig.canonical`
#: at their default, so a run started without them still resumes.
_LATER_KEYS = {("train", "smooth_limits"): False}

#: Section -> key -> default (``None``: required or derived). Unknown keys are errors.
SECTIONS: dict[str, dict[str, Any]] = {
    "": {"scenario": "paper", "set": [], "law": "pndsc", "feedback": "state", "x64": True, "integrator": "rk4"},
    "train": {
        "duration": None,  # s; default the scenario's
        "dt": None,  # s; default the scenario's
        "seeds": None,
        "topologies": None,
        "perturb": {},
        "iterations": 20,
        "chunk": 0,  # 0: round(sqrt(n_steps)); -1: plain scan (no checkpointing)
        "checkpoint_every": 5,
        "keep_checkpoints": 2,
        "smooth_limits": False,  # train on the smooth surrogate of the thruster limits (auvjax.tune.smooth)
    },
    "gains": {"tune": ["k1", "k2", "xi_gain", "Gamma", "kappa", "gamma_filter"], "share": "fleet"},
    "cost": {
        "tail_window": 20.0,
        "transient_power": 2.0,
        "w_tail": 1.0,
        "w_energy": 0.0,
        "w_transient": 0.0,
        "scale_tail": _AUTO,
        "scale_energy": _AUTO,
        "scale_transient": _AUTO,
    },
    "optimizer": {
        "name": "adam",
        "learning_rate": 0.05,
        "schedule": "cosine",
        "clip_norm": 1.0,
        "warmup_steps": 0,
        "final_fraction": 0.1,
        "decay_rate": 0.95,
        "options": {},
    },
    "validation": {
        "seeds": None,
        "duration": None,  # s; default the scenario's
        "save_points": 1000,
        "min_cost_improvement": 0.05,
        "max_energy_ratio": 1.0,
    },
    "report": {"memory_compare": True},
}


__all__ = ["SECTIONS", "ConfigError", "TuneConfig", "config_from_dict", "load_config"]


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    """A checked configuration. ``values[section][key]`` holds every setting (defaults filled in).

    Attributes:
      path: the TOML file (``None`` when built from a dict).
      values: ``{"": {...}, "train": {...}, ...}`` as in :data:`SECTIONS`.
      run: the checked run settings (:class:`~auvjax.experiment.RunSpec`: the scenario, loaded once).
    """

    path: Path | None
    values: dict[str, dict[str, Any]]
    run: RunSpec | None = dataclasses.field(default=None, compare=False, repr=False)

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.values[section]

    def canonical(self) -> str:
        """A canonical JSON text of the settings (what ``--resume`` compares)."""
        values = {section: dict(keys) for section, keys in self.values.items()}
        for (section, key), default in _LATER_KEYS.items():
            if values[section].get(key, default) == default:
                values[section].pop(key, None)
        return json.dumps(values, sort_keys=True)


def load_config(path: str | Path) -> TuneConfig:
    """Read and check a TOML configuration file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"tuning config {str(path)!r} does not exist (give a TOML file, e.g. sweeps/tune/paper.toml)")
    try:
        raw = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
    return config_from_dict(raw, base_dir=path.parent, path=path)


def config_from_dict(raw: dict[str, Any], base_dir: Path | None = None, path: Path | None = None) -> TuneConfig:
    """Check a parsed configuration and fill in the defaults (raises :class:`ConfigError`)."""
    problems: list[str] = []
    values: dict[str, dict[str, Any]] = {}
    raw = take_kind(raw, "tune", path, ConfigError)  # kind = "tune", or the command for another kind
    top = {k: v for k, v in raw.items() if not isinstance(v, dict) or k not in SECTIONS}
    for name, defaults in SECTIONS.items():
        given = top if name == "" else raw.get(name, {})
        if not isinstance(given, dict):
            problems.append(f"[{name}] must be a table")
            given = {}
        unknown = sorted(set(given) - set(defaults))
        if unknown:
            where = f"[{name}]" if name else "the top level"
            problems.append(f"unknown key(s) {unknown} in {where}; valid keys: {sorted(defaults)}")
        values[name] = {k: given.get(k, d) for k, d in defaults.items()}
    run = None
    if not problems:
        run = _run_spec(values, problems, base_dir)
        _check(values, problems)
    if problems:
        where = f"{path}: " if path else ""
        raise ConfigError(f"{where}invalid tuning config: " + "; ".join(problems))
    return TuneConfig(path, values, run)


def _run_spec(v: dict[str, dict[str, Any]], problems: list[str], base_dir: Path | None) -> RunSpec | None:
    """The run settings through the one schema; the scenario path is stored resolved (``--resume`` compares it)."""
    top, train = v[""], v["train"]
    try:
        run = parse_run_spec(
            {**top, "duration": train["duration"], "dt": train["dt"]},
            names={"duration": "[train] duration", "dt": "[train] dt"},
            base=base_dir,
        )
    except ConfigError as exc:
        problems.append(str(exc))
        return None
    if run.source != "paper" and Path(run.source).is_file():  # a shipped name (thrust_limited) stays a name
        top["scenario"] = str(Path(run.source).resolve())
    return run


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check(v: dict[str, dict[str, Any]], problems: list[str]) -> None:
    top, train, gains, cost, opt, val = (v[s] for s in ("", "train", "gains", "cost", "optimizer", "validation"))

    def need(cond: bool, msg: str) -> None:
        if not cond:
            problems.append(msg)

    # Seeds: integers, no repeats, training and held-out disjoint.
    def seeds(section: str, d: dict) -> set[int]:
        s = d["seeds"]
        if (
            not isinstance(s, list)
            or not s
            or not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**32 for x in s)
        ):
            problems.append(
                f"[{section}] seeds must be a non-empty list of integers in [0, 2^32), e.g. seeds = [0, 1, 2, 3]"
            )
            return set()
        if len(set(s)) != len(s):
            problems.append(f"[{section}] seeds has repeated values")
        return set(s)

    overlap = sorted(seeds("train", train) & seeds("validation", val))
    need(not overlap, f"[validation] seeds must be held out: {overlap} are also training seeds")

    # Train (duration and dt: the run spec).
    for key, low in (("iterations", 1), ("checkpoint_every", 1), ("keep_checkpoints", 1), ("chunk", -1)):
        x = train[key]
        need(isinstance(x, int) and not isinstance(x, bool) and x >= low, f"[train] {key} must be an integer >= {low}")
    need(isinstance(train["smooth_limits"], bool), "[train] smooth_limits must be true or false")
    topo = train["topologies"]
    if topo is not None:
        try:
            arr = np.asarray(topo, float)
            ok = arr.ndim == 3 and arr.shape[1] == arr.shape[2] and arr.shape[0] >= 1
        except (TypeError, ValueError):
            ok = False
        need(ok, "[train] topologies must be a list of square adjacency matrices (N x N each)")

    perturb = train["perturb"]
    if not isinstance(perturb, dict):
        problems.append("[train] perturb must be a table, e.g. perturb = { Gamma = [1.0, 1.5] }")
    else:
        for name, factors in perturb.items():
            if name not in POSITIVE:
                problems.append(f"[train] perturb: {name!r} is not a positive gain; use one of {list(POSITIVE)}")
            elif not (isinstance(factors, list) and factors and all(_is_number(f) and f > 0 for f in factors)):
                problems.append(f"[train] perturb.{name} must be a list of factors > 0")
            elif 1.0 not in factors or len(set(factors)) != len(factors):
                problems.append(f"[train] perturb.{name} must contain 1.0 (the nominal gain) and no repeats")

    # Gains.
    tune = gains["tune"]
    if not isinstance(tune, list) or not tune or not all(isinstance(n, str) for n in tune):
        problems.append(f"[gains] tune must be a non-empty list of gain names from {list(tunable())}")
    else:
        bad = [n for n in tune if n not in tunable()]
        need(not bad, f"[gains] tune: unknown gain(s) {bad}; tunable gains are {list(tunable())}")
        need(len(set(tune)) == len(tune), "[gains] tune has repeated names")
        obs = [n for n in tune if n.endswith("_observer")]
        need(not obs or top["feedback"] == "output", f'[gains] {obs} act only with feedback = "output"')
    need(gains["share"] in SHARES, f"[gains] share must be one of {list(SHARES)}")

    # Cost.
    need(
        _is_number(cost["tail_window"]) and cost["tail_window"] > 0, "[cost] tail_window must be a number > 0 (seconds)"
    )
    need(
        _is_number(cost["transient_power"]) and cost["transient_power"] >= 2,
        "[cost] transient_power must be a number >= 2",
    )
    weights = [cost[k] for k in ("w_tail", "w_energy", "w_transient")]
    if all(_is_number(w) and w >= 0 for w in weights):
        need(sum(weights) > 0, "[cost] at least one of w_tail, w_energy, w_transient must be > 0")
    else:
        problems.append("[cost] w_tail, w_energy and w_transient must be numbers >= 0")
    for key in ("scale_tail", "scale_energy", "scale_transient"):
        x = cost[key]
        need(x == _AUTO or (_is_number(x) and x > 0), f'[cost] {key} must be a number > 0 or "auto"')

    # Optimizer.
    name = opt["name"]
    fn = getattr(optax, name, None) if isinstance(name, str) and not name.startswith("_") else None
    need(callable(fn), f'[optimizer] name {name!r} is not an optax optimizer (e.g. "adam", "adamw", "sgd", "lion")')
    need(
        _is_number(opt["learning_rate"]) and opt["learning_rate"] > 0, "[optimizer] learning_rate must be a number > 0"
    )
    need(opt["schedule"] in SCHEDULES, f"[optimizer] schedule must be one of {list(SCHEDULES)}")
    need(
        _is_number(opt["clip_norm"]) and opt["clip_norm"] >= 0,
        "[optimizer] clip_norm must be a number >= 0 (0: no clipping)",
    )
    need(
        isinstance(opt["warmup_steps"], int) and opt["warmup_steps"] >= 0,
        "[optimizer] warmup_steps must be an integer >= 0",
    )
    need(
        _is_number(opt["final_fraction"]) and 0 <= opt["final_fraction"] <= 1,
        "[optimizer] final_fraction must lie in [0, 1]",
    )
    need(_is_number(opt["decay_rate"]) and 0 < opt["decay_rate"] <= 1, "[optimizer] decay_rate must lie in (0, 1]")
    need(
        isinstance(opt["options"], dict),
        "[optimizer] options must be a table of keyword arguments for the optax optimizer",
    )

    # Validation.
    x = val["duration"]
    need(x is None or (_is_number(x) and x > 0), "[validation] duration must be a number > 0 (seconds)")
    need(
        isinstance(val["save_points"], int) and val["save_points"] >= 1,
        "[validation] save_points must be an integer >= 1",
    )
    need(
        _is_number(val["min_cost_improvement"]) and val["min_cost_improvement"] < 1,
        "[validation] min_cost_improvement must be a number < 1 (a fraction)",
    )
    need(
        _is_number(val["max_energy_ratio"]) and val["max_energy_ratio"] > 0,
        "[validation] max_energy_ratio must be a number > 0",
    )
    need(isinstance(v["report"]["memory_compare"], bool), "[report] memory_compare must be true or false")
