"""Running a sweep chunk by chunk: resumable, sharded over devices, split over processes.

Contract::

    run_sweep(sweep, out_dir, *, chunk_size=None, max_memory=DEFAULT_MEMORY, force=False,
              progress=False, log=None, merge_results=True) -> SweepRun

Each chunk is one call of :func:`auvjax.simulation.simulate_batch` (one compile per group,
reused by every chunk of it: all its chunks have the same shape), sharded along the batch
over the local devices, and is stored at once, atomically (:mod:`auvjax.sweep.store`). A
re-run of the same sweep into the same folder runs only the chunks whose files are missing,
with the chunk plan recorded in the manifest (and in every chunk file, so a lost manifest
is rebuilt from them), so the merged store is the same as an uninterrupted run's. A chunk
file that is damaged, truncated or another sweep's is named in one line and recomputed
(:func:`auvjax.sweep.store.check_chunk`); a finished folder with intact results is read,
never rewritten. Process 0 holds the folder's lock while it runs (:mod:`auvjax.runfolder`),
so a second sweep on a folder in use is refused at once, while the processes of one
distributed sweep share it. An ``OSError`` on a write (full disk, read-only, permissions)
ends in one :class:`~auvjax.sweep.store.StoreError` line that says what to free or change;
what is stored stays valid, and running the same command again resumes. With several JAX
processes (``jax.distributed.initialize`` done by the
caller, before JAX starts), chunk ``i`` is run by process ``i % P``, every process writes its
chunk files into the same folder, and process 0 merges once all have finished (a barrier).
A diverged run is stored with NaN metrics and ``diverged`` True; it never stops a chunk.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..sizes import format_bytes, machine_memory
from .manifest import (
    FOLDER,
    check_dir,
    clear_dir,
    new_manifest,
    read_manifest,
    read_sessions,
    write_manifest,
    write_session,
)
from .plan import (
    DEFAULT_MEMORY,
    Group,
    Plan,
    chunk_inputs,
    make_plan,
    plan_from_record,
    results_bytes,
    ring_capacity,
    sweep_edges,
)
from .rates import record_rate
from .spec import Sweep
from .store import (
    CHUNKS,
    RESULTS,
    check_chunk,
    check_results,
    chunk_attrs,
    chunk_path,
    merge,
    write_chunk,
)


@dataclasses.dataclass
class SweepRun:
    """What one call of :func:`run_sweep` did (this process)."""

    out_dir: Path
    plan: Plan
    chunks_run: int
    chunks_skipped: int
    wall_s: float
    compile_s: float
    run_steps: int
    results: Path | None

    @property
    def run_steps_per_s(self) -> float:
        return self.run_steps / self.wall_s if self.wall_s > 0 else math.nan


_COMPILE_EVENTS = (
    "/jax/core/compile/backend_compile_duration",
    "/jax/core/compile/jaxpr_to_mlir_module_duration",
    "/jax/core/compile/jaxpr_trace_duration",
)
_compile_seconds = [0.0]
_listening = [False]


def _count_compile(event: str, duration: float, **_: object) -> None:
    if event in _COMPILE_EVENTS:
        _compile_seconds[0] += duration


def _listen_compiles() -> None:
    """Sum JAX's tracing, lowering and XLA compile durations into ``_compile_seconds`` (once)."""
    import jax

    if not _listening[0]:
        jax.monitoring.register_event_duration_secs_listener(_count_compile)
        _listening[0] = True


def _compiles(fn) -> int:
    """Compiled variants of a jitted function (-1 when it does not say)."""
    size = getattr(fn, "_cache_size", None)
    return size() if callable(size) else -1


