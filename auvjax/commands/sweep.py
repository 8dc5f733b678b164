"""``auvjax sweep``: run a sweep file's runs in chunks into a resumable result store.

JAX is imported only after ``--devices`` (applied by :mod:`auvjax.cli`) and ``--coordinator``
are applied, since both must come before JAX initialises its backends.
"""

from __future__ import annotations

import argparse
import math
import re

from ._common import add_devices_arg, add_file_sets_arg

_UNITS = {"": 1, "k": 1024, "m": 1024**2, "g": 1024**3, "t": 1024**4}


def parse_size(text: str) -> int:
    """``"2G"``, ``"512MiB"``, ``"1e9"`` -> bytes (K/M/G/T are binary: 2G = 2 GiB)."""
    from ..cli import UserError

    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e[0-9]+)?)\s*([kmgt]?)(?:i?b)?\s*", text.lower())
    if not match or float(match.group(1)) <= 0:
        raise UserError(f"--max-memory {text!r}: give a size > 0 such as 2G, 512M or 1e9 (bytes)")
    size = float(match.group(1)) * _UNITS[match.group(2)]
    if not math.isfinite(size) or size > 2**63 - 1:  # 1e400 is inf as a float; more than 8 EiB is no budget
        raise UserError(f"--max-memory {text!r} is too large to be a size: give one such as 2G, 512M or 1e9 (bytes)")
    if size < 1:
        raise UserError(f"--max-memory {text!r} is less than one byte: give a size such as 2G, 512M or 1e9 (bytes)")
    return int(size)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep", help="run a sweep file (TOML) into a result store", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("file", metavar="FILE.toml", help="sweep file, e.g. sweeps/sweep/paper_gains.toml")
    p.add_argument("--out", metavar="DIR", help="result folder (required unless --dry-run); re-running resumes it")
    add_file_sets_arg(p, "axes.seed.count=8", "recorded in the manifest")
    p.add_argument("--dry-run", action="store_true", help="print runs, chunks, estimated memory and time; run nothing")
    p.add_argument("--max-memory", default="2G", metavar="SIZE", help="memory budget of one chunk (default 2G)")
    p.add_argument("--chunk-size", type=int, metavar="N", help="runs per chunk (default: sized to --max-memory)")
    add_devices_arg(p)
    p.add_argument("--force", action="store_true", help="replace the results of a different sweep in DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--coordinator", metavar="HOST:PORT", help="JAX distributed coordinator (process 0's address)")
    p.add_argument("--num-processes", type=int, default=1, metavar="P", help="processes sharing the sweep")
    p.add_argument("--process-id", type=int, default=0, metavar="I", help="this process, 0..P-1")
    p.set_defaults(func=run)


def _check_args(args: argparse.Namespace) -> int:
    from ..cli import UserError

    if args.out is None and not args.dry_run:
        raise UserError("give --out DIR (the result folder), or --dry-run")
    if args.devices is not None and args.devices < 1:
        raise UserError(f"--devices must be >= 1 (got {args.devices})")
    if args.chunk_size is not None and args.chunk_size < 1:
        raise UserError(f"--chunk-size must be >= 1 (got {args.chunk_size})")
    if args.num_processes < 1:
        raise UserError(
            f"--num-processes must be >= 1, the number of processes sharing the sweep (got {args.num_processes})"
        )
    if not 0 <= args.process_id < args.num_processes:
        raise UserError(f"--process-id must lie in 0..{args.num_processes - 1} (got {args.process_id})")
    if args.num_processes > 1 and not args.coordinator:
        raise UserError("--num-processes > 1 needs --coordinator HOST:PORT (process 0's address)")
    if args.coordinator and not re.fullmatch(r"[^:\s]+:\d+", args.coordinator):
        raise UserError(f"--coordinator {args.coordinator!r}: expected HOST:PORT, e.g. 10.0.0.1:12345")
    return parse_size(args.max_memory)


def _start_jax(args: argparse.Namespace) -> None:
    """Apply --coordinator before anything initialises JAX (``auvjax.cli`` has applied --devices)."""
    import jax

    if args.coordinator:
        jax.distributed.initialize(
            coordinator_address=args.coordinator, num_processes=args.num_processes, process_id=args.process_id
        )


