"""``auvjax simulate``: one closed-loop run, saved, summarised and plotted."""

from __future__ import annotations

import argparse
import importlib.util
import io
import time
from pathlib import Path

import numpy as np

from .._io import jsonable, write_bytes_atomic
from ..experiment import INTEGRATORS, SEED_MAX, RunSpec, run_spec_from_args
from ..registry import combinations, law_names
from ._common import add_devices_arg, add_scenario_args, check_writable_dir, check_writable_file, write_json

_SUMMARY = (
    ("e_tail_max", "m", "containment error, tail max (empirical ultimate bound)"),
    ("hull_dist_tail_max", "m", "distance to leaders' hull, tail max"),
    ("inside_hull_frac", "", "fraction of tail samples with all followers inside"),
    ("settle_time", "s", "last time max_i ||e_i|| > 0.1 m"),
    ("nn_err_transient_max", "", "NN error ||W^T phi - f||, max over [0, 5 s]"),
    ("nn_err_tail_rms", "", "NN error, tail RMS"),
    ("w_dot_l2", "", "L2 norm of the weight derivative"),
    ("tau_peak", "N, N, N·m", "peak |tau| per axis"),
    ("obs_err_tail_max", "m/s", "observer velocity error, tail max"),
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run one closed-loop simulation", description=__doc__)
    add_scenario_args(p)
    p.add_argument("--law", choices=law_names(), default="pndsc", help="a registered law (auvjax.registry)")
    p.add_argument("--feedback", choices=sorted({fb for _, fb in combinations()}), default="state")
    p.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    p.add_argument("--dt", type=float, help="step in seconds (default: the scenario's)")
    p.add_argument(
        "--seed", type=int, default=0, help=f"disturbance seed, 0..{SEED_MAX}: the key run_key(0, seed) (default 0)"
    )
    p.add_argument("--no-disturbance", action="store_true", help="switch the ocean disturbance off")
    p.add_argument("--integrator", choices=INTEGRATORS, default="rk4")
    p.add_argument(
        "--predictor-init", choices=("nu", "nu_d"), help="nu_hat(0), state feedback only (default nu; docs/model.md §7)"
    )
    p.add_argument("--x64", action="store_true", help="float64 (default float32)")
    p.add_argument("--save-every", type=int, default=10, metavar="K", help="keep every K-th step (default 10)")
    p.add_argument("--out", metavar="FILE.npz", help="write the saved samples and metrics")
    p.add_argument("--plot", metavar="DIR", help="write the paper's figures as PNGs")
    p.add_argument("--metrics-json", metavar="FILE", help="write the metrics as one JSON object")
    p.add_argument(
        "--animate",
        metavar="FILE",
        help="write an animation of the run (.gif, or .mp4 with ffmpeg): hull, followers, targets, links by age",
    )
    p.add_argument(
        "--max-memory",
        metavar="SIZE",
        help="refuse a run whose saved samples and weight buffer exceed SIZE, e.g. 4G (default: half the RAM)",
    )
    add_devices_arg(p)
    p.set_defaults(func=run)


def check_args(args: argparse.Namespace, spec: RunSpec) -> None:
    """The refusals of ``auvjax simulate`` beyond the run spec's (law, seed, horizon: checked by
    :func:`~auvjax.experiment.run_spec_from_args`), each one line (exit code 2); nothing compiles."""
    from ..cli import UserError
    from ..scenario import records_bytes
    from ..sizes import format_bytes, memory_limit, td_buffer_bytes
    from .sweep import parse_size

    data = spec.scenario
    if args.predictor_init is not None and args.feedback != "state":
        raise UserError(
            "--predictor-init sets the state-feedback predictor; with --feedback output nu_hat(0) is the "
            "observer's, so drop --predictor-init"
        )
    if args.save_every < 1:
        raise UserError(f"--save-every must be >= 1 (got {args.save_every})")
    n_steps = spec.n_steps

    limit = parse_size(args.max_memory) if args.max_memory is not None else memory_limit()
    budget = f"--max-memory {args.max_memory}" if args.max_memory is not None else "half this machine's memory"
    itemsize = 8 if args.x64 else 4
    m, n_leaders = int(data["n_followers"]), int(data["n_leaders"])
    td, n_hidden = int(data["gains"]["td_steps"]), len(data["nn"]["input_weights"])
    buffer = td_buffer_bytes(m, n_hidden, td, itemsize)
    if buffer > limit:
        raise UserError(
            f"gains.td_steps = {td} needs a {format_bytes(buffer)} weight ring buffer (td_steps x {m} followers x "
            f"{n_hidden + 1} weights x 3 x {itemsize} bytes), above {budget} ({format_bytes(limit)}): "
            "use a smaller gains.td_steps"
        )
    n_saved = n_steps // args.save_every
    per_sample = records_bytes(m, n_leaders, 1, itemsize, output_feedback=args.feedback == "output")
    if buffer + n_saved * per_sample > limit:
        fit = (limit - buffer) // per_sample
        larger = f" >= {-(-n_steps // fit)}" if fit > 0 else ""
        size = format_bytes(n_saved * per_sample)
        raise UserError(
            f"--save-every {args.save_every} keeps {n_saved} samples of {n_steps} steps, {size} of records, above "
            f"{budget} ({format_bytes(limit)}): use a larger --save-every{larger} or a shorter --duration"
        )

    check_writable_file(args.out, "--out", create=False, example="run.npz")
    check_writable_file(args.metrics_json, "--metrics-json", create=False, example="metrics.json")
    if args.out and args.metrics_json and Path(args.out).resolve() == Path(args.metrics_json).resolve():
        raise UserError(f"--out and --metrics-json name the same file {args.out!r}; give two files")
    if args.plot is not None:
        check_writable_dir(args.plot, "--plot")
        if importlib.util.find_spec("matplotlib") is None:
            raise UserError("--plot needs matplotlib: pip install matplotlib (or drop --plot)")
    if args.animate is not None:
        from ..animation import writer_problem

        check_writable_file(args.animate, "--animate", create=False, example="run.gif")
        problem = writer_problem(args.animate)
        if problem:
            raise UserError(problem)


def _links(scenario) -> np.ndarray:
    """The links an animation draws: the adjacency, or every switching mode's."""
    modes = scenario.get("switching", {}).get("modes") if isinstance(scenario.get("switching"), dict) else None
    return np.max(np.asarray(modes, float), axis=0) if modes else np.asarray(scenario["adjacency"], float)


def run(args: argparse.Namespace) -> int:
    from ..simulation import simulate

    spec = run_spec_from_args(args)
    check_args(args, spec)
    check_writable_file(args.out)  # checked above; now make the folders
    check_writable_file(args.metrics_json)
    law_options = {"predictor_init": args.predictor_init} if args.predictor_init is not None else {}
    t0 = time.perf_counter()
    result = simulate(spec.scenario, save_every=args.save_every, law_options=law_options, **spec.simulate_kwargs())
    wall = time.perf_counter() - t0
    cfg = result.config
    m = result.metrics
    if args.out:
        arrays = dict(result.records)
        arrays.update({f"metrics_{k}": np.asarray(v) for k, v in m.items()})
        buffer = io.BytesIO()  # whole in memory, then atomic: a full disk leaves no part of an NPZ
        np.savez(buffer, **arrays)
        write_bytes_atomic(args.out, buffer.getbuffer())
    if args.metrics_json:
        write_json(args.metrics_json, {k: jsonable(v) for k, v in m.items()})
    label = f"{args.law.upper()} {args.feedback} feedback"
    print(f"{label}: {cfg.n_steps} steps of {cfg.dt:g} s ({cfg.n_steps * cfg.dt:g} s) in {wall:.1f} s")
    if bool(m["diverged"]):
        print(f"  DIVERGED at t = {float(m['diverged_at']):.3f} s (metrics are NaN)")
    for name, unit, what in _SUMMARY:
        if name in m:
            value = np.asarray(m[name])
            text = " ".join(f"{x:.4g}" for x in value.ravel()) if value.ndim else f"{float(value):.4g}"
            print(f"  {name:22s} {text:>24s} {unit:9s} {what}")
    if args.out:
        print(f"  wrote {args.out}")
    if args.metrics_json:
        print(f"  wrote {args.metrics_json}")
    if args.plot:
        from ..plotting import plot_run

        for path in plot_run(result.records, args.plot, feedback=args.feedback):
            print(f"  wrote {path}")
    if args.animate:
        from ..animation import animate_run

        check_writable_file(args.animate)
        adjacency = _links(spec.scenario)
        print(f"  wrote {animate_run(result.records, adjacency, args.animate)}")
    return 1 if bool(m["diverged"]) else 0
