"""``auvjax tune``: tune the gains by gradient descent through the simulator (a TOML config).

The output folder is locked while the run writes and holds one config's run: a rerun is
refused (``--resume`` continues it, or reads a finished one without rewriting it; ``--force``
starts afresh).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import add_devices_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tune", help="tune gains through the differentiable simulator", description=__doc__)
    p.add_argument("config", metavar="CONFIG.toml", help="tuning config, e.g. sweeps/tune/paper.toml")
    p.add_argument("--out", metavar="DIR", help="output folder (default out/tune/<config name>)")
    p.add_argument(
        "--resume", action="store_true", help="continue from the newest checkpoint in --out (or read a finished run)"
    )
    p.add_argument("--force", action="store_true", help="discard the tuning run already in --out and start afresh")
    p.add_argument(
        "--stop-after", type=int, metavar="N", help="stop after N iterations of this call (a checkpoint is written)"
    )
    p.add_argument("--no-validate", action="store_true", help="skip the held-out validation and report")
    add_devices_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..cli import UserError
    from ..tune import load_config, tune

    if args.stop_after is not None and args.stop_after < 1:
        raise UserError(f"--stop-after must be >= 1 (got {args.stop_after})")
    config = load_config(args.config)
    out = Path(args.out) if args.out else Path("out") / "tune" / Path(args.config).stem
    result = tune(
        config,
        out,
        resume=args.resume,
        force=args.force,
        stop_after=args.stop_after,
        validate=not args.no_validate,
        log=_log,
    )
    if result.validation is not None:
        return 0 if result.validation["passed"] else 1
    return 0


def _log(line: str) -> None:
    print(line, flush=True)
