"""``auvjax figures``: the paper's Figs. 2-11 as PNGs, with a page of the numbers behind them
(Figs. 4-5: the NN error of PNDSC and NDSC over ``--n-seeds`` seeds on a log time axis)."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

from ._common import add_devices_arg, add_scenario_args


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("figures", help="write the paper's Figs. 2-11 and figures.md", description=__doc__)
    add_scenario_args(p)
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="folder for the PNGs, metrics.json, nn_error_over_time.json and figures.md",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="disturbance seed shared by the three runs: run_key(0, seed) (default 0)"
    )
    p.add_argument("--duration", type=float, help="seconds (default: the scenario's, 100 s for the paper)")
    p.add_argument("--dt", type=float, help="step in seconds (default: the scenario's)")
    p.add_argument("--save-every", type=int, default=10, metavar="K", help="plot every K-th step (default 10)")
    p.add_argument(
        "--n-seeds",
        type=int,
        default=32,
        metavar="N",
        help="disturbance seeds SEED..SEED+N-1 of the NN error bands of Figs. 4-5, PNDSC and NDSC (default 32)",
    )
    p.add_argument("--x64", action="store_true", help="float64 (default float32)")
    add_devices_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..cli import UserError
    from ..experiment import SEED_MAX, run_spec_from_args
    from ..figures import make_figures

    spec = run_spec_from_args(args)  # scenario, --set, --seed, --duration, --dt: the one run-spec schema
    if args.save_every < 1:
        raise UserError(f"--save-every must be >= 1 (got {args.save_every})")
    if args.n_seeds < 1:
        raise UserError(f"--n-seeds must be >= 1 (got {args.n_seeds})")
    if spec.seed + args.n_seeds - 1 > SEED_MAX:
        raise UserError(f"--seed {spec.seed} with --n-seeds {args.n_seeds} runs past the largest seed {SEED_MAX}")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {args.out!r} exists and is not a folder; give a folder path")
    parts = ["auvjax figures", f"--out {shlex.quote(str(args.out))}", f"--seed {args.seed}"]
    parts += [f"--scenario {shlex.quote(args.scenario)}"] if args.scenario != "paper" else []
    parts += [f"--set {shlex.quote(o)}" for o in args.overrides]
    parts += [f"--duration {args.duration:g}"] if args.duration else []
    parts += [f"--dt {args.dt:g}"] if args.dt else []
    parts += [f"--save-every {args.save_every}"] if args.save_every != 10 else []
    parts += [f"--n-seeds {args.n_seeds}"] if args.n_seeds != 32 else []
    parts += ["--x64"] if args.x64 else []
    command = " ".join(parts)

    def report(label: str, wall: float) -> None:
        print(f"  {label}: simulated in {wall:.1f} s", flush=True)

    print(
        f"figures: three runs (PNDSC, NDSC state feedback; PNDSC output feedback), seed {args.seed}; "
        f"PNDSC and NDSC on {args.n_seeds} seeds for Figs. 4-5",
        flush=True,
    )
    run = {"seed": spec.seed, "duration": args.duration, "dt": args.dt, "save_every": args.save_every, "x64": args.x64}
    run["n_seeds"] = args.n_seeds
    paths = make_figures(out, spec.scenario, scenario_label=args.scenario, command=command, on_run=report, **run)
    for path in paths:
        print(f"  wrote {path}")
    return 0
