"""Running a study of any kind: the kinds' table, its parts on the sweep engine, its passes (resumable).

Contract::

    register_study_kind(kind)               # a kind defined outside the package: auvjax study NAME
    study_kind(name) -> StudyKind; study_kinds() -> {name: StudyKind}   # the table, built-ins first
    load_study_file(command, path, sets) -> study   # read, refuse another kind's file, check
    run_study(study, out_dir, *, force=False, log=None, progress=False, report=True) -> StudyRun
    report_only(study, out_dir, log=None) -> list[Path]   # rewrite the report of a finished study
    write_report(study, out_dir) -> list[Path]            # report.md, figures, summary.json

The built-in kinds are declared here (:data:`BUILTIN`): ``ultimate-bound``
(:mod:`auvjax.study.config`, the Theorem 1 pass :mod:`auvjax.study.suprema`), ``comm``,
``actuators`` and ``laws`` (:mod:`auvjax.study.stress`, the laws study's profile pass
:mod:`auvjax.study.laws`) and ``fleet`` (:mod:`auvjax.study.fleet`); a declaration is a
:class:`~auvjax.study.kind.StudyKind`.

Layout of ``out_dir``::

    study.json            the study file's text, its identity hash, status and timings
    store/<part>/         one sweep-engine folder per part (an axis, the law comparison, a
                          stress, a fleet size): results.nc, metrics over run; manifest.json
    store/<pass file>     what a kind's extra pass keeps (suprema.nc, profiles.nc), with the identity
    report.md, *.png      the kind's report (:func:`auvjax.study.kind.write_report`)

Every part is resumed by the engine (only missing chunks run); each pass runs once, after
the parts, and is skipped when its file carries the study's identity.

The folder follows :mod:`auvjax.runfolder`: locked while a study runs (a second ``auvjax
study`` on it exits 2 naming it), refused when ``study.json`` is another study's (unless
``--force``, which removes only what a study writes), every file written atomically, an
``OSError`` in one line. A rerun of a finished study whose parts and passes are intact
rewrites nothing, the report included (it is written only when missing); ``--report-only``
rewrites it.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from ..runfolder import FolderKind
from . import fleet, laws, stress
from .config import study_from_dict
from .kind import CheckedStudy, Report, StudyError, StudyKind, read_file, stored_with_identity
from .kind import write_report as write_kind_report
from .paths import MANIFEST, STORE
from .suprema import SUPREMA_PASS, run_suprema, sup_points

# ----------------------------------------------------------------------------- the kinds


def _bound_report(study, out: Path, manifest: Mapping[str, Any]) -> Report:
    from .report import report  # imported on use: matplotlib

    return report(study, out, manifest)


def _stress_report(study, out: Path, manifest: Mapping[str, Any]) -> Report:
    from .stress_report import report

    return report(study, out, manifest)


def _laws_report(study, out: Path, manifest: Mapping[str, Any]) -> Report:
    from .laws_report import report

    return report(study, out, manifest)


def _stress_claims(name: str):
    """A stress kind's claim on a file run with another command: its ``study`` key names this kind."""

    def claims(data: Mapping[str, Any], path: str | None, text: str | None, command: str) -> None:
        if stress.file_kind(data, path, command) == name:
            stress.refuse_declared(data, command, path, text, name)

    return claims


def _stress_reader(name: str):
    def read(data: Mapping[str, Any], path: str | None, text: str | None) -> CheckedStudy:
        if stress.file_kind(data, path, name) not in stress.KINDS:
            raise StudyError(
                f"{path} is an ultimate-bound study file: run it with `auvjax study ultimate-bound {path}`"
            )
        return stress.stress_from_dict(data, name, path=path, text=text)

    return read


def _fleet_claims(data: Mapping[str, Any], path: str | None, text: str | None, command: str) -> None:
    if data.get("study") == "fleet":
        raise StudyError(f"{path} is a fleet-size study file: run it with `auvjax study fleet {path}`")