def _barrier(name: str) -> None:
    import jax

    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _prepare(sweep: Sweep, out_dir: Path, chunk_size, max_memory, force, n_dev, platform, say) -> Plan:
    """Check the folder and agree on the plan (process 0 writes the manifest)."""
    import jax

    existing = check_dir(out_dir, sweep, force, say if jax.process_index() == 0 else None)  # all refuse alike
    if jax.process_index() == 0:
        if existing is None:
            if force:
                clear_dir(out_dir)
            plan = make_plan(sweep, chunk_size=chunk_size, max_memory=max_memory, n_devices=n_dev, platform=platform)
            manifest = new_manifest(sweep, plan)
        else:
            plan = plan_from_record(sweep, existing["plan"])
            manifest = new_manifest(sweep, plan) if existing.get("rebuilt") else existing
            if chunk_size is not None and any(g.chunk_size != min(chunk_size, len(g.runs)) for g in plan.groups):
                say("resuming with the chunk sizes recorded in the folder (--chunk-size ignored)")
            manifest["status"] = "running"
        (out_dir / CHUNKS).mkdir(parents=True, exist_ok=True)
        FOLDER.remove_stale(out_dir, CHUNKS, "sessions")
        write_manifest(out_dir, manifest)
    _barrier("auvjax-sweep-prepared")
    if jax.process_index() != 0:
        manifest = read_manifest(out_dir)
        if manifest is None or manifest.get("identity") != sweep.identity:
            raise RuntimeError(f"process 0 did not prepare {out_dir} for this sweep")
        plan = plan_from_record(sweep, manifest["plan"])
    return plan


def finished_plan(sweep: Sweep, out_dir: str | Path) -> Plan | None:
    """The plan of a folder that already holds this sweep's finished, intact results (read only)."""
    out_dir = Path(out_dir)
    manifest = FOLDER.finished(out_dir, sweep.identity)
    if manifest is None:
        return None
    try:
        plan = plan_from_record(sweep, manifest["plan"])
    except (ValueError, KeyError, TypeError):
        return None
    if manifest.get("merged") is False:  # too large to merge: the chunks are the results
        return plan if all(check_chunk(out_dir, c, sweep, plan) is None for c in plan.chunks) else None
    return plan if check_results(out_dir, sweep, plan) is None else None


def _run_chunk(sweep: Sweep, group: Group, chunk, n_dev: int):
    from ..simulation import simulate_batch

    batch, keys, _ = chunk_inputs(sweep, group, chunk.runs, n_dev)
    result = simulate_batch(
        sweep.scenario,
        batch,
        keys=keys,
        x64=sweep.x64,
        law=group.controller.law,
        feedback=group.controller.feedback,
        law_options=dict(group.controller.options),
        duration=sweep.duration,
        dt=sweep.dt,
        save_every=group.save_every,
        integrator=sweep.integrator,
        disturbance=sweep.disturbance,
        buffer_capacity=ring_capacity(sweep),  # every group's: td_steps shares a compile
        min_period=sweep.min_period,
        edges=sweep_edges(sweep),  # the sweep's: every call sums alike
    )
    n = len(chunk.runs)
    metrics = {k: v[:n] for k, v in result.metrics.items()}
    records = None
    if result.records is not None:
        records = {k: (v if k == "t" else v[:n]) for k, v in result.records.items()}
    return metrics, records


def run_sweep(
    sweep: Sweep,
    out_dir: str | Path,
    *,
    chunk_size: int | None = None,
    max_memory: int = DEFAULT_MEMORY,
    force: bool = False,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    merge_results: bool = True,
) -> SweepRun:
    """Run (or finish) ``sweep`` into ``out_dir`` (module docstring); returns this process's account."""
    import jax

    say = log or (lambda _msg: None)
    out_dir = Path(out_dir)
    if sweep.x64:
        from ..simulation import enable_x64

        enable_x64()  # before the first key or array is built, so every chunk sees the same dtypes
    _listen_compiles()
    if not force and (done := finished_plan(sweep, out_dir)) is not None:
        merged = (out_dir / RESULTS).is_file()
        say(f"{sweep.name}: already complete: {out_dir / (RESULTS if merged else CHUNKS)} (nothing rewritten)")
        results = out_dir / RESULTS if merge_results and merged else None
        return SweepRun(out_dir, done, 0, len(done.chunks), 0.0, 0.0, 0, results)

    def action() -> str:
        stored = len(list((out_dir / CHUNKS).glob("*.nc"))) if (out_dir / CHUNKS).is_dir() else 0
        return f"run the same command again: it resumes ({stored} chunk file(s) are stored)"

    with FOLDER.os_errors(action), FOLDER.lock(out_dir, lead=jax.process_index() == 0):
        return _run(sweep, out_dir, chunk_size, max_memory, force, progress, log, say, merge_results)


