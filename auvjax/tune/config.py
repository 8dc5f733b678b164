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

    [train]      duration, dt, seeds, pool, minibatch, draw_seed, objective, alpha, gradient,
                 topologies, perturb, iterations, chunk, checkpoint_every, keep_checkpoints,
                 smooth_limits
    [gains]      tune = [...names of auvjax.tune.gains.tunable()], share = "fleet" | "follower"
    [cost]       tail_window, transient_power, w_tail, w_energy, w_transient,
                 scale_tail, scale_energy, scale_transient  (a number, or "auto")
    [optimizer]  name, learning_rate, schedule, clip_norm, warmup_steps, final_fraction,
                 decay_rate, options = {...}
    [validation] seeds, duration, save_points, min_cost_improvement, max_energy_ratio
    [report]     memory_compare
    [stop]       patience, min_improvement, every, seeds

A list of seeds may also be written ``{ first = 1000, count = 128 }`` (seeds 1000 ... 1127).
``train.pool = N`` makes the training pool the seeds ``0 ... N-1`` (instead of ``train.seeds``,
which is then left out); ``train.minibatch = K`` draws ``K`` distinct seeds of the pool (or of
``train.seeds``) afresh for every iteration, with ``numpy.random.default_rng([draw_seed,
iteration])``, so the draws are reproducible from the config and a resumed run draws what an
uninterrupted one would (``0``, the default: every seed in every iteration, as before).
``train.objective`` combines the per-run costs of a batch: ``"mean"`` (the default), ``"cvar"``
(the mean of the worst ``ceil(alpha B)`` of the ``B`` runs, CVaR at level ``alpha``) or
``"worst"`` (per seed and topology, the worst run over the ``perturb`` set, then the mean over
seeds). ``[stop]`` with ``patience > 0`` ends the run when the monitor cost (the objective on
``[stop] seeds``, evaluated every ``every`` iterations, forward only) has not improved by a
relative ``min_improvement`` on its best for ``patience`` evaluations in a row;
``train.iterations`` is then the cap, and the gains validated are those of the lowest monitor cost.
``train.gradient``: ``"reverse"`` (the default: ``jax.value_and_grad`` with nested checkpointing,
``train.chunk``) or ``"forward"`` (one vectorised ``jvp`` per tuned number, no checkpointing,
memory constant in the horizon; equal to reverse mode to rounding, faster on CPU for a dozen
tuned numbers, see :func:`auvjax.tune.objective.forward_value_and_grad`).

``train.topologies`` is a list of adjacency matrices; default: the scenario's.
``train.perturb`` maps a positive gain to a list of factors that contains 1, e.g.
``perturb = { Gamma = [1.0, 1.5] }``: every run is repeated with the tuned gain times each
factor, so the gains are tuned for the nominal and the perturbed loops together (robust
tuning; validation then reports both). The training batch is seeds x topologies x the
product of the perturbation lists. ``perturb = { dt = [1.0, 1.5] }`` perturbs the step
(sampled-data robustness): factors of ``[train] dt``, the horizon the same in seconds, so
every factor must make ``[train] duration``, ``[validation] duration`` and ``[cost]
tail_window`` whole numbers of steps (the engine would round them otherwise); each factor's
runs are a compiled batch of their own (the step is a static of the loop), their costs reduced
with the others' as one batch. The communication delays and ``gains.td_steps`` stay in steps. ``train.smooth_limits = true`` (a scenario with thruster
limits, docs/model.md §16, e.g. ``scenario = "thrust_limited"``) trains on a smooth surrogate of the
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
from ..registry import feedbacks, ignored_gain, law_names
from .gains import POSITIVE, SHARES, tunable

#: Learning-rate schedules (see :func:`auvjax.tune.optim.make_schedule`).
SCHEDULES = ("constant", "cosine", "warmup_cosine", "exponential")

_AUTO = "auto"

#: Keys added after tuning folders were first written: left out of :meth:`TuneConfig.canonical`
#: at their default, so a run started without them still resumes.
_LATER_KEYS = {
    ("train", "smooth_limits"): False,
    ("train", "pool"): 0,
    ("train", "minibatch"): 0,
    ("train", "draw_seed"): 0,
    ("train", "objective"): "mean",
    ("train", "alpha"): 0.2,
    ("train", "gradient"): "reverse",
    ("stop", "patience"): 0,
    ("stop", "min_improvement"): 0.01,
    ("stop", "every"): 1,
    ("stop", "seeds"): None,
}

#: The ``train.perturb`` key of the step's factors (``perturb = { dt = [1.0, 1.5] }``).
DT_KEY = "dt"

