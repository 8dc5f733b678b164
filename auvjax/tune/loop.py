"""The optimiser loop of ``auvjax tune``: progress, checkpoints, resume, then validation.

:func:`tune` runs ``[train] iterations`` optimiser steps on the batch objective
(:mod:`auvjax.tune.objective`), printing one line per iteration (cost, gradient norm,
diverged runs, gains) and writing a checkpoint every ``checkpoint_every`` iterations and at
the end. With ``resume=True`` it continues from the newest checkpoint in ``out``: the
optimiser state, ``theta``, the cost scales and the history are restored bit for bit and
the same compiled functions run, so the resumed trajectory equals an uninterrupted one.
When the iterations are done it validates the best training gains against the initial
(paper) gains on held-out seeds (:mod:`auvjax.tune.validate`) and writes the report.

With ``[train] minibatch`` every iteration trains on its own draw of seeds
(:meth:`~auvjax.tune.problem.Problem.keys_at`, a function of the iteration alone, so a
resumed run draws the same). With ``[stop] patience`` the monitor cost (the objective on
``[stop] seeds``, forward only) is evaluated every ``every`` iterations and recorded in the
history; the run ends at a plateau of it (:func:`plateau`), ``[train] iterations`` being the
cap, and the gains of the lowest monitor cost are validated.

The output folder follows :mod:`auvjax.runfolder`: locked while a run writes (a second
``auvjax tune`` on it exits 2 naming it), refused when it holds a run of another config
(unless ``force``, which removes only what a tuning run writes), every file written
atomically, an ``OSError`` in one line saying how to continue. A finished folder is read by
``resume=True`` and never rewritten; without ``resume`` it is refused.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import resource
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .. import _io
from ..runfolder import FolderKind, identity_of
from .checkpoint import latest_checkpoint, load_checkpoint, repair_pointer, save_checkpoint
from .config import ConfigError, TuneConfig
from .cost import PART_NAMES, coefficients
from .gains import gains_from_theta
from .objective import compile_value_and_grad, evaluate, grad_norm
from .optim import make_optimizer
from .problem import Problem, make_problem, monitor_batch


@dataclasses.dataclass
class TuneRun:
    """What a call of :func:`tune` produced.

    Attributes:
      out: the output folder; finished: all iterations are done (else stopped early).
      history: one dict per iteration (see :func:`_entry`); theta: the current ``theta``.
      scales: the cost scales; best: the history entry whose gains are validated.
      memory: compiled memory of the gradient (bytes) and the process's peak RSS.
      timing: wall-clock seconds (compile, iterations, validation).
      validation: the validation summary (``None`` when stopped early or skipped).
    """

    out: Path
    finished: bool
    history: list[dict[str, Any]]
    theta: dict[str, np.ndarray]
    scales: list[float]
    best: dict[str, Any] | None
    memory: dict[str, Any]
    timing: dict[str, float]
    validation: dict[str, Any] | None = None
    stopped: dict[str, Any] | None = None


def _tolist(tree: dict[str, Any]) -> dict[str, Any]:
    return {k: np.asarray(v, np.float64).tolist() for k, v in tree.items()}


def format_gains(gains: dict[str, Any]) -> str:
    """``k1 5 5 5 | Gamma 1e+04 ...``; per-follower gains show their mean over followers."""
    out = []
    for name, value in gains.items():
        v = np.asarray(value, float)
        if v.ndim == 2 or (v.ndim == 1 and v.shape[0] != 3):
            v, name = v.mean(axis=0), f"{name}(mean)"
        out.append(f"{name} " + " ".join(f"{x:.4g}" for x in np.atleast_1d(v)))
    return " | ".join(out)


def _entry(it: int, theta, value, aux, grad, wall: float) -> dict[str, Any]:
    ok = np.asarray(aux["ok"])
    parts = {n: np.asarray(p) for n, p in zip(PART_NAMES, aux["parts"], strict=True)}
    return {
        "iteration": it,
        "cost": float(value),
        "grad_norm": float(grad_norm(grad)),
        "n_diverged": int(aux["n_diverged"]),
        "parts": {n: float(p[ok].mean()) if ok.any() else None for n, p in parts.items()},
        "e_tail_max": float(np.asarray(aux["metrics"]["e_tail_max"])[ok].mean()) if ok.any() else None,
        "theta": _tolist(theta),
        "gains": _tolist(gains_from_theta(theta)),
        "wall_s": wall,
    }


def _limits_note(problem: Problem) -> str:
    """``, thruster limits ...`` for the start line (empty with the ideal actuator)."""
    from ..thrusters import Thrusters
    from .smooth import SmoothThrusters

    act = problem.cfg.actuator
    if not isinstance(act, Thrusters):
        return ""
    how = "smoothed for training" if isinstance(act, SmoothThrusters) else "exact"
    return f", thruster limits on ({how}, anti-windup {'on' if act.anti_windup else 'off'})"


def _resolve_scales(config: TuneConfig, problem: Problem, theta) -> list[float]:
    """The cost scales; ``"auto"`` ones are the parts of the initial gains (mean over the batch)."""
    cost = config["cost"]
    keys = ("scale_tail", "scale_energy", "scale_transient")
    weights = [cost[w] for w in ("w_tail", "w_energy", "w_transient")]
    if all(cost[k] != "auto" for k in keys):
        return [float(cost[k]) for k in keys]
    ones = coefficients((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))
    _, aux = evaluate(
        theta,
        problem.params,
        problem.keys,
        problem.adjacency,
        problem.multipliers,
        ones,
        cfg=problem.cfg,
        spec=problem.spec,
        chunk=None,
        **({"dt": problem.dt_split} if problem.dt_split is not None else {}),
    )
    ok = np.asarray(aux["ok"])
    scales = []
    for key, w, part, name in zip(keys, weights, aux["parts"], PART_NAMES, strict=True):
        if cost[key] != "auto":
            scales.append(float(cost[key]))
            continue
        value = float(np.asarray(part)[ok].mean()) if ok.any() else float("nan")
        if not (np.isfinite(value) and value > 0):
            if w > 0:
                raise ConfigError(
                    f'[cost] {key} = "auto" failed: the initial gains give {name} = {value} on the training seeds; set {key}'
                )
            value = 1.0
        scales.append(value)
    return scales


def _batch(problem: Problem, theta, coef, keys=None) -> tuple:
    """The array arguments of the cost and its gradient (:mod:`auvjax.tune.objective`), in order."""
    keys = problem.keys if keys is None else keys
    return theta, problem.params, keys, problem.adjacency, problem.multipliers, coef


def _static(problem: Problem, chunk: int | None) -> dict[str, Any]:
    """Their static arguments; ``chunk=None``: one plain ``lax.scan``."""
    out = {"cfg": problem.cfg, "spec": problem.spec, "chunk": chunk}
    out |= {"objective": problem.objective} if problem.objective != ("mean",) else {}
    return out | ({"dt": problem.dt_split} if problem.dt_split is not None else {})  # a dt perturbation


def plateau(history: list[dict[str, Any]], patience: int, min_improvement: float) -> bool:
    """Whether the monitor cost has plateaued: its last ``patience`` evaluations each failed to
    lower the reference (the best cost that was a relative ``min_improvement`` below the one
    before) by ``min_improvement``. A monitor cost with a diverged run counts as no improvement."""
    if patience <= 0:
        return False
    ref, since = float("inf"), 0
    for h in history:
        m = h.get("monitor_cost")
        if m is None:
            continue
        m = float(m) if h.get("monitor_diverged", 0) == 0 else float("inf")
        if m < ref * (1.0 - min_improvement):
            ref, since = m, 0
        else:
            since += 1
    return since >= patience


def _monitor(problem: Problem, theta, coef, batch) -> tuple[float, int]:
    """The objective on the monitor seeds (forward) and its diverged runs."""
    keys, adjacency, multipliers = batch
    value, aux = evaluate(theta, problem.params, keys, adjacency, multipliers, coef, **_static(problem, None))
    return float(value), int(aux["n_diverged"])


def _memory(compiled, problem: Problem, theta, coef, compare: bool, mode: str = "reverse") -> dict[str, Any]:
    def stats(c) -> dict[str, int] | None:
        m = c.memory_analysis()
        if m is None:
            return None
        return {
            "temp_bytes": int(m.temp_size_in_bytes),
            "argument_bytes": int(m.argument_size_in_bytes),
            "output_bytes": int(m.output_size_in_bytes),
        }

    out: dict[str, Any] = {
        "n_steps": problem.cfg.n_steps,
        "chunk": problem.chunk,
        "batch": problem.batch_size,
        "grad": stats(compiled),
    }
    out["gradient"] = mode
    if compare and problem.chunk is not None and mode == "reverse":
        plain = compile_value_and_grad(*_batch(problem, theta, coef), **_static(problem, None))
        out["grad_plain"] = stats(plain)
    return out


def _peak_rss_bytes() -> int:
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024  # Linux: KiB


#: The folder rules of a tuning run (:mod:`auvjax.runfolder`): ``tune.json`` holds the
#: config's identity and whether the run is finished (a folder of an older auvjax has only
#: ``config.json``, still resumed).
FOLDER = FolderKind(
    "tuning run",
    "tune.json",
    "auvjax-tune/1",
    (
        "tune.json",
        "config.json",
        "config.toml",
        "checkpoints",
        "history.json",
        "tuned_gains.json",
        "tuned_scenario.json",
        "validation",
        "validation.json",
        "report.md",
        "*.png",
    ),
    error=ConfigError,
)


def tune(
    config: TuneConfig,
    out: str | Path,
    *,
    resume: bool = False,
    force: bool = False,
    stop_after: int | None = None,
    validate: bool = True,
    log: Callable[[str], None] = print,
) -> TuneRun:
    """Run (or continue) the tuning described by ``config``, writing into ``out``.

    Args:
      config: a checked configuration (:func:`auvjax.tune.config.load_config`).
      out: output folder: ``tune.json``, ``config.json``, ``checkpoints/``, ``history.json``,
        ``tuned_gains.json``, ``tuned_scenario.json``, the validation, plots and ``report.md``.
        It is locked while the run writes, and refused when it holds a run of another config.
      resume: continue from the newest checkpoint in ``out`` (the config must be the same);
        on a finished folder, read its result and rewrite nothing.
      force: discard what ``out`` holds (only the files a tuning run writes) and start afresh.
      stop_after: do at most this many iterations in this call (then stop with a
        checkpoint, as an interrupted run would), e.g. for tests.
      validate: run the held-out validation and write the report when finished.
      log: where progress lines go.
    """
    out = Path(out)
    FOLDER.check_path(out)
    if resume and force:
        raise ConfigError("give --resume (continue the run in --out) or --force (discard it), not both")
    if not force:  # every refusal before the lock and before anything computes: a refusal touches nothing
        _check_folder(out, config, resume, force, lambda _: None, dry=True)
    problem = make_problem(config)
    with FOLDER.os_errors(lambda: _resumes(out)), FOLDER.lock(out):
        state = _check_folder(out, config, resume, force, log)
        if state == "finished":
            stored = _stored_run(out, validate, log)
            if stored is not None:
                return stored
        return _tune(config, problem, out, state != "fresh", stop_after, validate, log)


def _recorded_config(out: Path) -> dict[str, Any] | None:
    """The config a folder without a usable ``tune.json`` was started with (checkpoint, else config.json)."""
    path = latest_checkpoint(out / "checkpoints")
    sources = ([path / "state.json"] if path is not None else []) + [out / "config.json"]
    for source in sources:
        try:
            data = json.loads(source.read_bytes())
        except (OSError, ValueError):
            continue
        if isinstance(data, dict):
            return data.get("config", data) if source.name == "state.json" else data
    return None


def _check_folder(out: Path, config: TuneConfig, resume: bool, force: bool, log, dry: bool = False) -> str:
    """``"fresh"``, ``"resume"`` or ``"finished"``; refuse what may not be done with ``out``.
    ``dry``: the refusals only, writing nothing (before the folder is locked)."""
    record = json.loads(config.canonical())
    identity = identity_of(record)
    manifest, problem = FOLDER.load(out)
    if force:
        FOLDER.clear(out)
        return "fresh"
    if manifest is None and (recorded := _recorded_config(out)) is not None:
        if problem:
            log(f"{problem}: its config is read from the run it holds")
        manifest = {"identity": identity_of(recorded)}
    elif manifest is None and not problem:
        FOLDER.refuse_foreign(out)
    what = "a tuning run of another config (the config differs from the one it was started with)"
    FOLDER.refuse_other(out, manifest, identity, what)
    notes: list[str] = []
    found = latest_checkpoint(out / "checkpoints", notes)
    checkpointed = found is not None
    if resume and not checkpointed:
        if notes:
            raise ConfigError(
                f"nothing to resume in {str(out)!r}: no intact checkpoint ({'; '.join(notes)}); "
                "run without --resume to start afresh"
            )
        raise ConfigError(f"nothing to resume in {str(out)!r}: no checkpoint there (run without --resume first)")
    finished = checkpointed and (manifest or {}).get("status") == "complete"
    if resume and dry:
        return "finished" if finished else "resume"
    if resume:
        for note in notes:  # a damaged pointer or checkpoint: the newest intact one is resumed, then pointed at
            log(f"{note}: resuming from {found}")
        repair_pointer(out / "checkpoints", found)
        if problem:  # a damaged tune.json: rebuilt from the config the checkpoints hold (the same identity)
            FOLDER.write(out, {"identity": identity, "status": "running", "created": _now(), "config": record})
            log(f"rebuilt {out / FOLDER.manifest} from the checkpoints")
        return "finished" if finished else "resume"
    if finished:
        raise ConfigError(
            f"{str(out)!r} holds this tuning run, finished (nothing rewritten); pass --resume to read its result, "
            "--force to start afresh, or choose another --out"
        )
    if checkpointed:
        raise ConfigError(
            f"{str(out)!r} already holds a tuning run; pass --resume to continue it, --force to start afresh, "
            "or choose another --out"
        )
    return "fresh"


def _resumes(out: Path) -> str:
    """What to do after an ``OSError``: rerun, with ``--resume`` once there is a checkpoint."""
    try:
        path = latest_checkpoint(out / "checkpoints")
    except ConfigError:
        path = None
    if path is None:
        return "run the same command again"
    return f"run the same command with --resume: it continues from {path.name}"


#: What a finished run has written, beside ``history.json``: the gains, and with the
#: validation its summary, plots and report (a missing or damaged one is rebuilt).
FINISHED = ("tuned_gains.json", "tuned_scenario.json")
VALIDATED = ("validation.json", "tune_history.png", "tune_validation.png", "report.md")


def _damaged(path: Path) -> bool:
    """Whether a finished run's output file is missing, empty, unreadable JSON or a PNG cut short."""
    try:
        data = path.read_bytes()
        if path.suffix == ".json":
            json.loads(data)
    except (OSError, ValueError):
        return True
    return not data or (path.suffix == ".png" and not data.endswith(b"IEND\xaeB`\x82"))


