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
    p = sub.add_parser(
        "study", help="studies over many runs (ultimate-bound, comm, actuators, laws, fleet)", description=__doc__
    )
    kinds = p.add_subparsers(dest="study_kind", required=True, metavar="KIND")
    from ..study.stress import KINDS

    helps = {
        "ultimate-bound": "e_tail_max per gain, scaling laws, Theorem 1, laws compared",
        **KINDS,
        "fleet": "containment (e_tail_max, settle time) against the number of followers, generated fleets",
    }
    for kind, text in helps.items():
        example = {"fleet": "fleet_size"}.get(kind, kind.replace("-", "_"))  # the shipped file's name
        q = kinds.add_parser(kind, help=text, description=__doc__)
        q.add_argument("study_file", metavar="STUDY.toml", help=f"study file, e.g. sweeps/study/{example}.toml")
        q.add_argument("--out", required=True, metavar="DIR", help="study folder (store, PNGs, report.md)")
        q.add_argument("--force", action="store_true", help="discard a different study already in DIR")
        q.add_argument("--report-only", action="store_true", help="rewrite the report of a finished study in DIR")
        q.add_argument("--progress", action="store_true", help="progress bars (stderr)")
        add_file_sets_arg(q, "seeds=8", "part of the study's identity")
        add_devices_arg(q)
        q.set_defaults(func=run, command="study")


def _load(path: str, sets: list[str], kind: str = "ultimate-bound"):
    """The study file at ``path`` with ``--set`` values applied (as ``auvjax.study.load_study``,
    or ``auvjax.study.stress.load_stress`` for ``kind`` comm and actuators)."""
    from ..configkind import read_with_sets
    from ..scenario import ScenarioError
    from ..study.config import StudyError, study_from_dict
    from ..study.stress import KINDS, stress_from_dict

    try:
        text, data = read_with_sets(path, sets, StudyError)
    except StudyError:
        raise
    except ScenarioError as exc:
        raise StudyError(str(exc).replace("sweep file", "study file")) from None
    if data.get("study") == "fleet" or kind == "fleet":  # the fleet-size study (auvjax.study.fleet)
        from ..study.fleet import fleet_from_dict

        if kind != "fleet":
            raise StudyError(f"{path} is a fleet-size study file: run it with `auvjax study fleet {path}`")
        if data.get("study", "fleet") != "fleet" or "fleet" not in data:
            other = data.get("study", "ultimate-bound" if "axes" in data else None)
            hint = f": run it with `auvjax study {other} {path}`" if other else ""
            raise StudyError(f"{path} is not a fleet-size study file (it has no fleet = [...] list){hint}")
        return fleet_from_dict(data, path=str(path), text=text)
    bound_file = "stress" not in data and "axes" in data  # an ultimate-bound file has [axes], a stress file [stress.*]
    if "stress" in data and data.get("study", kind) not in KINDS:
        raise StudyError(f"{path}: study = {data.get('study')!r}: unknown study kind; valid: {', '.join(KINDS)}")
    declared = data.get("study", None if bound_file else kind if kind in KINDS else None)
    if declared in KINDS:
        return stress_from_dict(data, kind, path=str(path), text=text)
    if kind in KINDS:
        raise StudyError(f"{path} is an ultimate-bound study file: run it with `auvjax study ultimate-bound {path}`")
    return study_from_dict(data, path=str(path), text=text)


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
    from ..study import run_study
    from ..study.runner import report_only

    study = _load(args.study_file, args.sets, args.study_kind)

    def say(msg: str) -> None:
        print(msg, flush=True)

    t0 = time.perf_counter()
    if args.report_only:
        _check_finished(args.out)
        report_only(study, args.out, log=say)
        return 0
    n = sum(study.sweep(p).n_runs for p in study.sweeps)
    if hasattr(study, "axes"):
        parts = f"{len(study.axes)} axes + law comparison"
    else:
        parts = f"{len(study.sweeps)} {'fleet sizes' if study.kind == 'fleet' else 'stresses'}"
    say(f"study {study.name}: {parts}, {study.seeds} seeds per point, {n} runs")
    result = run_study(study, args.out, force=args.force, log=say, progress=args.progress and sys.stderr.isatty())
    say(f"study {study.name}: done in {time.perf_counter() - t0:.0f} s; report: {result.out_dir / 'report.md'}")
    return 0