def _fleet_reader(data: Mapping[str, Any], path: str | None, text: str | None) -> CheckedStudy:
    if data.get("study", "fleet") != "fleet" or "fleet" not in data:
        other = data.get("study", "ultimate-bound" if "axes" in data else None)
        hint = f": run it with `auvjax study {other} {path}`" if other else ""
        raise StudyError(f"{path} is not a fleet-size study file (it has no fleet = [...] list){hint}")
    return fleet.fleet_from_dict(data, path=path, text=text)


def _stresses(study) -> str:
    return f"{len(study.sweeps)} stresses"


#: The built-in kinds, in the order ``auvjax study --help`` lists them.
BUILTIN = (
    StudyKind(
        "ultimate-bound",
        "e_tail_max per gain, scaling laws, Theorem 1, laws compared",
        study_from_dict,
        passes=(SUPREMA_PASS,),
        report=_bound_report,
        parts=lambda study: f"{len(study.axes)} axes + law comparison",
    ),
    *(
        StudyKind(
            name,
            text,
            _stress_reader(name),
            claims=_stress_claims(name),
            passes=(laws.PROFILES_PASS,) if name == "laws" else (),
            report=_laws_report if name == "laws" else _stress_report,
            parts=_stresses,
        )
        for name, text in stress.KINDS.items()
    ),
    StudyKind(
        "fleet",
        "containment (e_tail_max, settle time) against the number of followers, generated fleets",
        _fleet_reader,
        example="fleet_size",
        claims=_fleet_claims,
        checks_others=False,
        report=fleet.report,
        parts=lambda study: f"{len(study.sweeps)} fleet sizes",
    ),
)
_KINDS: dict[str, StudyKind] = {kind.name: kind for kind in BUILTIN}


def register_study_kind(kind: StudyKind) -> StudyKind:
    """Add ``kind`` to the table: ``auvjax study NAME`` runs it (a parser built after this lists it).
    A name already taken is a :class:`StudyError`."""
    if kind.name in _KINDS:
        raise StudyError(f"a study kind named {kind.name!r} is registered already; give another name")
    _KINDS[kind.name] = kind
    return kind


def study_kinds() -> dict[str, StudyKind]:
    """The table of kinds by name: the built-ins, then the registered ones."""
    return dict(_KINDS)


def study_kind(name: str) -> StudyKind:
    if name not in _KINDS:
        raise StudyError(f"unknown study kind {name!r}; valid: {', '.join(_KINDS)}")
    return _KINDS[name]


def load_study_file(command: str, path: str | Path, sets: list[str] | tuple[str, ...] = ()) -> CheckedStudy:
    """The study file at ``path`` (``--set`` values applied) read by the kind ``command``; the
    other kinds first refuse a file that is theirs (naming the command that runs it), the
    most recently added first."""
    kind = study_kind(command)
    text, data = read_file(path, sets)
    if data.get("kind", "study") != "study":  # a sweep or tune file: name the command that runs it
        from ..configkind import take_kind

        take_kind(data, "study", str(path), StudyError)
    if kind.checks_others:
        for other in reversed(list(_KINDS.values())):
            if other.name != command and other.claims is not None:
                other.claims(data, str(path), text, command)
    return kind.read(data, str(path), text)


# --------------------------------------------------------------------------- the folder


@dataclasses.dataclass
class StudyRun:
    """What :func:`run_study` did: timings per part (seconds) and where the results are."""

    out_dir: Path
    timings: dict[str, dict[str, float]]
    wall_s: float


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


#: The folder rules of a study (:mod:`auvjax.runfolder`); a ``study.json`` from before it had a
#: ``format`` is read as one.
FOLDER = FolderKind(
    "study",
    MANIFEST,
    "auvjax-study/1",
    (MANIFEST, STORE, "report.md", "summary.json", "*.png"),
    error=StudyError,
    store_error=StudyError,
    legacy=True,
)
_RESUMES = "run the same command again: it resumes (what is stored is kept)"


def _prepare(out: Path, study: CheckedStudy, force: bool, say: Callable[[str], None]) -> dict[str, Any]:
    """The manifest to go on with (this study's, or a new one); refuse another study's folder."""
    manifest, problem = FOLDER.load(out)
    if force:
        FOLDER.clear(out)
        manifest = None
    else:
        FOLDER.refuse_other(out, manifest, study.identity, f"a different study ({(manifest or {}).get('name')!r})")
        if problem:  # every part and the suprema declare whose they are: the engine checks them
            say(f"{problem}: rebuilding it (each stored part is checked against this study)")
        elif manifest is None:
            FOLDER.refuse_foreign(out)
    return manifest or {"identity": study.identity, "created": _now(), "timings": {}}