#: How the per-run costs of a batch are combined (``train.objective``).
OBJECTIVES = ("mean", "cvar", "worst")
#: How the gradient is taken (``train.gradient``).
GRADIENTS = ("reverse", "forward")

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
        "pool": 0,  # N > 0: the training pool is seeds 0 ... N-1 (instead of seeds)
        "minibatch": 0,  # K > 0: K seeds drawn afresh from the pool each iteration
        "draw_seed": 0,  # the draws' seed: numpy.random.default_rng([draw_seed, iteration])
        "objective": "mean",  # mean | cvar | worst
        "alpha": 0.2,  # the CVaR level: the mean of the worst ceil(alpha B) runs
        "gradient": "reverse",  # reverse (checkpointed value_and_grad) | forward (vectorised jvp)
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
    "stop": {
        "patience": 0,  # 0: no stopping rule, run train.iterations
        "min_improvement": 0.01,  # relative improvement of the best monitor cost that counts
        "every": 1,  # iterations between monitor evaluations
        "seeds": None,  # the monitor seeds (disjoint from training and validation seeds)
    },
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
        if not values["stop"]:
            values.pop("stop")
        return json.dumps(values, sort_keys=True)

    def pool_seeds(self) -> list[int]:
        """The training seeds: ``train.seeds``, or ``0 ... pool-1``."""
        train = self["train"]
        return list(range(train["pool"])) if train["pool"] else list(train["seeds"])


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
        if run is not None:
            _check_dt(values, run, problems)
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


def _seed_range(s: Any) -> Any:
    """``{first = a, count = n}`` -> ``[a, ..., a + n - 1]``; anything else as given (checked by the caller)."""
    if isinstance(s, dict) and set(s) == {"first", "count"}:
        a, n = s["first"], s["count"]
        if all(isinstance(x, int) and not isinstance(x, bool) for x in (a, n)) and a >= 0 and 1 <= n and a + n <= 2**32:
            return list(range(a, a + n))
    return s


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check_dt(v: dict[str, dict[str, Any]], run: RunSpec, problems: list[str]) -> None:
    """Each ``perturb.dt`` factor must keep the horizons: ``[train]`` and ``[validation] duration``
    and ``[cost] tail_window`` whole numbers of its steps, as the nominal runs cover them
    (:func:`auvjax.core.n_steps_for` rounds to the nearest step, the tail starts at
    :meth:`CostSpec.tail_start`: a factor that is not whole steps would change them silently)."""
    from ..core import n_steps_for
    from ..scenario import horizon_problems
    from .cost import CostSpec

    perturb, tail, val = v["train"]["perturb"], v["cost"]["tail_window"], v["validation"]["duration"]
    factors = perturb.get(DT_KEY) if isinstance(perturb, dict) else None
    if not (isinstance(factors, list) and all(_is_number(f) and f > 0 for f in factors)):
        return  # none, or refused by _check
    if not (_is_number(tail) and tail > 0 and (val is None or (_is_number(val) and val > 0))):
        return
    dt, tail = run.dt, float(tail)
    val = val or float(run.scenario["time"]["duration"])
    horizons = (("[train] duration", run.n_steps * dt), ("[validation] duration", n_steps_for(val, dt) * dt))
    spec = CostSpec(tail_window=tail)
    found: list[str] = []
    for f in factors:
        if f == 1.0:
            continue
        step = f * dt
        where = f"[train] perturb.dt factor {f:g} (step {step:g} s)"
        for name, horizon in horizons:
            if tail > horizon:
                continue  # refused when the problem is built, naming the tail window
            late = horizon_problems(horizon, step, name, where)
            n, n_nominal = n_steps_for(horizon, step), round(horizon / dt)
            tail_s = (n - spec.tail_start(n, step)) * step
            tail_nominal = (n_nominal - spec.tail_start(n_nominal, dt)) * dt
            if late:
                found.append(late[0][1])
            elif not math.isclose(n * step, horizon, rel_tol=1e-9, abs_tol=0.0):
                found.append(
                    f"{where}: {name} {horizon:g} s is {horizon / step:.6g} steps, not a whole number (the runs "
                    f"would cover {n * step:g} s): use factors that divide it, or change {name}"
                )
            elif not math.isclose(tail_s, tail_nominal, rel_tol=1e-9, abs_tol=0.0):
                found.append(
                    f"{where}: [cost] tail_window {tail:g} s is {tail / step:.6g} steps, not a whole number (the "
                    f"tail would be {tail_s:g} s): use factors that divide it, or change [cost] tail_window"
                )
    problems.extend(dict.fromkeys(found))  # the tail's message once