def _stored_run(out: Path, validate: bool, log) -> TuneRun | None:
    """The result of the finished run in ``out``, read (``None``: not all there, so the last
    stage is redone from the last checkpoint, bit for bit: the validation sweeps are stored)."""
    damaged = [name for name in ("history.json", *FINISHED, *(VALIDATED if validate else ())) if _damaged(out / name)]
    try:
        stored = json.loads((out / "history.json").read_bytes())
        validation = json.loads((out / "validation.json").read_bytes()) if validate else None
        entries = stored["history"] + [stored["final"]]
        best = next(e for e in entries if e["iteration"] == stored["best_iteration"])
        theta = {k: np.asarray(v) for k, v in stored["final"]["theta"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError, StopIteration):
        damaged = damaged or ["history.json"]
    if damaged:
        log(f"{', '.join(damaged)} in {out}: missing or damaged; rebuilt from the last checkpoint")
        return None
    verdict = "" if validation is None else f"; validation {'PASS' if validation.get('passed') else 'FAIL'}"
    log(
        f"{out}: already complete (nothing rewritten): best training cost {best['cost']:.6g} "
        f"at iteration {best['iteration']}{verdict}"
    )
    return TuneRun(out, True, stored["history"], theta, stored["scales"], best, {}, {}, validation)


def _tune(config: TuneConfig, problem: Problem, out: Path, resume: bool, stop_after, validate, log) -> TuneRun:
    t_start = time.perf_counter()
    ckpt_root = out / "checkpoints"
    if not resume:
        record = json.loads(config.canonical())
        FOLDER.write(out, {"identity": identity_of(record), "status": "running", "created": _now(), "config": record})
        _write_json(out / "config.json", record)
        if config.path is not None:
            _io.write_bytes_atomic(out / "config.toml", config.path.read_bytes())
    FOLDER.remove_stale(out, "checkpoints")

    train = config["train"]
    iterations = int(train["iterations"])
    stop = config["stop"]
    patience, min_imp, every = int(stop["patience"]), float(stop["min_improvement"]), int(stop["every"])
    monitor_batch_ = monitor_batch(problem, stop["seeds"]) if patience else None
    optimizer = make_optimizer(config["optimizer"], iterations)
    theta = {k: jnp.asarray(v, problem.params.gains.k1.dtype) for k, v in problem.theta0.items()}
    opt_state = optimizer.init(theta)
    history: list[dict[str, Any]] = []
    elapsed_before = 0.0
    if resume:
        path = latest_checkpoint(ckpt_root)
        trees, meta = load_checkpoint(path, {"theta": theta, "opt_state": opt_state})
        theta, opt_state = {k: trees["theta"][k] for k in problem.theta0}, trees["opt_state"]
        scales, history, start = meta["scales"], meta["history"], int(meta["iteration"])
        elapsed_before = float(meta.get("elapsed_s", 0.0))
        log(f"resumed from {path} at iteration {start}/{iterations}")
    else:
        scales, start = _resolve_scales(config, problem, theta), 0
    weights = tuple(float(config["cost"][w]) for w in ("w_tail", "w_energy", "w_transient"))
    coef = coefficients(weights, tuple(scales))

    t0 = time.perf_counter()
    mode = config["train"]["gradient"]
    compiled = compile_value_and_grad(
        *_batch(problem, theta, coef),
        **_static(problem, problem.chunk),
        **({"mode": mode} if mode != "reverse" else {}),
    )
    draws = (
        f", {problem.minibatch} seeds drawn per iteration from a pool of {len(problem.pool)}"
        if problem.minibatch
        else ""
    )
    objective = "" if problem.objective == ("mean",) else f", objective {config['train']['objective']}"
    if problem.dt_split is not None:
        split = problem.dt_split
        objective += ", dt x " + " / ".join(
            f"{f:g} ({c.n_steps} steps)" for f, c in zip(split.factors, split.cfgs, strict=True)
        )
    compile_s = time.perf_counter() - t0
    update = jax.jit(optimizer.update)
    log(
        f"tuning {', '.join(theta)} ({config['gains']['share']}) on {problem.batch_size} runs x {problem.cfg.n_steps} steps "
        f"of {problem.cfg.dt:g} s, {'chunk ' + str(problem.chunk) if mode == 'reverse' else 'forward-mode gradient'}{draws}{objective}{_limits_note(problem)}; scales {', '.join(f'{s:.4g}' for s in scales)}; compiled in {compile_s:.1f} s"
    )

    # (iteration, theta, opt_state, history) changes in one assignment, so an interrupt
    # (Ctrl-C) always finds a consistent state to checkpoint.
    current = (start, theta, opt_state, history)

    def checkpoint(state, elapsed: float) -> None:
        next_it, th, st, hist = state
        meta = {"scales": scales, "history": hist, "elapsed_s": elapsed, "config": json.loads(config.canonical())}
        save_checkpoint(ckpt_root, next_it, {"theta": th, "opt_state": st}, meta, keep=int(train["keep_checkpoints"]))

    done_now = 0
    saved_at = start
    loop_t0 = time.perf_counter()
    try:
        while (
            current[0] < iterations
            and not plateau(current[3], patience, min_imp)
            and (stop_after is None or done_now < stop_after)
        ):
            it, theta, opt_state, history = current
            t_it = time.perf_counter()
            (value, aux), grad = compiled(*_batch(problem, theta, coef, problem.keys_at(it)))
            updates, new_state = update(grad, opt_state, theta)
            entry = _entry(it, theta, value, aux, grad, 0.0)
            if problem.minibatch:
                entry["seeds"] = sorted(set(problem.seeds_at(it).tolist()))
            if patience and it % every == 0:
                entry["monitor_cost"], entry["monitor_diverged"] = _monitor(problem, theta, coef, monitor_batch_)
            new_theta = optax.apply_updates(theta, updates)
            new_theta = {k: new_theta[k] for k in problem.theta0}  # the config's order (pytrees sort dict keys)
            jax.block_until_ready(new_theta)
            entry["wall_s"] = time.perf_counter() - t_it
            current = (it + 1, new_theta, new_state, history + [entry])
            done_now += 1
            mon = f"  monitor {entry['monitor_cost']:.6g}" if entry.get("monitor_cost") is not None else ""
            log(
                f"iter {it + 1:4d}/{iterations}  cost {entry['cost']:.6g}{mon}  |grad| {entry['grad_norm']:.3g}  "
                f"diverged {entry['n_diverged']}/{problem.batch_size}  {format_gains(entry['gains'])}  ({entry['wall_s']:.1f} s)"
            )
            n = current[0]
            if (
                n % int(train["checkpoint_every"]) == 0
                or n == iterations
                or plateau(current[3], patience, min_imp)
                or (stop_after is not None and done_now == stop_after)
            ):
                checkpoint(current, elapsed_before + time.perf_counter() - t_start)
                saved_at = n
    except KeyboardInterrupt:
        if current[0] > saved_at:
            checkpoint(current, elapsed_before + time.perf_counter() - t_start)
            log(f"interrupted: checkpoint written at iteration {current[0]}; continue with --resume")
        raise
    it, theta, opt_state, history = current
    loop_s = time.perf_counter() - loop_t0
    plateaued = plateau(history, patience, min_imp)
    finished = it >= iterations or plateaued
    theta_np = {k: np.asarray(v) for k, v in theta.items()}
    memory = _memory(
        compiled, problem, theta, coef, compare=bool(config["report"]["memory_compare"]) and finished, mode=mode
    )
    timing = {"compile_s": compile_s, "iterations_s": loop_s, "iterations_run": done_now}
    run = TuneRun(out, finished, history, theta_np, list(scales), None, memory, timing)
    run.stopped = (
        {"by": "plateau", "iteration": it, "patience": patience, "min_improvement": min_imp, "every": every}
        if plateaued
        else {"by": "cap", "iteration": it, "patience": patience, "min_improvement": min_imp, "every": every}
    )
    if not run.finished:
        log(f"stopped after iteration {it}/{iterations}; continue with --resume")
        memory["peak_rss_bytes"] = _peak_rss_bytes()
        return run

    # The gains after the last step have no cost yet: evaluate them, then keep the best.
    value, aux = evaluate(*_batch(problem, theta, coef, problem.keys_at(it)), **_static(problem, None))
    final = _entry(it, theta, value, aux, {k: jnp.zeros(()) for k in theta}, 0.0)
    final["grad_norm"] = None
    if patience:
        final["monitor_cost"], final["monitor_diverged"] = _monitor(problem, theta, coef, monitor_batch_)
        candidates = [
            e for e in history + [final] if e.get("monitor_cost") is not None and e.get("monitor_diverged", 0) == 0
        ] or [final]
        run.best = min(candidates, key=lambda e: e["monitor_cost"])
    else:
        candidates = [e for e in history + [final] if e["n_diverged"] == 0] or [final]
        run.best = min(candidates, key=lambda e: e["cost"])
    from .report import write_gains

    _write_json(
        out / "history.json",
        {"scales": scales, "history": history, "final": final, "best_iteration": run.best["iteration"]}
        | ({"stopped": run.stopped} if patience else {}),
    )
    write_gains(out, problem, run.best)
    log(
        f"best training cost {run.best['cost']:.6g} at iteration {run.best['iteration']} (initial {history[0]['cost'] if history else float('nan'):.6g})"
    )
    if validate:
        from .report import write_report
        from .validate import validate_gains

        t_val = time.perf_counter()
        theta_best = {k: np.asarray(v) for k, v in run.best["theta"].items()}
        run.validation = validate_gains(config, problem, problem.theta0, theta_best, coef, out, log=log)
        timing["validation_s"] = time.perf_counter() - t_val
        timing["total_s"] = elapsed_before + time.perf_counter() - t_start
        memory["peak_rss_bytes"] = _peak_rss_bytes()
        write_report(config, problem, run, log=log)
    else:
        timing["total_s"] = elapsed_before + time.perf_counter() - t_start
        memory["peak_rss_bytes"] = _peak_rss_bytes()
    manifest = FOLDER.load(out)[0] or {"identity": identity_of(json.loads(config.canonical()))}
    FOLDER.write(out, {**manifest, "status": "complete", "validated": validate, "finished": _now()})
    return run


def _write_json(path: Path, obj: Any) -> None:
    _io.write_json_atomic(path, obj, indent=1)


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
