"""``auvjax study ultimate-bound STUDY.toml --out DIR``: the ultimate-bound study.

Runs every sub-sweep of the study on the sweep engine (resumable: a rerun of the same
command simulates only what is missing), the Theorem 1 suprema pass, then writes
``report.md`` with its PNGs into ``DIR``. ``DIR`` is locked while the study runs and holds
one study (``--force`` replaces another); a rerun of a finished study rewrites nothing
(``--report-only`` rewrites the report).
"""

from __future__ import annotations

import argparse
import sys
import time

from ._common import add_devices_arg, add_file_sets_arg


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("study", help="studies over many runs (ultimate-bound)", description=__doc__)
    kinds = p.add_subparsers(dest="study_kind", required=True, metavar="KIND")
    q = kinds.add_parser(
        "ultimate-bound", help="e_tail_max per gain, scaling laws, Theorem 1, laws compared", description=__doc__
    )
    q.add_argument("study_file", metavar="STUDY.toml", help="study file, e.g. sweeps/study/ultimate_bound.toml")
    q.add_argument("--out", required=True, metavar="DIR", help="study folder (store, PNGs, report.md)")
    q.add_argument("--force", action="store_true", help="discard a different study already in DIR")
    q.add_argument("--report-only", action="store_true", help="rewrite the report of a finished study in DIR")
    q.add_argument("--progress", action="store_true", help="progress bars (stderr)")
    add_file_sets_arg(q, "seeds=8", "part of the study's identity")

    add_devices_arg(q)
    q.set_defaults(func=run, command="study")


def _load(path: str, sets: list[str]):
    """The study file at ``path`` with ``--set`` values applied (as ``auvjax.study.load_study``)."""
    from ..configkind import read_with_sets
    from ..scenario import ScenarioError
    from ..study.config import StudyError, study_from_dict

    try:
        text, data = read_with_sets(path, sets, StudyError)
    except StudyError:
        raise
    except ScenarioError as exc:
        raise StudyError(str(exc).replace("sweep file", "study file")) from None
    return study_from_dict(data, path=str(path), text=text)


def run(args: argparse.Namespace) -> int:
    from ..study import run_study
    from ..study.runner import report_only

    study = _load(args.study_file, args.sets)

    def say(msg: str) -> None:
        print(msg, flush=True)

    t0 = time.perf_counter()
    if args.report_only:
        report_only(study, args.out, log=say)
        return 0
    n = sum(study.sweep(p).n_runs for p in study.sweeps)
    say(f"study {study.name}: {len(study.axes)} axes + law comparison, {study.seeds} seeds per point, {n} runs")
    result = run_study(study, args.out, force=args.force, log=say, progress=args.progress and sys.stderr.isatty())
    say(f"study {study.name}: done in {time.perf_counter() - t0:.0f} s; report: {result.out_dir / 'report.md'}")
    return 0