def _check(v: dict[str, dict[str, Any]], problems: list[str]) -> None:
    top, train, gains, cost, opt, val = (v[s] for s in ("", "train", "gains", "cost", "optimizer", "validation"))

    def need(cond: bool, msg: str) -> None:
        if not cond:
            problems.append(msg)

    # Seeds: integers, no repeats, training, monitor and held-out disjoint.
    def seeds(section: str, d: dict) -> set[int]:
        s = d["seeds"] = _seed_range(d["seeds"])
        if (
            not isinstance(s, list)
            or not s
            or not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < 2**32 for x in s)
        ):
            problems.append(
                f"[{section}] seeds must be a non-empty list of integers in [0, 2^32), e.g. seeds = [0, 1, 2, 3], "
                "or a range { first = 0, count = 4 }"
            )
            return set()
        if len(set(s)) != len(s):
            problems.append(f"[{section}] seeds has repeated values")
        return set(s)

    pool = train["pool"]
    if not (isinstance(pool, int) and not isinstance(pool, bool) and 0 <= pool <= 2**32):
        problems.append("[train] pool must be an integer >= 0 (N: the training seeds are 0 ... N-1; 0: train.seeds)")
        pool = 0
    if pool and train["seeds"] is not None:
        problems.append("[train] give seeds or pool, not both (pool = N means seeds 0 ... N-1)")
        train_seeds = set()
    elif pool:
        train_seeds = set(range(pool))
    else:
        train_seeds = seeds("train", train)
    val_seeds = seeds("validation", val)
    overlap = sorted(train_seeds & val_seeds)
    need(not overlap, f"[validation] seeds must be held out: {overlap[:8]} are also training seeds")
    n_pool = len(train_seeds)
    mb = train["minibatch"]
    if not (isinstance(mb, int) and not isinstance(mb, bool) and mb >= 0):
        problems.append("[train] minibatch must be an integer >= 0 (seeds drawn per iteration; 0: all of them)")
    elif n_pool and mb > n_pool:
        problems.append(
            f"[train] minibatch ({mb}) is larger than the training pool ({n_pool} seeds): lower it or enlarge pool"
        )
    need(
        isinstance(train["draw_seed"], int) and not isinstance(train["draw_seed"], bool) and train["draw_seed"] >= 0,
        "[train] draw_seed must be an integer >= 0",
    )
    need(train["objective"] in OBJECTIVES, f"[train] objective must be one of {list(OBJECTIVES)}")
    need(train["gradient"] in GRADIENTS, f"[train] gradient must be one of {list(GRADIENTS)}")
    need(
        _is_number(train["alpha"]) and 0 < train["alpha"] <= 1,
        "[train] alpha must be a number in (0, 1] (the CVaR level: the worst fraction of runs averaged)",
    )
    if train["objective"] == "worst":
        need(
            bool(train["perturb"]),
            '[train] objective = "worst" needs a perturb set, e.g. perturb = { Gamma = [1.0, 1.5] }',
        )
    stop = v["stop"]
    for key, low in (("patience", 0), ("every", 1)):
        x = stop[key]
        need(isinstance(x, int) and not isinstance(x, bool) and x >= low, f"[stop] {key} must be an integer >= {low}")
    need(
        _is_number(stop["min_improvement"]) and 0 <= stop["min_improvement"] < 1,
        "[stop] min_improvement must be a number in [0, 1) (a relative improvement)",
    )
    if stop["seeds"] is not None or (isinstance(stop["patience"], int) and stop["patience"] > 0):
        if stop["seeds"] is None:
            problems.append(
                "[stop] patience > 0 needs seeds: the monitor seeds, e.g. seeds = { first = 5000, count = 32 }"
            )
        else:
            mon = seeds("stop", stop)
            both = sorted(mon & (train_seeds | val_seeds))
            need(not both, f"[stop] seeds must differ from the training and validation seeds: {both[:8]} are in both")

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
            if name != DT_KEY and name not in POSITIVE and not name.startswith("model."):
                problems.append(
                    f"[train] perturb: {name!r} is not a positive gain or a model coefficient; use one of "
                    f'{list(POSITIVE)}, "model.<field>" (e.g. "model.mass") or "{DT_KEY}" (the step)'
                )
            elif not (isinstance(factors, list) and factors and all(_is_number(f) and f > 0 for f in factors)):
                problems.append(f"[train] perturb.{name} must be a list of factors > 0")
            elif 1.0 not in factors or len(set(factors)) != len(factors):
                what = "step [train] dt" if name == DT_KEY else "gain"
                problems.append(f"[train] perturb.{name} must contain 1.0 (the nominal {what}) and no repeats")

    # Gains.
    tune = gains["tune"]
    if not isinstance(tune, list) or not tune or not all(isinstance(n, str) for n in tune):
        problems.append(f"[gains] tune must be a non-empty list of gain names from {list(tunable())}")
    else:
        bad = [n for n in tune if n not in tunable()]
        need(not bad, f"[gains] tune: unknown gain(s) {bad}; tunable gains are {list(tunable())}")
        need(len(set(tune)) == len(tune), "[gains] tune has repeated names")
        if not bad and top["law"] in law_names() and top["feedback"] in feedbacks(top["law"]):
            ignored = [why for n in tune if (why := ignored_gain(n, top["law"], top["feedback"]))]
            need(not ignored, f"[gains] tune: {ignored[0] if ignored else ''}; tune the gains of law {top['law']!r}")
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
