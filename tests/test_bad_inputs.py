"""Every bad input gets one line: exit code 2, one line on stderr, no traceback, no file written.

One table, :data:`CASES`: each row is a command line (after ``auvjax``), a fragment its
error line must contain, and the files to create first in the (temporary) working folder.
Every row runs in this process through :func:`auvjax.cli.main`, in its own working folder,
its stdout and stderr captured, after :func:`jax.clear_caches`: anything JAX traces or
compiles while the row runs is written to its stderr as a line of its own (as
``JAX_LOG_COMPILES=1`` would), which breaks the one-line rule, so the table also checks that
every refusal comes before anything is computed; an exception that escapes ``main`` is its
traceback on stderr. The rows marked ``process=True`` (a few of each kind, and those that set
the host devices, which only a new process can) run as a new user runs them as well: in a
subprocess (``python -m auvjax.cli``) with ``JAX_LOG_COMPILES=1``, two at a time. To add a
case, add a row (setup files go in ``files``, as text or bytes, relative to the working folder).

Also here: the Python API's refusal of seeds outside 0..2**32-1 (they would wrap).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import subprocess
import sys
import traceback
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import numpy as np
import pytest

import auvjax
from auvjax.cli import main
from auvjax.engine import run_batch
from auvjax.scenario import paper_scenario

TIMEOUT = 120


@dataclasses.dataclass(frozen=True)
class Case:
    args: tuple[str, ...]  # after ``auvjax``
    expect: str  # fragment of the one error line
    files: tuple[tuple[str, str | bytes | None], ...] = ()  # (path, text | bytes | None: a folder)
    process: bool = False  # also run in a subprocess (python -m auvjax.cli)

    @property
    def id(self) -> str:
        return " ".join(self.args)[:80]


def _scenario_with(**changes) -> str:
    data = paper_scenario()
    data.update(changes)
    return json.dumps(data)


EXISTING = (("folder", None), ("afile", "not a folder\n"))


def _axes(lines: str) -> str:
    return f"duration = 0.01\n[axes]\n{lines}\n"


SWEEP_SET_GAINS = '[set]\ngains = "x"\n\n[axes]\nk1 = [4.0, 5.0]\n'
REPO = Path(__file__).resolve().parents[1]
STUDY = (("study.toml", (REPO / "sweeps" / "study" / "ultimate_bound.toml").read_text()),)
TUNE = (("tune.toml", (REPO / "sweeps" / "tune" / "paper.toml").read_text()),)


def _netcdf(attrs: dict, **variables) -> bytes:
    """A small netCDF file (as the store writes them) with ``attrs`` and ``variables`` over ``run``."""
    import xarray as xr

    data = {k: ("run", np.asarray(v)) for k, v in variables.items()}
    return bytes(xr.Dataset(data, coords={"run": np.arange(2)}, attrs=attrs).to_netcdf(engine="h5netcdf"))


#: What a report folder may hold instead of its merged results: a chunk file (what a user copies
#: by hand), another program's netCDF file, a merge of some runs only, text, nothing.
CHUNK_FILE = _netcdf({"identity": "0" * 64, "chunk": 0, "group": 0}, e_tail_max=[0.1, 0.2], diverged=[0, 0])
FOREIGN_NC = _netcdf({"title": "not auvjax"}, temperature=[1.0, 2.0])
PART_MERGE = _netcdf(
    {"identity": "0" * 64, "dims": '["controller", "k1"]', "shape": "[1, 4]"},
    e_tail_max=[0.1, 0.2],
    diverged=[0, 0],
    controller=["pndsc/state"] * 2,
    k1=[4.0, 5.0],
)

CASES: tuple[Case, ...] = (
    # 1. wrong JSON types anywhere in the scenario (--set and scenario files)
    Case(("simulate", "--set", 'gains="x"'), "gains must be a table (JSON object)", process=True),
    Case(
        ("simulate", "--scenario", "null_model.json"),
        "model must be a table",
        (("null_model.json", _scenario_with(model=None)),),
    ),
    Case(("simulate", "--scenario", "list.json"), "must be a JSON object", (("list.json", "[1, 2]"),)),
    Case(("simulate", "--set", 'gains.kappa="x"'), "gains.kappa must be a number or a list of numbers"),
    Case(("simulate", "--set", "gains.k1=null"), "gains.k1 must be a number or a list of numbers"),
    Case(("simulate", "--set", "gains.K1_observer={}"), "gains.K1_observer must be a number"),
    Case(("simulate", "--set", "time.dt=[0.001]"), "time.dt must be a number > 0"),
    Case(("simulate", "--set", "time={}"), "time.duration must be a number > 0"),
    Case(("simulate", "--set", "n_followers=true"), "n_followers must be an integer >= 1"),
    Case(("simulate", "--set", "nn.n_hidden=null"), "nn.n_hidden must be an integer >= 1"),
    Case(("simulate", "--set", "adjacency=[[null]]"), "adjacency must be a number or a list of numbers"),
    Case(("simulate", "--set", 'gains="x"', "--set", "gains.kappa=0.5"), "gains is 'x', not a table"),
    Case(("sweep", "set_gains.toml", "--dry-run"), "gains must be a table", (("set_gains.toml", SWEEP_SET_GAINS),)),
    # 2. files that are not UTF-8
    Case(
        ("simulate", "--scenario", "latin1.json"),
        "not UTF-8 text (byte 0xe9 on line 2)",
        (("latin1.json", b'{\n"name": "\xe9"}'),),
    ),
    Case(
        ("sweep", "latin1.toml", "--dry-run"),
        "not UTF-8 text (byte 0xe9 on line 1)",
        (("latin1.toml", b'name = "\xe9"\n'),),
        process=True,
    ),
    # 3. unsupported law/feedback combination
    Case(("simulate", "--law", "ndsc", "--feedback", "output"), "supported: --law pndsc --feedback state"),
    # 4. outputs that name an existing folder (or a path through a file)
    Case(("simulate", "--out", "folder"), "--out 'folder' is an existing folder", EXISTING, process=True),
    Case(("simulate", "--metrics-json", "folder"), "--metrics-json 'folder' is an existing folder", EXISTING),
    Case(("simulate", "--plot", "afile"), "--plot 'afile' is an existing file", EXISTING),
    Case(("simulate", "--out", "afile/run.npz"), "is a file, not a folder", EXISTING),
    Case(("simulate", "--plot", "afile/figs"), "is a file, not a folder", EXISTING),
    Case(("simulate", "--out", "x.npz", "--metrics-json", "x.npz"), "name the same file"),
    # 5. an option the chosen feedback ignores
    Case(("simulate", "--feedback", "output", "--predictor-init", "nu"), "drop --predictor-init"),
    # 6. seeds outside 0..2**32-1
    Case(("simulate", "--seed", "-1"), "--seed must lie in 0..4294967295 (got -1)"),
    Case(("simulate", "--seed", "4294967296"), "--seed must lie in 0..4294967295"),
    # 7. horizons: non-finite, too many steps for the int32 counter, shorter than one step
    Case(("simulate", "--duration", "inf"), "--duration must be a finite number > 0"),
    Case(("simulate", "--duration", "nan"), "--duration must be a finite number > 0 (got nan)"),
    Case(("simulate", "--duration", "0"), "--duration must be a number > 0"),
    Case(("simulate", "--duration", "1e9"), "more than the 2147483647 a run can take"),
    Case(("simulate", "--dt", "1e-300"), "more than the 2147483647 a run can take"),
    Case(("simulate", "--dt", "2", "--duration", "1"), "--duration (1) is shorter than one step --dt (2)"),
    Case(("simulate", "--set", "time.duration=1e300"), "time.duration 1e+300 s at time.dt 0.001 s"),
    # 8. records that would not fit in memory
    Case(("simulate", "--save-every", "1", "--duration", "1e5", "--max-memory", "4G"), "use a larger --save-every >= "),
    Case(("simulate", "--save-every", "1", "--duration", "2e6"), "of records, above half this machine's memory"),
    Case(("simulate", "--save-every", "0"), "--save-every must be >= 1"),
    Case(("simulate", "--max-memory", "lots"), "--max-memory 'lots'", process=True),
    # 9. a weight ring buffer that would not fit in memory
    Case(("simulate", "--set", "gains.td_steps=100000000000"), "gains.td_steps = 100000000000 needs a"),
    Case(("simulate", "--set", "gains.td_steps=1000000", "--max-memory", "100M"), "above --max-memory 100M"),
    # 10. the channel of docs/model.md §15: bounds, probabilities, modes; --animate formats
    Case(
        ("simulate", "--set", "comm.delay_steps=9", "--set", "comm.max_delay_steps=4"),
        "comm.delay_steps must lie in [0",
    ),
    Case(("simulate", "--set", "comm.period_steps=0"), "comm.period_steps must be >= 1"),
    Case(("simulate", "--set", 'comm.loss={"model": "bernoulli", "p": 2}'), "comm.loss.p must be probabilities"),
    Case(("simulate", "--set", 'comm.acoustic={"sound_speed": 1500}'), "comm.acoustic needs comm.max_delay_steps"),
    Case(("simulate", "--set", 'switching={"modes": [], "dwell_s": 1}'), "switching.modes must be a non-empty list"),
    Case(("simulate", "--animate", "run.avi"), "the file must end in .gif or .mp4"),
    Case(
        ("sweep", "s.toml", "--out", "o"),
        "the channel of docs/model.md §15 is off",
        (("s.toml", _axes('"comm.delay_steps" = [0, 5]')),),
        process=True,
    ),
    # sweeps: sizes checked before anything is allocated, seeds and flags that would be misread
    Case(
        ("sweep", "size1.toml", "--dry-run"),
        "is too large",
        (("size1.toml", _axes("k1 = { linspace = [1.0, 2.0, 10000000000] }")),),
    ),
    Case(
        ("sweep", "size3.toml", "--dry-run"),
        "is too large",
        (("size3.toml", _axes("seed = { count = 100000000000 }")),),
    ),
    Case(("sweep", "size4.toml", "--dry-run"), "td_steps", (("size4.toml", _axes("td_steps = [100000000]")),)),
    Case(
        ("sweep", "size5.toml", "--dry-run"), "logspace", (("size5.toml", _axes("Gamma = { logspace = [1, 400, 3] }")),)
    ),
    Case(("sweep", "size6.toml", "--dry-run"), "seed", (("size6.toml", "seed = 4294967296\n" + _axes("k1 = [1.0]")),)),
    Case(
        ("sweep", "size7.toml", "--dry-run"),
        "relative",
        (("size7.toml", _axes('k1 = { values = [1.0], relative = "yes" }')),),
    ),
    Case(("sweep", "size8.toml", "--dry-run"), "2147483647", (("size8.toml", "duration = 1e9\n[axes]\nk1 = [1.0]\n"),)),
    Case(
        ("sweep", "procs.toml", "--out", "o", "--num-processes", "0"),
        "--num-processes must be >= 1",
        (("procs.toml", _axes("k1 = [1.0]")),),
    ),
    Case(
        ("sweep", "procs.toml", "--out", "o", "--num-processes", "2", "--process-id", "2"),
        "--process-id must lie in 0..1",
        (("procs.toml", _axes("k1 = [1.0]")),),
    ),
    Case(
        ("sweep", "inert.toml", "--dry-run"),
        "an axis that changes nothing: comm.trigger.c0",
        (
            (
                "inert.toml",
                'duration = 0.01\n[set]\ncomm.max_delay_steps = 2\n[axes]\n"comm.trigger.c0" = [0.01, 0.1]\n',
            ),
        ),
    ),
    *(
        Case(
            ("study", kind, "sw.toml", "--out", "o"),
            'is a sweep file (kind = "sweep"), not a study file: run it with `auvjax sweep sw.toml --out DIR`',
            (("sw.toml", 'kind = "sweep"\n' + _axes("k1 = [1.0]")),),
        )
        for kind in ("comm", "fleet", "laws", "actuators")
    ),
    Case(("simulate", "--set", "comm.delay=5"), "no key 'delay' in comm; valid keys there"),
    Case(
        ("simulate", "--law", "dopndsc", "--set", "gains.c_obs=1e5", "--duration", "0.01"),
        "DOPNDSC's observer diverges on the scenario's graph",
    ),
    Case(
        ("sweep", "size9.toml", "--out", "o", "--devices", "100000"),
        "--devices: 100000 host devices requested",
        process=True,  # the host devices are set before JAX starts: a new process
    ),
    # issue 33 item 2: wrong types in the thruster tables (docs/model.md §16), in every key
    Case(
        ("simulate", "--set", 'gains.anti_windup={"K_zeta": 2, "on": [1, 0]}'),
        "gains.anti_windup.on must be a number (got [1, 0]; 0: off, 1: on)",
        process=True,
    ),
    Case(("simulate", "--set", 'gains.anti_windup={"K_zeta": 2, "on": "1"}'), "gains.anti_windup.on must be a number"),
    Case(("simulate", "--set", 'gains.anti_windup={"K_zeta": 2, "on": true}'), "gains.anti_windup.on must be a number"),
    Case(("simulate", "--set", 'gains.anti_windup={"K_zeta": 2, "on": {}}'), "gains.anti_windup.on must be a number"),
    Case(("simulate", "--set", 'gains.anti_windup={"K_zeta": 2, "on": null}'), "gains.anti_windup.on must be a number"),
    Case(("simulate", "--set", 'gains.anti_windup={"K_zeta": "2"}'), "gains.anti_windup.K_zeta must be a number or"),
    Case(("simulate", "--set", 'gains.anti_windup={"K_zeta": true}'), "gains.anti_windup.K_zeta must be a number or"),
    Case(("simulate", "--set", 'gains.anti_windup={"K_zeta": [1, true, 1]}'), "gains.anti_windup.K_zeta must be a"),
    Case(("simulate", "--set", 'gains.anti_windup={"K_zeta": {"x": 1}}'), "gains.anti_windup.K_zeta must be a"),
    Case(("simulate", "--set", 'gains.anti_windup={"K_zeta": [[1, 2, 3], [1]]}'), "gains.anti_windup.K_zeta must be"),
    Case(
        ("simulate", "--set", 'gains.anti_windup={"K_zeta": 1e400}'), "gains.anti_windup.K_zeta must be finite and > 0"
    ),
    Case(("simulate", "--set", "gains.anti_windup=[1]"), "gains.anti_windup must be a table {K_zeta} or null"),
    Case(("simulate", "--set", "gains.anti_windup=true"), "gains.anti_windup must be a table {K_zeta} or null"),
    Case(("simulate", "--set", 'actuators.tau_max="100"'), "actuators.tau_max must be a number or a list of numbers"),
    Case(("simulate", "--set", "actuators.tau_max=true"), "actuators.tau_max must be a number or a list of numbers"),
    Case(("simulate", "--set", "actuators.tau_max={}"), "actuators.tau_max must be a number or a list of numbers"),
    Case(("simulate", "--set", "actuators.rate_max=[true, 1, 1]"), "actuators.rate_max must be a number or a list"),
    Case(("simulate", "--set", 'actuators.rate_max=["1", 1, 1]'), "actuators.rate_max must be a number or a list"),
    Case(("simulate", "--set", 'actuators.time_constant="0.1"'), "actuators.time_constant must be a number or a"),
    Case(("simulate", "--set", "actuators.time_constant=false"), "actuators.time_constant must be a number or a"),
    Case(("simulate", "--set", 'actuators.time_constant={"a": 1}'), "actuators.time_constant must be a number or"),
    Case(("simulate", "--set", 'actuators.predictor_input=["applied"]'), "actuators.predictor_input must be 'applied'"),
    Case(("simulate", "--set", "actuators.predictor_input=true"), "actuators.predictor_input must be 'applied'"),
    Case(("simulate", "--set", "actuators=[1]"), "actuators must be a table"),
    Case(
        ("sweep", "aw.toml", "--dry-run"),
        "gains.anti_windup.on must be a number",
        (("aw.toml", "[set]\ngains.anti_windup = { K_zeta = 2, on = [1, 0] }\n[axes]\nk1 = [4.0, 5.0]\n"),),
    ),
    # ... sizes that overflow a float (every command that takes --max-memory)
    Case(("simulate", "--max-memory", "1e400"), "--max-memory '1e400' is too large to be a size", process=True),
    Case(("simulate", "--max-memory", "1e400G"), "--max-memory '1e400G' is too large to be a size"),
    Case(("simulate", "--max-memory", "1e30T"), "--max-memory '1e30T' is too large to be a size"),
    Case(("simulate", "--max-memory", "0.5"), "--max-memory '0.5' is less than one byte"),
    Case(
        ("sweep", "mm.toml", "--dry-run", "--max-memory", "1e400"),
        "is too large to be a size",
        (("mm.toml", _axes("k1 = [1.0]")),),
    ),
    Case(
        ("sweep", "mm.toml", "--out", "o", "--max-memory", "1e999M"),
        "is too large to be a size",
        (("mm.toml", _axes("k1 = [1.0]")),),
    ),
    # ... a report folder whose results.nc is not the merged results
    Case(
        ("report", "r"),
        "r/results.nc is a chunk file, not the merged file",
        (("r/results.nc", CHUNK_FILE),),
        process=True,
    ),
    Case(
        ("report", "r", "--metric", "e_tail_max"),
        "r/results.nc is not a sweep's merged file",
        (("r/results.nc", FOREIGN_NC),),
    ),
    Case(("report", "r", "--top", "3"), "holds 2 of the 4 runs", (("r/results.nc", PART_MERGE),)),
    Case(("report", "r", "--metric", "x"), "r/results.nc is unreadable (empty file)", (("r/results.nc", b""),)),
    Case(("report", "r", "--top", "1"), "r/results.nc is unreadable", (("r/results.nc", "not netCDF\n"),)),
    Case(("report", "r", "--top", "2"), "r/results.nc is unreadable", (("r/results.nc", CHUNK_FILE[:300]),)),
    Case(("report", "r", "--reduce", "max"), "no results.nc in r", (("r/results.nc", None),)),
    Case(("report", "afile"), "no results.nc in afile", EXISTING),
    Case(("report", "missing"), "no results.nc in missing"),
    # issue 33 item 5: a --compile-cache that is not a folder (every command that takes it)
    Case(
        ("simulate", "--compile-cache", "afile"), "--compile-cache 'afile' is an existing file", EXISTING, process=True
    ),
    Case(("simulate", "--compile-cache", "afile/c"), "afile' is a file, not a folder", EXISTING),
    Case(("simulate", "--compile-cache", ""), "--compile-cache '' is empty", process=True),
    Case(("simulate", "--compile-cache", " "), "--compile-cache ' ' is empty"),
    Case(
        ("sweep", "mm.toml", "--dry-run", "--compile-cache", "afile"),
        "is an existing file",
        EXISTING + (("mm.toml", _axes("k1 = [1.0]")),),
    ),
    Case(
        ("sweep", "mm.toml", "--out", "o", "--compile-cache", ""),
        "--compile-cache '' is empty",
        (("mm.toml", _axes("k1 = [1.0]")),),
    ),
    Case(("report", "folder", "--compile-cache", "afile/c"), "is a file, not a folder", EXISTING),
    Case(("figures", "--out", "figs", "--compile-cache", ""), "--compile-cache '' is empty"),
    Case(
        ("study", "ultimate-bound", "study.toml", "--out", "o", "--compile-cache", "afile"),
        "is an existing file",
        EXISTING + STUDY,
    ),
    Case(("study", "comm", "study.toml", "--out", "o", "--compile-cache", ""), "--compile-cache '' is empty"),
    Case(("tune", "tune.toml", "--compile-cache", "afile/c"), "is a file, not a folder", EXISTING + TUNE),
    Case(("tune", "tune.toml", "--compile-cache", ""), "--compile-cache '' is empty", TUNE),
    # issue 33 item 8: a refused --report-only creates nothing (no folder, no .lock)
    Case(
        ("study", "ultimate-bound", "study.toml", "--out", "missing", "--report-only"), "holds no finished study", STUDY
    ),
    Case(
        ("study", "ultimate-bound", "study.toml", "--out", "folder", "--report-only"),
        "holds no finished study",
        EXISTING + STUDY,
    ),
    Case(("tune", "tune.toml", "--resume", "--out", "missing"), "nothing to resume in 'missing': no checkpoint", TUNE),
    Case(("tune", "tune.toml", "--resume", "--out", "folder"), "nothing to resume in 'folder'", EXISTING + TUNE),
    Case(("report", "missing", "--out", "afile"), "--out 'afile' is an existing file; name a folder", EXISTING),
    Case(("report", "missing", "--out", "afile/x"), "afile' is a file, not a folder", EXISTING),
    Case(
        ("study", "ultimate-bound", "study.toml", "--out", "afile", "--report-only"),
        "exists and is not a folder",
        EXISTING + STUDY,
    ),
)


@dataclasses.dataclass(frozen=True)
class Outcome:
    returncode: int | None
    stdout: str
    stderr: str
    before: set[str]
    after: set[str]


def _setup(case: Case, folder: Path) -> set[str]:
    folder.mkdir()
    for name, content in case.files:
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if content is None:
            path.mkdir(parents=True)
        elif isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    return _listing(folder)


def _listing(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def _argv(case: Case) -> list[str]:
    return list(case.args) + ["--compile-cache", "off"] * (
        case.args[0] == "sweep" and "--compile-cache" not in case.args
    )


def _run_subprocess(case: Case, folder: Path) -> Outcome:
    before = _setup(case, folder)
    env = dict(os.environ, JAX_LOG_COMPILES="1", JAX_PLATFORMS="cpu", PYTHONWARNINGS="ignore")
    proc = subprocess.run(
        [sys.executable, "-m", "auvjax.cli", *_argv(case)],
        cwd=folder,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        check=False,
    )
    return Outcome(proc.returncode, proc.stdout, proc.stderr, before, _listing(folder))


#: JAX's events for a program traced or compiled (eager operations included): while a row runs
#: in this process, each is written to its stderr.
_COMPUTE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/backend_compile_duration")
_WATCH: list[list[str]] = []


def _on_event(name: str, duration: float, **kwargs) -> None:
    if _WATCH and name in _COMPUTE_EVENTS:
        _WATCH[-1].append(name)


jax.monitoring.register_event_duration_secs_listener(_on_event)


def _run_in_process(case: Case, folder: Path) -> Outcome:
    before = _setup(case, folder)
    out, err, events = io.StringIO(), io.StringIO(), []
    jax.clear_caches()  # a program this process already holds would run without a trace
    cwd = os.getcwd()
    os.chdir(folder)
    _WATCH.append(events)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # as PYTHONWARNINGS=ignore in the subprocesses
            try:
                code = main(_argv(case))
            except SystemExit as exc:  # argparse's own exit
                code = exc.code if isinstance(exc.code, int) else 1
            except Exception:  # noqa: BLE001 - what a user would see as a traceback
                traceback.print_exc(file=err)
                code = None
    finally:
        _WATCH.pop()
        os.chdir(cwd)
    stderr = err.getvalue() + "".join(f"JAX traced or compiled a program ({name})\n" for name in events)
    return Outcome(code, out.getvalue(), stderr, before, _listing(folder))


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[tuple[str, Case], Outcome]:
    """Every row of :data:`CASES` in this process, and the ``process`` rows in subprocesses too
    (two at a time, while the in-process rows run)."""
    root = tmp_path_factory.mktemp("bad_inputs")
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {
            ("subprocess", case): pool.submit(_run_subprocess, case, root / f"process{i}")
            for i, case in enumerate(CASES)
            if case.process
        }
        found = {("in-process", case): _run_in_process(case, root / f"case{i}") for i, case in enumerate(CASES)}
        return found | {key: future.result() for key, future in futures.items()}


RUNS = [("in-process", c) for c in CASES] + [("subprocess", c) for c in CASES if c.process]


@pytest.mark.parametrize("run", RUNS, ids=[f"{how}: {c.id}" for how, c in RUNS])
def test_bad_input_one_line(run: tuple[str, Case], outcomes) -> None:
    case = run[1]
    got = outcomes[run]
    lines = got.stderr.splitlines()
    assert "Traceback" not in got.stderr + got.stdout, got.stderr
    assert got.returncode == 2, (got.returncode, got.stderr)
    assert len(lines) == 1, got.stderr
    assert lines[0].startswith(f"auvjax {case.args[0]}: error: "), lines[0]
    assert case.expect in lines[0], lines[0]
    assert got.after == got.before, f"files created: {sorted(got.after - got.before)}"


def test_the_in_process_runner_sees_a_computation_and_a_traceback(tmp_path, monkeypatch) -> None:
    """The in-process rows would catch a command that computes before refusing, or that raises."""
    got = _run_in_process(Case(("simulate", "--duration", "0.002", "--no-disturbance"), ""), tmp_path / "ran")
    assert got.returncode == 0 and "JAX traced or compiled a program" in got.stderr, got.stderr

    def boom(args):
        raise RuntimeError("boom")

    monkeypatch.setattr("auvjax.commands.simulate.run", boom)
    got = _run_in_process(Case(("simulate",), ""), tmp_path / "raised")
    assert got.returncode is None and "Traceback" in got.stderr and "boom" in got.stderr


def test_unwritable_compile_cache_runs_without_it(tmp_path, monkeypatch) -> None:
    """A --compile-cache folder this user cannot write (a read-only home or shared cache) is not
    a mistake in the input: the command says so in one line and runs without the cache (docs/cli.md)."""
    shared = tmp_path / "shared"
    shared.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: False if Path(p) == shared.resolve() else real(p, mode))
    case = Case(("simulate", "--duration", "0.002", "--no-disturbance", "--compile-cache", str(shared / "jax")), "")
    got = _run_in_process(case, tmp_path / "run")
    lines = [line for line in got.stderr.splitlines() if not line.startswith("JAX traced or compiled")]
    assert got.returncode == 0 and "Traceback" not in got.stderr, got.stderr
    expect = (
        f"auvjax simulate: warning: --compile-cache '{shared / 'jax'}': the folder '{shared}' above it is not "
        "writable; running without the compilation cache"
    )
    assert lines == [expect], lines
    assert list(shared.iterdir()) == []


def test_cases_are_distinct() -> None:
    assert len({c.args for c in CASES}) == len(CASES)


# ---------------------------------------------------------------------------------------
# the Python API refuses seeds that would wrap modulo 2**32
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [-1, 2**32, 2**70, 1.5, True])
def test_simulate_refuses_bad_seed(seed) -> None:
    before = run_batch._cache_size()
    with pytest.raises(ValueError, match=r"seed must (lie in|be integers in) 0\.\.4294967295"):
        auvjax.simulate("paper", seed=seed, duration=0.01)
    assert run_batch._cache_size() == before


@pytest.mark.parametrize(
    "seeds", [np.array([0, -1]), np.array([2**32]), [0, 2**70], np.array([0.0, 1.0]), np.array([True])]
)
def test_simulate_batch_refuses_bad_seeds(seeds) -> None:
    before = run_batch._cache_size()
    with pytest.raises(ValueError, match=r"seeds must (lie in|be integers in) 0\.\.4294967295"):
        auvjax.simulate_batch("paper", {"k1": np.array([4.0, 5.0])}, seeds=seeds, duration=0.01)
    assert run_batch._cache_size() == before


@pytest.mark.parametrize("seed", [-1, 2**32])
def test_simulate_batch_refuses_bad_sweep_seed(seed) -> None:
    with pytest.raises(ValueError, match=r"seed must lie in 0\.\.4294967295"):
        auvjax.simulate_batch("paper", {"k1": np.array([4.0, 5.0])}, seed=seed, duration=0.01)


@pytest.mark.parametrize(
    ("config", "fragment"),
    [
        ({"duration": float("inf")}, "duration must be a finite number > 0"),
        ({"duration": 1e9}, "more than the 2147483647 a run can take"),
        ({"dt": 1e-300}, "more than the 2147483647 a run can take"),
        ({"dt": 2.0, "duration": 1.0}, "duration (1) is shorter than one step dt (2)"),
    ],
)
def test_simulate_refuses_bad_horizon(config, fragment) -> None:
    with pytest.raises(auvjax.ScenarioError) as info:
        auvjax.simulate("paper", **config)
    assert fragment in str(info.value)


def test_largest_seed_accepted() -> None:
    """0 and 2**32 - 1 are valid (the check is not off by one); the run itself is short."""
    from auvjax.simulation import _check_seeds

    _check_seeds(np.array([0, 2**32 - 1], dtype=np.uint32), "seeds")
    _check_seeds(2**32 - 1, "seed")
    _check_seeds(np.arange(4), "seeds")
