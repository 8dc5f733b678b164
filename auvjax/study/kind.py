"""A study kind is a declaration; the framework reads its file, names it, runs it and reports it.

Contract::

    StudyKind(name, help, read, ...)        # a kind: its reader, extra passes, report, summary
    StudyFile(data, path, text)             # the common keys of a study file, checked once
    CheckedStudy(kind=, name=, ..., sweeps=)   # what a reader returns: the parts as sweep dicts
    identity(data, analysis_keys, display_keys) -> str   # the hash that names the runs
    stored_with_identity(path, identity) -> bool         # a pass's file is this study's
    write_report(study, out_dir, kind) -> list[Path]     # report.md + summary.json (the skeleton)

A kind declares what is its own and nothing else: its top-level keys (beyond the common ones
of :data:`COMMON_KEYS`), how it builds its *parts* (one sweep-file dict per part, run on the
sweep engine), optional extra *passes* over the stored runs (the Theorem 1 suprema, the laws
study's NN-error profiles), and its report (sections and ``summary.json``). The framework
(:mod:`auvjax.study.runner`, which also holds the table of kinds) does the rest once for every kind:
reads the file (``--set`` applied), checks the common keys through :class:`StudyFile`,
computes the identity, runs the parts and passes with skip-if-stored under the folder's lock,
and writes ``report.md`` and ``summary.json`` atomically.

The common keys and their checks (one line each, naming the key, exit 2)::

    name, description
    scenario = "paper"; [set]                  # the scenario and its overrides
    duration, dt, seed = 0, x64 = false, integrator = "rk4"    # the horizon (the scenario's)
    seeds = N                                  # disturbance seeds per point (>= 2)
    controllers = [{ law, feedback }, ...]
    [contain] metric; threshold; fraction      # when a run contains
    [report] metrics = [...]
    [stats] n_boot = 2000; level = 0.95        # bootstrap resamples and interval level

The identity hashes the file's data without the keys that change only the analysis (the
kind's ``analysis_keys``; ``name`` and ``description`` always), so that editing those needs
only ``--report-only``: the hashes are those of the studies written before the framework.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, ClassVar

from ..experiment import ConfigError

#: A study file that cannot be run (one line on stderr, exit code 2).
StudyError = ConfigError

#: The keys that name a study and its scenario.
SCENARIO_KEYS = ("name", "description", "scenario", "set")
#: The horizon and seeds of every run.
RUN_KEYS = ("duration", "dt", "seed", "seeds", "x64", "integrator")
#: The laws and the analysis.
TABLE_KEYS = ("controllers", "contain", "report", "stats")
#: The keys every kind may read through :class:`StudyFile` (a kind lists which it takes).
COMMON_KEYS = (*SCENARIO_KEYS, *RUN_KEYS, *TABLE_KEYS)
#: The horizon keys handed to every part's sweep as they are.
HORIZON = ("duration", "dt", "seed", "x64", "integrator")


def where(path: str | None, text: str | None, key: str) -> str:
    """``path:line`` of ``key`` in a study file (:func:`auvjax.sweep.toml.where`)."""
    from ..sweep.toml import where as _where

    return _where(path, text, key)


def read_file(path: str | Path, sets: Sequence[str] = ()) -> tuple[str, dict[str, Any]]:
    """``(text, data)`` of the study file at ``path`` with ``--set`` values applied
    (:func:`auvjax.configkind.read_with_sets`); an unreadable file is a :class:`StudyError`."""
    from ..configkind import read_with_sets
    from ..scenario import ScenarioError

    try:
        return read_with_sets(path, sets, StudyError)
    except ScenarioError as exc:
        raise StudyError(str(exc).replace("sweep file", "study file")) from None


def identity(
    data: Mapping[str, Any], analysis_keys: Sequence[str] = (), display_keys: Mapping[str, Sequence[str]] = {}
) -> str:
    """SHA-256 of what the runs depend on: ``data`` without ``name``, ``description`` and the
    ``analysis_keys``; in each table of named tables in ``display_keys`` (``stress``), each
    named table without those keys. JSON with sorted keys, as every study before the framework."""
    kept = {k: v for k, v in data.items() if k not in ("name", "description", *analysis_keys)}
    for table, keys in display_keys.items():
        kept[table] = {name: {k: v for k, v in sub.items() if k not in keys} for name, sub in data[table].items()}
    return hashlib.sha256(json.dumps(kept, sort_keys=True).encode()).hexdigest()


def stored_with_identity(path: Path, ident: str) -> bool:
    """Whether the netCDF file at ``path`` carries ``ident`` (a missing or damaged file does not)."""
    import xarray as xr

    try:
        with xr.open_dataset(path, engine="h5netcdf") as old:
            return old.attrs.get("identity") == ident
    except MemoryError:
        raise
    except Exception:  # noqa: BLE001 - missing or unreadable
        return False


@dataclasses.dataclass(frozen=True, eq=False, kw_only=True)
class CheckedStudy:
    """A checked study of any kind: what the framework needs (a kind's class adds its own fields).

    ``sweeps`` maps a part name to its sweep-file dict (in the order the parts run); ``checked``
    holds the :class:`~auvjax.sweep.Sweep` of each, built by :meth:`StudyFile.check_parts`.
    """

    kind: str
    name: str
    description: str
    path: str | None
    text: str | None
    data: Mapping[str, Any]
    seeds: int
    sweeps: Mapping[str, Mapping[str, Any]]
    checked: dict[str, Any] = dataclasses.field(default_factory=dict, repr=False)
    #: Keys that change the analysis only (left out of the identity); a class attribute.
    analysis_keys: ClassVar[tuple[str, ...]] = ()
    #: Named tables whose display keys are left out of the identity; a class attribute.
    display_keys: ClassVar[Mapping[str, tuple[str, ...]]] = {}

    @property
    def identity(self) -> str:
        """Hash of what the runs depend on (:func:`identity`)."""
        return identity(self.data, self.analysis_keys, self.display_keys)

    @property
    def command(self) -> str:
        return f"auvjax study {self.kind}"

    @property
    def n_runs(self) -> int:
        """Runs over every part."""
        return sum(self.sweep(p).n_runs for p in self.sweeps)

    def sweep(self, part: str):
        """The checked :class:`~auvjax.sweep.Sweep` of one part."""
        if part not in self.checked:
            from ..sweep import sweep_from_dict

            return sweep_from_dict(self.sweeps[part], path=self.path, text=self.text)
        return self.checked[part]


class StudyFile:
    """The parsed file of a study, with one check of each common key (module docstring).

    Every check raises a :class:`StudyError` naming the key's line (``err``). ``unknown`` is how a
    table's unknown keys are said: ``"list"`` (every key, at the table) or ``"each"`` (the first,
    at its own line).
    """

    def __init__(
        self, data: Mapping[str, Any], path: str | None = None, text: str | None = None, unknown: str = "list"
    ) -> None:
        self.data, self.path, self.text, self.unknown = data, path, text, unknown

    def where(self, key: str) -> str:
        return where(self.path, self.text, key)

    def err(self, key: str, problem: str) -> StudyError:
        return StudyError(f"{self.where(key)}: {problem}")

    def take_top(self, keys: Sequence[str]) -> None:
        """Refuse another kind of config file and any top-level key not in ``keys``."""
        from ..configkind import take_top

        self.data = take_top(self.data, "study", self.path, tuple(keys), StudyError, self.where)

    def table(self, key: str, allowed: Sequence[str], value: Any = None) -> dict[str, Any]:
        """The table ``key`` (``value`` if given, else the file's, default empty), its keys in ``allowed``."""
        value = self.data.get(key, {}) if value is None else value
        if not isinstance(value, dict):
            raise self.err(key, f"{key} must be a table")
        extra = sorted(set(value) - set(allowed))
        if extra and self.unknown == "each":
            raise self.err(f"{key}.{extra[0]}", f"unknown key {extra[0]!r} in [{key}]; valid: {', '.join(allowed)}")
        if extra:
            raise self.err(key, f"unknown key(s) {extra} in [{key}]; valid: {list(allowed)}")
        return value

    def seeds(self, default: int, per: str | None = None) -> int:
        """``seeds``: an integer >= 2 (``per``: what one seed set is, for the message)."""
        seeds = self.data.get("seeds", default)
        if not isinstance(seeds, int) or isinstance(seeds, bool) or seeds < 2:
            what = f"disturbance seeds per {per}; " if per else ""
            raise self.err("seeds", f"seeds must be an integer >= 2 ({what}got {seeds!r})")
        return seeds

    def stats(self, min_level: float | None = None) -> tuple[int, float]:
        """``[stats]``: ``(n_boot, level)``; ``level`` in ``(0, 1)``, or ``[min_level, 1)``."""
        st = self.table("stats", ("n_boot", "level"))
        n_boot, level = st.get("n_boot", 2000), st.get("level", 0.95)
        if not isinstance(n_boot, int) or isinstance(n_boot, bool) or n_boot < 100:
            raise self.err("stats.n_boot", f"n_boot must be an integer >= 100 (got {n_boot!r})")
        low = (lambda v: v > 0) if min_level is None else (lambda v: v >= min_level)
        if not isinstance(level, float) or not (low(level) and level < 1):
            span = "(0, 1)" if min_level is None else f"[{min_level:g}, 1)"
            raise self.err("stats.level", f"level must be a number in {span} (got {level!r})")
        return n_boot, level

    def threshold(self, contain: Mapping[str, Any]) -> float:
        """``contain.threshold``: a number > 0 (default 0.1)."""
        threshold = contain.get("threshold", 0.1)
        if not isinstance(threshold, (int, float)) or isinstance(threshold, bool) or not threshold > 0:
            raise self.err("contain.threshold", f"threshold must be a number > 0 (got {threshold!r})")
        return float(threshold)

    def metrics(self, key: str, value: Any, nonempty: bool = True) -> list[str]:
        """A list of metric names at ``key`` (``report.metrics``, ``compare.metrics``)."""
        if not isinstance(value, list) or (nonempty and not value) or not all(isinstance(m, str) for m in value):
            detail = f" (got {value!r})" if nonempty else ""
            raise self.err(key, f"metrics must be a list of metric names{detail}")
        return value

    def controllers(self, default: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
        """``controllers``: a non-empty list of tables ``{ law, feedback }``."""
        controllers = self.data.get("controllers", [dict(c) for c in default])
        if not isinstance(controllers, list) or not controllers or not all(isinstance(c, dict) for c in controllers):
            raise self.err("controllers", "controllers lists tables, e.g. [{ law = 'pndsc', feedback = 'state' }]")
        return controllers

    def horizon(self, keys: Sequence[str] = HORIZON) -> dict[str, Any]:
        """The file's values of ``keys`` (the horizon, and the scenario where a kind shares it)."""
        return {k: self.data[k] for k in keys if k in self.data}

    def name(self, default: str) -> str:
        return str(self.data.get("name", Path(self.path).stem if self.path else default))

    def study(self, cls: type, name: str, seeds: int, sweeps: Mapping[str, Mapping[str, Any]], **own: Any):
        """The checked study of class ``cls`` (a :class:`CheckedStudy`): the file's fields and ``own``."""
        own.update(name=name, seeds=seeds, sweeps=sweeps, path=self.path, text=self.text, data=self.data)
        return cls(description=str(self.data.get("description", "")), **own)

    def run_spec(self, spec: Mapping[str, Any], names: Mapping[str, str] | None = None):
        """The scenario, horizon and law of ``spec`` checked once (:func:`auvjax.experiment.parse_run_spec`)."""
        from ..experiment import parse_run_spec

        kw = {"names": names} if names else {}
        return parse_run_spec(spec, where=self.where, base=Path(self.path).parent if self.path else None, **kw)

    def check_parts(
        self,
        study: CheckedStudy,
        scenario: Any = None,
        name_error: Callable[[str, Exception], StudyError] | None = None,
        then: Callable[[str], None] | None = None,
    ) -> None:
        """Every part's sweep checked by the sweep engine before anything runs (into ``study.checked``);
        ``name_error(part, exc)`` turns an error that is not a :class:`StudyError` into one;
        ``then(part)`` checks what the kind checks on a part's sweep, right after it."""
        from ..sweep import sweep_from_dict

        kw = {"scenario": scenario} if scenario is not None else {}
        for part, sub in study.sweeps.items():
            try:
                study.checked[part] = sweep_from_dict(sub, path=self.path, text=self.text, **kw)
            except Exception as exc:
                if name_error is None or isinstance(exc, StudyError):
                    raise
                raise name_error(part, exc) from None
            if then is not None:
                then(part)


@dataclasses.dataclass(frozen=True)
class StudyPass:
    """An extra pass over the stored runs, after the parts: it writes ``store/<file>``.

    ``run(study, store, log)`` skips when the file is this study's (:func:`stored_with_identity`);
    ``timing(path, measured_s)`` reads the pass's timing from its file (``None``: the framework's
    measured wall time, recorded when the pass ran).
    """

    name: str
    file: str
    run: Callable[[Any, Path, Callable[[str], None]], Path]
    timing: Callable[[Path, float], dict[str, Any]] | None = None


@dataclasses.dataclass(frozen=True)
class Report:
    """What a kind's report hook returns: the lines of ``report.md``, ``summary.json`` and the
    other files it wrote (figures)."""

    lines: list[str]
    summary: Mapping[str, Any]
    written: list[Path] = dataclasses.field(default_factory=list)


@dataclasses.dataclass(frozen=True)
class StudyKind:
    """A study kind (module docstring), run as ``auvjax study NAME STUDY.toml --out DIR``.

    - ``read(data, path, text)``: the checked study (a :class:`CheckedStudy`); the file is
      refused there, in one line, when it is not this kind's;
    - ``claims(data, path, text, command)``: run before another kind reads a file: raise (or
      ``None``) when the file is this kind's, naming the command that runs it;
    - ``passes``: extra passes after the parts, in order (:class:`StudyPass`);
    - ``report(study, out, manifest)``: a :class:`Report`; ``None``: the framework's skeleton
      with ``sections(study, out)`` (extra markdown lines) and ``summary(study, out)``;
    - ``parts(study)``: how the command's first line counts the parts.
    """

    name: str
    help: str
    read: Callable[[Mapping[str, Any], str | None, str | None], CheckedStudy]
    example: str | None = None
    description: str | None = None
    claims: Callable[[Mapping[str, Any], str | None, str | None, str], None] | None = None
    checks_others: bool = True
    passes: tuple[StudyPass, ...] = ()
    report: Callable[[Any, Path, Mapping[str, Any]], Report] | None = None
    sections: Callable[[Any, Path], list[str]] | None = None
    summary: Callable[[Any, Path], Mapping[str, Any]] | None = None
    parts: Callable[[Any], str] | None = None

    @property
    def example_file(self) -> str:
        """The shipped file named in the command's help (``sweeps/study/<example>.toml``)."""
        return self.example or self.name.replace("-", "_")

    def parts_text(self, study: Any) -> str:
        n = len(study.sweeps)
        return self.parts(study) if self.parts else f"{n} part{'' if n == 1 else 's'}"


def study_line(label: str, study: CheckedStudy) -> str:
    """``LABEL `name`: description``, the first line of "What was run"."""
    return f"{label} `{study.name}`{': ' + study.description if study.description else ''}"


def scenario_line(data: Mapping[str, Any]) -> str:
    """The scenario a study's file names, with its overrides."""
    return f"- Scenario `{data.get('scenario', 'paper')}` with overrides {json.dumps(data.get('set', {}))}."


def run_text(sweep: Any) -> str:
    """One run's horizon: ``T s at dt = h s (N steps, dtype, integrator)``."""
    dtype = "float64" if sweep.x64 else "float32"
    return f"{sweep.duration:g} s at dt = {sweep.dt:g} s ({sweep.n_steps} steps, {dtype}, {sweep.integrator})"


def part_table(
    study: CheckedStudy,
    timings: Mapping[str, Any],
    head: Sequence[str],
    cells: Mapping[str, Sequence[Any]],
    compile_s: bool = True,
) -> list[str]:
    """A report's table of parts: the columns ``head`` (the part's, then what ``cells`` give
    each part), then its runs and wall time (and the compile seconds of that, with
    ``compile_s``) from the manifest's ``timings``."""
    from ..reporting import fmt

    columns = [*head, "runs", "wall (s)", *(["of which compile (s)"] if compile_s else [])]
    rows = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for part, cell in cells.items():
        t = timings.get(part, {})
        wall = [fmt(t.get("wall_s"), ".4g", nan="—", inf=("∞", "−∞"))]
        if compile_s:
            wall.append(fmt(t.get("compile_s"), ".3g", nan="—", inf=("∞", "−∞")))
        rows.append("| " + " | ".join(map(str, [part, *cell, study.sweep(part).n_runs, *wall])) + " |")
    return rows


def what_was_run(label: str, study: CheckedStudy, heading: str = "## What was run") -> list[str]:
    """The opening lines of a report's "What was run": the heading and :func:`study_line`."""
    return [heading, "", study_line(label, study), ""]


def rerun_block(study: CheckedStudy, out: Path) -> list[str]:
    """The command that reruns ``study`` into ``out``, as a shell block."""
    return ["```sh", f"{study.command} {study.path or 'STUDY.toml'} --out {out}", "```", ""]


def manifest_note(hash_word: str = "identity") -> str:
    """The Files line of the study's manifest and summary."""
    from .paths import MANIFEST

    return f"- `{MANIFEST}`: the study file, its {hash_word} and timings; `summary.json`: the numbers of this report."


def skeleton(kind: StudyKind, study: CheckedStudy, out: Path, manifest: Mapping[str, Any]) -> Report:
    """The framework's report: what was run (with a per-part table), the kind's sections, how
    to rerun it, the files; ``summary.json`` is the kind's summary with the study's name and kind."""
    from .paths import STORE

    first = study.sweep(next(iter(study.sweeps)))
    timings = manifest.get("timings", {})
    lines = [
        f"# {kind.name} study `{study.name}`",
        "",
        *what_was_run("Study", study),
        scenario_line(study.data),
        f"- Each run: {run_text(first)}; {study.seeds} seeds per point.",
        "",
        *part_table(study, timings, ("part",), dict.fromkeys(study.sweeps, ())),
    ]
    lines += ["", "Rerun (resumes: only missing chunks are simulated):", "", *rerun_block(study, out)]
    lines += kind.sections(study, out) if kind.sections else []
    lines += [
        "## Files",
        "",
        f"- `{STORE}/<part>/results.nc`: every run's metrics (open with `auvjax.sweep.open_results`).",
        manifest_note(),
        "",
    ]
    summary = {"study": study.name, "kind": kind.name, **(kind.summary(study, out) if kind.summary else {})}
    return Report(lines, summary)


def write_report(study: CheckedStudy, out_dir: str | Path, kind: StudyKind) -> list[Path]:
    """Write ``report.md`` and ``summary.json`` of the stored ``study`` into ``out_dir`` (atomically);
    returns the files written, the kind's figures first."""
    from .. import _io
    from .paths import MANIFEST

    out = Path(out_dir)
    manifest = json.loads((out / MANIFEST).read_text()) if (out / MANIFEST).is_file() else {}
    report = kind.report(study, out, manifest) if kind.report else skeleton(kind, study, out, manifest)
    _io.write_bytes_atomic(out / "report.md", "\n".join(report.lines).encode())
    _io.write_json_atomic(out / "summary.json", report.summary)
    return [*report.written, out / "report.md", out / "summary.json"]