#: The fewest runs per call a shared layout uses; parts whose runs have no larger common
#: divisor keep their own chunk sizes (and compile once per call size).
MIN_SHARED_CALL = 32


def shared_layout(sweeps: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, int | None]]:
    """The parts of a study laid out alike, so that they share one compile per controller.

    Parts with the same scenario, horizon, dtype and records form one family. Every part of a
    family batches the union of the family's axis fields (at the scenario's value where its own
    axes leave them), runs with the family's largest weight ring buffer, and calls the engine
    with one number of runs: the greatest common divisor of the parts' runs per controller,
    lowered to a divisor that fits every part's own chunk size (memory and the per-call cap of
    :func:`auvjax.sweep.plan.make_plan`); a family whose call would be under
    :data:`MIN_SHARED_CALL` keeps each part's own layout. The results are those of each part run alone, bit for bit
    (tested): a batched constant, a larger ring buffer for ``td_steps = 1`` and the chunk size
    change nothing but the compiles.

    Returns ``(sweeps, chunk_sizes)``, both keyed by part; a chunk size is ``None`` where the
    part keeps its own.
    """
    import jax

    from ..sweep.plan import make_plan, ring_capacity

    local = jax.local_devices()  # the per-call cap of the devices the parts will run on, as run_sweep plans
    families: dict[str, list[str]] = {}
    for part, sweep in sweeps.items():
        same = (sweep.scenario, sweep.x64, sweep.duration, sweep.dt, sweep.integrator, sweep.disturbance)
        key = json.dumps([*same, sweep.save_every], sort_keys=True, default=str)
        families.setdefault(key, []).append(part)
    out, sizes = dict(sweeps), dict.fromkeys(sweeps)
    for parts in families.values():
        if len(parts) < 2:
            continue
        members = [sweeps[p] for p in parts]
        fields = tuple(sorted({f for sw in members for axis in sw.axes for f in axis.fields}))
        capacity = max(ring_capacity(sw) for sw in members)
        laid = [dataclasses.replace(sw, batch_fields=fields, buffer_capacity=capacity) for sw in members]
        call = math.gcd(*(sw.n_runs // len(sw.controllers) for sw in laid))
        limit = min(
            g.chunk_size for sw in laid for g in make_plan(sw, n_devices=len(local), platform=local[0].platform).groups
        )
        call = max((d for d in range(1, min(call, limit) + 1) if call % d == 0), default=1)
        if call < MIN_SHARED_CALL:  # no call size to share: each part keeps its own layout
            continue
        for part, sw in zip(parts, laid):
            out[part] = sw
            sizes[part] = call
    return out, sizes


def run_study(
    study: CheckedStudy,
    out_dir: str | Path,
    *,
    force: bool = False,
    log: Callable[[str], None] | None = None,
    progress: bool = False,
    report: bool = True,
) -> StudyRun:
    """Run every part and pass of ``study`` into ``out_dir`` (resuming), then write the report.

    The folder is locked while it runs, and refused when it holds another study (unless
    ``force``: the study's own files are removed first). A finished study with intact parts
    and passes is read, not rewritten (its report is written only when missing;
    :func:`report_only` rewrites it). An ``OSError`` ends in one :class:`StudyError` line.
    """
    say = log or (lambda _msg: None)
    out = Path(out_dir)
    FOLDER.check_path(out)
    with FOLDER.os_errors(_RESUMES), FOLDER.lock(out, readonly_ok=True):
        return _run(study, study_kind(study.kind), out, force, say, progress, report)


def report_only(study: CheckedStudy, out_dir: str | Path, log: Callable[[str], None] | None = None) -> list[Path]:
    """Rewrite the report of the finished study in ``out_dir`` from its stored results (locked)."""
    out = Path(out_dir)
    with FOLDER.os_errors("run the same command again"), FOLDER.lock(out):
        manifest = FOLDER.read(out)
        if manifest is None or manifest.get("status") != "complete":
            raise StudyError(f"{out} holds no finished study; run without --report-only first")
        FOLDER.refuse_other(out, manifest, study.identity, f"a different study ({manifest.get('name')!r})")
        written = write_report(study, out)
    for p in written:
        (log or (lambda _msg: None))(f"wrote {p}")
    return written


def write_report(study: CheckedStudy, out_dir: str | Path) -> list[Path]:
    """Analyse the stored ``study`` and write its ``report.md``, figures and ``summary.json``."""
    return write_kind_report(study, out_dir, study_kind(study.kind))


def _run(
    study: CheckedStudy,
    kind: StudyKind,
    out: Path,
    force: bool,
    say: Callable[[str], None],
    progress: bool,
    report: bool,
) -> StudyRun:
    from ..sweep import run_sweep
    from ..sweep.manifest import read_manifest
    from ..sweep.runner import finished_plan

    manifest = _prepare(out, study, force, say)
    done = manifest.get("status") == "complete"  # finished: written again only where a part was repaired
    store = out / STORE
    if not done:
        manifest.update(name=study.name, text=study.text, path=study.path, status="running")
        FOLDER.write(out, manifest)
    timings: dict[str, dict[str, float]] = dict(manifest.get("timings", {}))
    t_start = time.perf_counter()
    repaired = False
    laid, calls = shared_layout({part: study.sweep(part) for part in study.sweeps})
    for part in study.sweeps:
        sweep = laid[part]
        say(f"[{part}] {sweep.n_runs} runs ({' x '.join(map(str, sweep.shape))}: {', '.join(sweep.dims)})")
        intact = finished_plan(sweep, store / part) is not None
        run_sweep(sweep, store / part, chunk_size=calls[part], log=lambda msg: say(f"  {msg}"), progress=progress)
        if intact and done:
            continue
        repaired = repaired or done
        engine = (read_manifest(store / part) or {}).get("timing", {})
        timings[part] = {
            "wall_s": engine.get("wall_s"),
            "compile_s": engine.get("compile_s"),
            "runs": sweep.n_runs,
            "run_steps": sweep.n_runs * sweep.n_steps,
        }
        manifest["timings"] = timings
        FOLDER.write(out, manifest)
    passes: dict[str, tuple[Path, float]] = {}
    for ps in kind.passes:  # each skipped when its file is this study's
        fresh = not stored_with_identity(store / ps.file, study.identity)
        t1 = time.perf_counter()
        path = ps.run(study, store, say)
        passes[ps.name] = (path, time.perf_counter() - t1)
        if ps.timing is None and (fresh or not done):
            timings[ps.name] = {"wall_s": passes[ps.name][1]}
        repaired = repaired or (done and fresh)
    if done and not repaired:
        if report and not (out / "report.md").is_file():
            _write_report(study, out, manifest, timings, say)
        else:
            say(f"study {study.name}: already complete: {out} (nothing rewritten; --report-only rewrites the report)")
        return StudyRun(out, timings, time.perf_counter() - t_start)
    for ps in kind.passes:
        if ps.timing is not None:
            timings[ps.name] = ps.timing(*passes[ps.name])
    manifest.update(timings=timings, status="complete", finished=_now())
    FOLDER.write(out, manifest)
    if report:
        _write_report(study, out, manifest, timings, say)
    return StudyRun(out, timings, time.perf_counter() - t_start)


def _write_report(
    study: CheckedStudy, out: Path, manifest: dict[str, Any], timings: dict, say: Callable[[str], None]
) -> None:
    t0 = time.perf_counter()
    for p in write_report(study, out):
        say(f"wrote {p}")
    timings["report"] = {"wall_s": time.perf_counter() - t0}
    manifest["timings"] = timings
    FOLDER.write(out, manifest)


__all__ = [
    "BUILTIN",
    "FOLDER",
    "MIN_SHARED_CALL",
    "StudyRun",
    "load_study_file",
    "register_study_kind",
    "report_only",
    "run_study",
    "run_suprema",  # the Theorem 1 pass, in auvjax.study.suprema since the framework
    "shared_layout",
    "study_kind",
    "study_kinds",
    "sup_points",
    "write_report",
]