def _dry_run(sweep, args: argparse.Namespace, max_memory: int) -> int:
    import jax

    from ..scenario import ScenarioError
    from ..sizes import format_bytes, machine_memory
    from ..sweep.manifest import check_dir
    from ..sweep.plan import estimate, make_plan, plan_from_record, records_bytes, results_bytes

    local = jax.local_devices()
    n_dev, platform = len(local), local[0].platform
    status, plan = "new folder", None
    if args.out:
        try:
            existing = check_dir(args.out, sweep, args.force)
        except ScenarioError as exc:  # a refusal is what a dry run should show
            existing, status = None, f"REFUSED: {exc}"
        if existing is not None:
            from ..sweep.store import chunk_path

            plan = plan_from_record(sweep, existing["plan"])
            done = sum(chunk_path(args.out, c).is_file() for c in plan.chunks)
            status = f"resumes: {done} of {len(plan.chunks)} chunk files present (each is checked when the sweep runs)"
    plan = plan or make_plan(
        sweep, chunk_size=args.chunk_size, max_memory=max_memory, n_devices=n_dev, platform=platform
    )
    est = estimate(sweep, plan, n_dev, platform)
    dims = " x ".join(f"{d} {s}" for d, s in zip(sweep.dims, sweep.shape))
    print(f"sweep {sweep.name} ({sweep.path}): {sweep.n_runs} runs = {dims}")
    print(f"  {sweep.n_steps} steps of {sweep.dt:g} s ({sweep.duration:g} s) per run: {est['run_steps']:.3g} run-steps")
    print(f"  {len(plan.groups)} group(s), one compile each; {len(plan.chunks)} chunk(s):")
    for g in plan.groups:
        print(f"    {g.label}: {len(g.runs)} runs in {g.n_chunks} chunk(s) of {g.chunk_size}")
    print(f"  memory: ~{est['chunk_bytes'] / 2**20:.3g} MiB per chunk (budget {max_memory / 2**20:.4g} MiB)")
    merged, saved, machine = results_bytes(sweep), records_bytes(sweep), machine_memory()
    note = f" (records ~{format_bytes(saved)} of it)" if saved else ""
    if machine is not None and merged > machine:
        note += (
            f"; more than this machine's {format_bytes(machine)}: the chunk files stay unmerged (they are the results)"
        )
    print(f"  results: ~{format_bytes(merged)} merged in memory{note}")
    print(f"  time: {_time_line(sweep, plan, n_dev, platform)}")
    print(f"  devices: {n_dev} x {platform}; processes: {jax.process_count()}")
    if args.out:
        print(f"  out: {args.out} ({status})")
    return 0


def _time_line(sweep, plan, n_dev: int, platform: str) -> str:
    """The dry run's time estimate, from the rate the last sweep measured on this machine
    (:mod:`auvjax.sweep.rates`), else from the nominal rate, saying which."""
    from ..sizes import format_duration
    from ..sweep.plan import NOMINAL_COMPILE_S, estimate
    from ..sweep.rates import feedback_of, measured_rate, rates_path

    measured = measured_rate(sweep, platform)
    rate = measured["run_steps_per_s_per_device"] if measured else None
    est = estimate(sweep, plan, n_dev, platform, rate=rate)
    compiles = f" (incl. {len(plan.groups)} compile(s) of ~{NOMINAL_COMPILE_S:g} s)"
    if est["seconds"] is None:
        return f"no measured or nominal rate for {platform}; run a short sweep to measure one"
    head = f"~{format_duration(est['seconds'])} at {est['rate_per_device']:.3g} run-steps/s per {platform} device x {n_dev}"
    if measured:
        what = f"{measured.get('dtype')} {measured.get('feedback')} feedback"
        other = "" if measured.get("feedback") == feedback_of(sweep) else f", for {measured.get('feedback')} feedback"
        return (
            f"{head}{compiles}, measured by the last {what} sweep on this machine "
            f"({measured.get('sweep')}, {measured.get('date')}{other})"
        )
    where = rates_path()
    why = f"no sweep has recorded a rate in {where} yet" if where else "AUVJAX_RATES=off"
    return f"{head}{compiles}, a nominal guess ({why}; a sweep of a few seconds measures this machine)"


def run(args: argparse.Namespace) -> int:
    max_memory = _check_args(args)
    _start_jax(args)
    from ..sweep import load_sweep

    sweep = load_sweep(args.file, tuple(args.sets))
    import jax

    if args.devices and jax.local_devices()[0].platform == "cpu" and len(jax.local_devices()) != args.devices:
        print(f"warning: --devices {args.devices} had no effect (JAX was already initialised)")
    if args.dry_run:
        return _dry_run(sweep, args, max_memory)
    from ..sweep import run_sweep

    run = run_sweep(
        sweep,
        args.out,
        chunk_size=args.chunk_size,
        max_memory=max_memory,
        force=args.force,
        progress=not args.no_progress,
        log=print,
    )
    if run.results is not None:
        print(f"report: auvjax report {args.out}")
    return 0
