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

# One host device, as before the CLI used every core by default: in-process CLI calls
# (auvjax.cli.main) would otherwise set the device count of the whole test process, in the
# order the tests happen to run; subprocesses inherit it. Tests that want several devices
# pass --devices N or call use_host_devices in a subprocess. Test sweeps record no rates
# in the user's cache (auvjax.sweep.rates).
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=1").strip()
os.environ.setdefault("AUVJAX_RATES", "off")
# In-process sweeps (auvjax.cli.main(["sweep", ...])) switch JAX's persistent compilation cache
# on for the rest of the process, in its default folder under XDG_CACHE_HOME: point that at a
# folder of this test session, so that the tests neither read nor write the user's cache
# (entries another process is writing at the same time have crashed a test's cache read).
os.environ["XDG_CACHE_HOME"] = tempfile.mkdtemp(prefix="auvjax-tests-cache-")
atexit.register(shutil.rmtree, os.environ["XDG_CACHE_HOME"], ignore_errors=True)  # removed with the session
# ... and leave the persistent cache off unless a test asks for it (--compile-cache DIR): three
# full-suite runs aborted inside XLA's compile-and-cache path of a later test.
os.environ.setdefault("AUVJAX_COMPILE_CACHE", "off")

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


def shared_dir() -> Path | None:
    """The project's ``shared/`` folder: ``<repo root>/../shared``, or None when absent."""
    path = Path(__file__).resolve().parents[2] / "shared"
    return path if path.is_dir() else None


def require_shared(*parts: str) -> Path:
    """Path of a file under ``../shared``; skips the calling test when it is absent."""
    root = shared_dir()
    if root is None:
        pytest.skip("../shared is not present next to the repository")
    path = root.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"{path} is not present")
    return path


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


def assert_bit_identical_to_paper(scenario: dict) -> list:
    """Every built-in law on ``scenario`` gives the paper scenario's records and metrics bit for bit
    (float64, 0.2 s, seed 4); returns the ``(paper, scenario)`` results per law."""
    import auvjax

    out = []
    for law, feedback in (("pndsc", "state"), ("ndsc", "state"), ("pndsc", "output")):
        kw = {"law": law, "feedback": feedback, "x64": True, "duration": 0.2, "save_every": 7, "seed": 4}
        plain, other = auvjax.simulate("paper", **kw), auvjax.simulate(scenario, **kw)
        for k, v in plain.records.items():
            np.testing.assert_array_equal(other.records[k], v, err_msg=k)
        for k, v in plain.metrics.items():
            np.testing.assert_array_equal(other.metrics[k], v, err_msg=k)
        out.append((plain, other))
    return out
