"""Shared fixtures for the auvjax test suite.

float64 is switched on at import, before any array is built (as diffrax and jax-md do),
so that reference comparisons can use tight tolerances. Tests of the float32 path ask for
it explicitly with ``x64=False``.
"""

from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

#: The environment variable naming the test session's folder (made once, shared by its processes).
SESSION_ENV = "AUVJAX_TEST_SESSION_DIR"

# One host device, as before the CLI used every core by default: in-process CLI calls
# (auvjax.cli.main) would otherwise set the device count of the whole test process, in the
# order the tests happen to run; subprocesses inherit it. Tests that want several devices
# pass --devices N or call use_host_devices in a subprocess. Test sweeps record no rates
# in the user's cache (auvjax.sweep.rates).
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=1").strip()
os.environ.setdefault("AUVJAX_RATES", "off")
# One folder per test session, made by the first process (pytest itself, or the xdist controller)
# and inherited through the environment by the xdist workers and by every subprocess a test
# starts; removed when the process that made it exits.
if not os.environ.get(SESSION_ENV):
    os.environ[SESSION_ENV] = tempfile.mkdtemp(prefix="auvjax-tests-")
    atexit.register(shutil.rmtree, os.environ[SESSION_ENV], ignore_errors=True)
SESSION_DIR = Path(os.environ[SESSION_ENV])
# In-process sweeps and studies may switch JAX's persistent compilation cache on (--compile-cache
# DIR): its default folder is under XDG_CACHE_HOME, pointed into the session folder, so that the
# tests neither read nor write the user's cache.
os.environ["XDG_CACHE_HOME"] = str(SESSION_DIR / "xdg")
# auvjax's store of whole programs (auvjax.executables) stays off unless a test asks for it
# (--compile-cache DIR): it changes how programs are called, which some tests count.
os.environ.setdefault("AUVJAX_COMPILE_CACHE", "off")
# JAX's persistent compilation cache (XLA's compile, most of a test's time) is one folder for the
# whole session: a program compiled once by any worker, any subprocess or before a module's
# jax.clear_caches() is read back instead of compiled again. The outputs are the same programs'
# (XLA's executable, serialised). A size bound switches on the cache's file lock around every read
# and write, so that processes writing the same entry at once never read a partial file.
COMPILE_CACHE = SESSION_DIR / "jax-cache"
for _name, _value in (
    ("JAX_COMPILATION_CACHE_DIR", str(COMPILE_CACHE)),
    ("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0"),
    ("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0"),
    ("JAX_COMPILATION_CACHE_MAX_SIZE", str(16 * 2**30)),
):
    os.environ.setdefault(_name, _value)
#: Those variables, for a test whose subprocess must use only the cache its command names.
SESSION_CACHE_VARS = (
    "JAX_COMPILATION_CACHE_DIR",
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES",
    "JAX_COMPILATION_CACHE_MAX_SIZE",
)


def env_without_session_cache(**changes: str) -> dict[str, str]:
    """``os.environ`` without the session's compilation cache, with ``changes``: for a subprocess
    whose own ``--compile-cache DIR`` is under test."""
    return {k: v for k, v in os.environ.items() if k not in SESSION_CACHE_VARS} | changes


import jax

jax.config.update("jax_enable_x64", True)

import numpy as np
import pytest

import auvjax

TESTS_DIR = Path(__file__).resolve().parent
REPO_ROOT = TESTS_DIR.parent
# tests/reference.py is imported as a plain module.
if str(TESTS_DIR) not in sys.path:
    sys.path.insert(0, str(TESTS_DIR))


def pytest_xdist_auto_num_workers(config) -> int:
    """``-n auto``: one worker per usable core, at most 4 (each holds its own compiled programs)."""
    from auvjax.sharding import usable_cores

    return max(1, min(4, usable_cores()))


#: The longest test files (measured with ``--durations=0``), run first: under xdist (by file) a long
#: file started last would leave the other workers idle while it runs.
LONGEST_FIRST = (
    "test_tune.py",
    "test_comm.py",
    "test_extending.py",
    "test_batch.py",
    "test_isolation.py",
    "test_executables.py",
    "test_reducers.py",
    "test_fleet.py",
    "test_initial.py",
    "test_tune_dt.py",
    "test_tune_robust.py",
    "test_devices.py",
    "test_tutorial.py",
    "test_bad_inputs.py",
    "test_reference.py",
)


