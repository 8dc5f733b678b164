"""The benchmark's baselines compute the same run as the engine, and its CI check can fail.

The ratios in docs/performance.md are only meaningful if baseline (a), the NumPy loop of
``benchmarks/numpy_loop.py``, does the work the engine does: here it is compared with
``auvjax.simulate`` in float64, without disturbance and with the package's own noise.
The CI benchmark and the harness run in subprocesses (they set JAX's x64 flag and XLA
flags of their own).
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import REPO_ROOT, rel_err

import auvjax
from auvjax.disturbance import run_key

sys.path.insert(0, str(REPO_ROOT))
from benchmarks.numpy_loop import simulate_numpy

N = 300
METRICS = (
    "e_tail_max",
    "exy_tail_max",
    "z1_tail_max",
    "e_peak",
    "hull_dist_tail_max",
    "nn_err_transient_max",
    "nn_err_tail_rms",
    "w_dot_l2",
    "tau_peak",
    "tau_energy",
)


def _scenario() -> dict:
    return auvjax.apply_overrides(auvjax.paper_scenario(), ["time.tail_window=0.1"])


def _check(ours: dict, engine: auvjax.Result) -> None:
    for name in METRICS:
        assert rel_err(ours[name], engine.metrics[name]) < 1e-9, name
    assert ours["inside_hull_frac"] == engine.metrics["inside_hull_frac"]
    assert rel_err(ours["eta"], engine.records["eta"]) < 1e-10
    assert rel_err(ours["tau"], engine.records["tau"]) < 1e-10
    assert not ours["diverged"] and not engine.metrics["diverged"]


def test_numpy_baseline_equals_engine_without_disturbance() -> None:
    sc = _scenario()
    ours = simulate_numpy(sc, N, disturbance=False)
    _check(ours, auvjax.simulate(sc, x64=True, duration=N * 1e-3, disturbance=False, save_every=1))
    assert ours["e_peak"] > 1.0 and ours["tau_energy"] > 1.0  # a real manoeuvre


def test_numpy_baseline_equals_engine_with_the_package_noise() -> None:
    sc, seed = _scenario(), 3
    key = run_key(0, seed)  # simulate(seed=s): run_key(0, s)
    noise = np.asarray(jax.random.normal(key, (N, 5, 3), jnp.float64))
    ours = simulate_numpy(sc, N, noise=noise)
    _check(ours, auvjax.simulate(sc, seed=seed, x64=True, duration=N * 1e-3, save_every=1))
    quiet = simulate_numpy(sc, N, disturbance=False)
    assert rel_err(ours["tau"], quiet["tau"]) > 1e-6  # the noise was used


def test_solve_ivp_plant_agrees_with_rk4() -> None:
    pytest.importorskip("scipy")
    sc = _scenario()
    rk4 = simulate_numpy(sc, 40, disturbance=False)
    ivp = simulate_numpy(sc, 40, disturbance=False, plant="solve_ivp")
    assert rel_err(ivp["eta"], rk4["eta"]) < 1e-8


def test_ci_benchmark_fails_below_its_ratio_and_writes_its_artifact(tmp_path) -> None:
    out = tmp_path / "ci.json"
    cmd = [
        sys.executable,
        "-m",
        "benchmarks.ci",
        "--json",
        str(out),
        "--batch",
        "8",
        "--steps",
        "20",
        "--numpy-steps",
        "20",
        "--repeats",
        "1",
        "--min-ratio",
        "1e12",
    ]
    proc = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert proc.stdout.startswith("ci-benchmark FAILED") and len(proc.stdout.strip().splitlines()) == 1
    result = json.loads(out.read_text())
    assert result["passed"] is False and result["ratio"] > 0
    assert result["engine"]["run_steps_per_s"] > 0 and result["numpy_loop"]["run_steps_per_s"] > 0


@pytest.mark.slow
def test_throughput_harness_writes_its_json(tmp_path) -> None:
    out = tmp_path / "t.json"
    cmd = [
        sys.executable,
        "-m",
        "benchmarks.throughput",
        "--quick",
        "--configs",
        "state-f32,output-f32",
        "--batches",
        "2,4",
        "--steps",
        "20",
        "--repeats",
        "3",
        "--devices",
        "1",
        "--numpy-steps",
        "10",
        "--json",
        str(out),
    ]
    proc = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(out.read_text())
    rows = result["engine"]["state-f32"]
    assert [r["batch"] for r in rows] == [2, 4]
    assert all(len(r["run_s_repeats"]) == 3 and r["compile_s"] > 0 for r in rows)
    assert set(result["baselines"]) == {"numpy_loop", "jax_per_run", "solve_ivp"}
    assert result["flops"]["flops_per_run_step"] > 100
    assert result["machine"]["device_count"] == 1


def test_profile_times_every_variant_against_the_whole_step(tmp_path) -> None:
    out = tmp_path / "p.json"
    cmd = [
        sys.executable,
        "-m",
        "benchmarks.profile",
        "--batch",
        "8",
        "--steps",
        "20",
        "--repeats",
        "2",
        "--devices",
        "1",
        "--json",
        str(out),
    ]
    proc = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    result = json.loads(out.read_text())
    assert set(result["share"]) == {"noise", "rk4_stages", "nn_update"}
    assert all(len(t) == 2 and min(t) > 0 for t in result["seconds"].values())
    # each share is 1 - t(without) / t(whole) of the medians: recomputed, not bounded (timings
    # of 20-step calls move with the machine's load: a share below -1 is a busy machine)
    whole = statistics.median(result["seconds"]["whole"])
    for name, share in result["share"].items():
        assert share == pytest.approx(1.0 - statistics.median(result["seconds"][name]) / whole, rel=1e-12)
    assert result["run_steps_per_s"] > 0 and result["machine"]["device_count"] == 1
    assert "nn_update" in proc.stdout and "% of the step" in proc.stdout
