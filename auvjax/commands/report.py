"""``auvjax report``: heatmaps, lines, a divergence map and a markdown summary of a sweep."""

from __future__ import annotations

import argparse

from ._common import add_devices_arg, check_writable_dir


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="plot and summarise a finished sweep folder", description=__doc__)
    p.add_argument("dir", metavar="DIR", help="the --out folder of `auvjax sweep`")
    p.add_argument("--metric", default="e_tail_max", help="metric to plot (default e_tail_max)")
    p.add_argument("--axes", metavar="X,Y", help="the two dimensions of the heatmap (default: every pair)")
    p.add_argument("--reduce", default="median,max", metavar="HOW,...", help="reductions over the other dimensions")
    p.add_argument("--out", metavar="DIR", help="where to write (default DIR/report)")
    p.add_argument("--top", type=int, default=10, metavar="N", help="best runs listed in summary.md (default 10)")
    add_devices_arg(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..cli import UserError
    from ..sweep import make_report

    axes = None
    if args.axes is not None:
        axes = tuple(a.strip() for a in args.axes.split(","))
        if len(axes) != 2:
            raise UserError(f"--axes {args.axes!r}: give two dimensions, e.g. --axes k1,Gamma")
    if args.top < 0:
        raise UserError(f"--top must be >= 0 (got {args.top})")
    reduce = tuple(r.strip() for r in args.reduce.split(",") if r.strip())
    check_writable_dir(args.out, "--out")  # before anything is read or drawn
    for path in make_report(args.dir, metric=args.metric, axes=axes, reduce=reduce, out=args.out, top=args.top):
        print(f"wrote {path}")
    return 0