def pytest_collection_modifyitems(config, items) -> None:
    """The files of :data:`LONGEST_FIRST` first, in its order; the others after, as collected."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


#: ``AUVJAX_TEST_COMPILE_LOG=FILE``: each test's JAX work (traces, XLA compiles, persistent-cache
#: reads; counts and seconds) appended to FILE as one JSON line, to find what a test compiles.
_COMPILE_LOG = os.environ.get("AUVJAX_TEST_COMPILE_LOG")
_EVENTS = {
    "/jax/core/compile/jaxpr_trace_duration": "trace",
    "/jax/core/compile/backend_compile_duration": "compile",
    "/jax/compilation_cache/cache_retrieval_time_sec": "cache_read",
}
_WORK: dict[str, list[float]] = {}

if _COMPILE_LOG:

    def _on_event(name: str, duration: float, **kwargs) -> None:
        if name in _EVENTS:
            _WORK.setdefault(_EVENTS[name], []).append(duration)

    jax.monitoring.register_event_duration_secs_listener(_on_event)

    @pytest.fixture(autouse=True)
    def _log_compiles(request):
        import json
        import time

        _WORK.clear()
        t0 = time.perf_counter()
        yield
        row = {"test": request.node.nodeid, "wall": round(time.perf_counter() - t0, 2)}
        row |= {f"{k}_n": len(v) for k, v in _WORK.items()} | {f"{k}_s": round(sum(v), 2) for k, v in _WORK.items()}
        with open(_COMPILE_LOG, "a") as fh:
            fh.write(json.dumps(row) + "\n")


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Free each test module's compiled programs when it ends (the suite compiles hundreds)."""
    yield
    jax.clear_caches()


@pytest.fixture
def paper() -> dict:
    """A fresh copy of the built-in paper scenario (safe to mutate)."""
    return auvjax.paper_scenario()


def assert_central_differences(cost, theta, grad, h: float = 1e-5) -> None:
    """Each entry of ``grad`` (a dict of arrays like ``theta``) equals the central difference
    ``(cost(theta + h e) - cost(theta - h e)) / 2h`` to 1e-6 relative (+ 1e-9)."""
    for name, t in theta.items():
        for idx in np.ndindex(t.shape):
            up = dict(theta, **{name: t.at[idx].add(h)})
            down = dict(theta, **{name: t.at[idx].add(-h)})
            fd = (cost(up) - cost(down)) / (2 * h)
            g = float(grad[name][idx])
            assert abs(g - fd) <= 1e-6 * abs(fd) + 1e-9, (name, idx, g, fd)


def rel_err(actual, expected) -> float:
    """max |actual - expected| / max |expected| (max |actual - expected| if expected is 0)."""
    actual = np.asarray(actual, dtype=np.float64)
    expected = np.asarray(expected, dtype=np.float64)
    assert actual.shape == expected.shape, (actual.shape, expected.shape)
    if actual.size == 0:
        return 0.0
    diff = float(np.max(np.abs(actual - expected)))
    scale = float(np.max(np.abs(expected)))
    return diff / scale if scale > 0 else diff


#: The runs :func:`assert_bit_identical_to_paper` compares against: every built-in law on the paper
#: scenario (float64, 0.2 s, seed 4), simulated once per test process.
BIT_IDENTICAL_RUNS = (("pndsc", "state"), ("ndsc", "state"), ("pndsc", "output"))
_PAPER_RUNS: dict[tuple[str, str], object] = {}


def _bit_identical_kwargs(law: str, feedback: str) -> dict:
    return {"law": law, "feedback": feedback, "x64": True, "duration": 0.2, "save_every": 7, "seed": 4}


def paper_run(law: str, feedback: str):
    """The paper scenario's run of ``law``/``feedback`` that :func:`assert_bit_identical_to_paper`
    compares with (simulated on first use, then kept for the test process)."""
    if (law, feedback) not in _PAPER_RUNS:
        _PAPER_RUNS[law, feedback] = auvjax.simulate("paper", **_bit_identical_kwargs(law, feedback))
    return _PAPER_RUNS[law, feedback]


def assert_bit_identical_to_paper(scenario: dict) -> list:
    """Every built-in law on ``scenario`` gives the paper scenario's records and metrics bit for bit
    (float64, 0.2 s, seed 4); returns the ``(paper, scenario)`` results per law."""
    out = []
    for law, feedback in BIT_IDENTICAL_RUNS:
        plain, other = paper_run(law, feedback), auvjax.simulate(scenario, **_bit_identical_kwargs(law, feedback))
        for k, v in plain.records.items():
            np.testing.assert_array_equal(other.records[k], v, err_msg=k)
        for k, v in plain.metrics.items():
            np.testing.assert_array_equal(other.metrics[k], v, err_msg=k)
        out.append((plain, other))
    return out
