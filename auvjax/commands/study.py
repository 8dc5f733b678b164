"""``auvjax study ultimate-bound|comm|actuators|laws|fleet STUDY.toml --out DIR``: a study over many runs.

``ultimate-bound``: the empirical ultimate bound per gain, scaling laws, Theorem 1, laws
compared. ``comm`` and ``actuators``: stress studies (:mod:`auvjax.study.stress`), the
margin of every law under communication (docs/model.md §15) or thruster limits (docs/model.md §16). ``laws``:
PNDSC against NDSC over random initial states (:mod:`auvjax.study.laws`), the paired ratios
of the transient metrics and the crossover time, against the initial-offset scale, the gains,
the predictor start, a delay and thrust limits.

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
    from ..study.runner import study_kinds

    table = study_kinds()
    p = sub.add_parser("study", help=f"studies over many runs ({', '.join(table)})", description=__doc__)
    kinds = p.add_subparsers(dest="study_kind", required=True, metavar="KIND")
    for kind in table.values():
        q = kinds.add_parser(kind.name, help=kind.help, description=kind.description or __doc__)
        q.add_argument(
            "study_file", metavar="STUDY.toml", help=f"study file, e.g. sweeps/study/{kind.example_file}.toml"
        )
        q.add_argument("--out", required=True, metavar="DIR", help="study folder (store, PNGs, report.md)")
        q.add_argument("--force", action="store_true", help="discard a different study already in DIR")
        q.add_argument("--report-only", action="store_true", help="rewrite the report of a finished study in DIR")
        q.add_argument("--progress", action="store_true", help="progress bars (stderr)")
        add_file_sets_arg(q, "seeds=8", "part of the study's identity")
        add_devices_arg(q)
        q.set_defaults(func=run, command="study")


def _check_finished(out: str) -> None:
    """``--report-only`` on a folder that holds no finished study is refused before the folder
    is locked, so a refusal creates nothing (no folder, no ``.lock``); a folder that has its
    ``.lock`` already is left to the study's checks (a folder in use is named as such)."""
    from pathlib import Path

    from ..runfolder import LOCK
    from ..study.config import StudyError
    from ..study.runner import FOLDER

    folder = Path(out)
    FOLDER.check_path(folder)
    if (folder / LOCK).exists():  # locking it creates nothing: the study's own checks (in use first) run
        return
    manifest, _ = FOLDER.load(folder) if folder.is_dir() else (None, None)
    if manifest is None or manifest.get("status") != "complete":
        if manifest is None and folder.is_dir() and (folder / FOLDER.manifest).is_file():
            return  # a damaged manifest: the study's own check names it
        raise StudyError(f"{folder} holds no finished study; run without --report-only first")


def run(args: argparse.Namespace) -> int:
    from ..study.runner import load_study_file, report_only, run_study, study_kind

    kind = study_kind(args.study_kind)
    study = load_study_file(kind.name, args.study_file, args.sets)

    def say(msg: str) -> None:
        print(msg, flush=True)

    t0 = time.perf_counter()
    if args.report_only:
        _check_finished(args.out)
        report_only(study, args.out, log=say)
        return 0
    say(f"study {study.name}: {kind.parts_text(study)}, {study.seeds} seeds per point, {study.n_runs} runs")
    result = run_study(study, args.out, force=args.force, log=say, progress=args.progress and sys.stderr.isatty())
    say(f"study {study.name}: done in {time.perf_counter() - t0:.0f} s; report: {result.out_dir / 'report.md'}")
    return 0