def _run(sweep: Sweep, out_dir: Path, chunk_size, max_memory, force, progress, log, say, merge_results) -> SweepRun:
    import jax

    from .. import executables
    from ..engine import run_batch

    local = jax.local_devices()
    n_dev, platform = len(local), local[0].platform
    pid, n_proc = jax.process_index(), jax.process_count()
    started, t_start = _now(), time.perf_counter()
    plan = _prepare(sweep, out_dir, chunk_size, max_memory, force, n_dev, platform, say)
    machine, need = machine_memory(), results_bytes(sweep)
    mergeable = machine is None or need <= machine
    if not mergeable and pid == 0:
        say(
            f"the merged results would need ~{format_bytes(need)}, more than this machine's {format_bytes(machine)}: "
            f"they stay in {out_dir / CHUNKS} unmerged (one netCDF file per chunk, runs along 'run')"
        )
    mine = [c for c in plan.chunks if c.index % n_proc == pid]
    todo = []
    for chunk in mine:
        problem = check_chunk(out_dir, chunk, sweep, plan)
        if problem is not None and problem != "missing":
            say(f"{chunk_path(out_dir, chunk)} {problem}: recomputing it")
        if problem is not None:
            todo.append(chunk)
    where = f"process {pid + 1}/{n_proc}, " if n_proc > 1 else ""
    say(
        f"{sweep.name}: {sweep.n_runs} runs x {sweep.n_steps} steps in {len(plan.chunks)} chunks; "
        f"{len(mine) - len(todo)} of this process's {len(mine)} already stored ({where}{n_dev} {platform} device(s))"
    )
    bar = None
    if progress:
        from tqdm import tqdm

        pending = set(todo)
        bar = tqdm(
            total=sum(c.size for c in mine),
            initial=sum(c.size for c in mine if c not in pending),
            unit="run",
            desc=sweep.name,
            file=sys.stderr,
            dynamic_ncols=True,
            smoothing=0.3,
        )
        if log is not None:
            say = bar.write  # log lines above the bar
    compile_s: dict[str, float] = {}
    steps_done, run_s, diverged, status, n_run = 0, 0.0, 0, "interrupted", 0
    session = {
        "started": started,
        "process": pid,
        "processes": n_proc,
        "devices": n_dev,
        "platform": platform,
        "pid": os.getpid(),
    }
    attrs = chunk_attrs(sweep, plan)

    def save_session(state: str) -> None:
        """This process's account so far (rewritten after every chunk, so a kill -9 loses none of it)."""
        session.update(
            status=state,
            finished=_now(),
            chunks_run=n_run,
            run_steps=steps_done,
            diverged=diverged,
            wall_s=time.perf_counter() - t_start,
            run_s=run_s,
            compile_s=compile_s,
            run_steps_per_s=steps_done / run_s if run_s else None,
        )
        write_session(out_dir, session)

    save_session("running")
    current = None
    try:
        for chunk in todo:
            group = plan.groups[chunk.group]
            if group.index != current:
                current = group.index
                size = math.ceil(group.chunk_size / n_dev) * n_dev
                say(
                    f"group {group.index + 1}/{len(plan.groups)} {group.label}: {len(group.runs)} runs in "
                    f"{group.n_chunks} chunk(s) of {group.chunk_size} (calls of {size} runs over {n_dev} device(s))"
                )
            cache, compiled_before, t0 = _compiles(run_batch), _compile_seconds[0], time.perf_counter()
            stored = dict(executables.COUNTS)
            metrics, records = _run_chunk(sweep, group, chunk, n_dev)
            elapsed, spent = time.perf_counter() - t0, _compile_seconds[0] - compiled_before
            if _compiles(run_batch) > cache or cache < 0 and spent > 0.05:
                compile_s[group.label] = compile_s.get(group.label, 0.0) + spent
                say(
                    f"  compiled {group.controller.label} for {size} runs in {spent:.1f} s (one compile, reused by this group's chunks)"
                    if executables.COUNTS["loaded"] == stored["loaded"]
                    else f"  loaded {group.controller.label} for {size} runs, compiled by an earlier run (--compile-cache)"
                )
            write_chunk(out_dir, chunk, metrics, records, attrs)
            steps_done += chunk.size * sweep.n_steps
            run_s += max(elapsed - spent, 1e-9)
            diverged += int(np.sum(metrics["diverged"]))
            n_run += 1
            save_session("running")
            if bar is not None:
                bar.update(chunk.size)
                bar.set_postfix_str(f"{steps_done / run_s:.3g} run-steps/s")
        status = "finished"
    except KeyboardInterrupt:
        stored = len(plan.chunks) - len(todo) + n_run if n_proc == 1 else n_run
        say(f"interrupted: {stored} of {len(plan.chunks)} chunks are stored; run the same command again to finish")
        raise
    finally:
        if bar is not None:
            bar.close()
        with contextlib.suppress(OSError):  # a full disk must not hide the error that ended the loop
            save_session(status)
        wall = session["wall_s"]
    say(
        f"ran {len(todo)} chunk(s) in {wall:.1f} s: {steps_done / wall if wall else 0:.3g} run-steps/s overall, "
        f"{steps_done / run_s if run_s else 0:.3g} excluding {sum(compile_s.values()):.1f} s compile; {diverged} diverged"
    )
    record_rate(sweep, platform, n_dev, steps_done, run_s)  # for the time estimates of later dry runs
    _barrier("auvjax-sweep-finished")
    results = None
    everything = n_proc == 1 or all(chunk_path(out_dir, c).is_file() for c in plan.chunks)
    if pid == 0 and merge_results and everything and mergeable:
        results = merge(out_dir, sweep, plan)  # checks every chunk again
        _finish_manifest(out_dir)
        say(f"wrote {results}")
    elif pid == 0 and everything and not mergeable and (read_manifest(out_dir) or {}).get("status") != "complete":
        _finish_manifest(out_dir, merged=False)
        say(f"all {len(plan.chunks)} chunks stored in {out_dir / CHUNKS} (not merged: too large for memory)")
    return SweepRun(out_dir, plan, len(todo), len(mine) - len(todo), wall, sum(compile_s.values()), steps_done, results)


def _finish_manifest(out_dir: Path, merged: bool = True) -> None:
    manifest = read_manifest(out_dir) or {}
    sessions = read_sessions(out_dir)
    for s in sessions:
        if s["status"] == "running":  # its process ended without a word: killed
            s["status"] = "killed"
    lead = [s for s in sessions if s["process"] == 0]
    wall = sum(s["wall_s"] for s in lead)
    steps = sum(s["run_steps"] for s in sessions)
    manifest.update(
        status="complete",
        merged=merged,
        finished=_now(),
        sessions=sessions,
        timing={
            "wall_s": wall,
            "compile_s": sum(sum(s["compile_s"].values()) for s in lead),
            "run_steps": steps,
            "run_steps_per_s": steps / wall if wall else None,
            "note": "wall_s sums process 0's sessions (processes run side by side)",
        },
    )
    write_manifest(out_dir, manifest)
