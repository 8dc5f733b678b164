"""``auvjax sweep``/``auvjax report`` as a user runs them: bad input (exit 2, one line),
--dry-run, and in subprocesses: 2 host devices, kill -9 and resume, two JAX processes.

Subprocess results are compared with the same sweep run in this process (float64, tiny
horizons). Compiles dominate the time; the subprocesses share a persistent compile cache.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import REPO_ROOT, rel_err

from auvjax.cli import main
from auvjax.sweep import load_sweep, open_results, run_sweep

TINY = """
name = "tiny"
duration = 0.05
seed = 2
x64 = true
[axes]
k1 = [3.0, 6.0]
topology = { values = ["base"], random = { count = 1, seed = 4, p = 0.4 } }
"""

#: 12 one-run chunks of 0.5 s: long enough to be killed in the middle.
KILL = """
name = "kill"
duration = 0.5
seed = 8
x64 = true
[axes]
k1 = { linspace = [2.0, 8.0, 12] }
"""


def _cli(*args: str, cache, timeout: float = 240) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "auvjax.cli", *args, "--no-progress", "--compile-cache", str(cache)]
    return subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=timeout, check=False)


def _same(a, b, tol: float = 1e-12) -> None:
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        x, y = a[name].values, b[name].values
        if x.dtype.kind != "f":
            np.testing.assert_array_equal(x, y, err_msg=name)
        else:
            np.testing.assert_array_equal(np.isnan(x), np.isnan(y), err_msg=name)
            if not np.all(np.isnan(x)):
                assert rel_err(x[~np.isnan(x)], y[~np.isnan(y)]) <= tol, name


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    for name, text in (("tiny", TINY), ("kill", KILL)):
        (root / f"{name}.toml").write_text(text)
    return root


@pytest.fixture(scope="module")
def tiny_reference(files):
    run_sweep(load_sweep(files / "tiny.toml"), files / "tiny_ref", chunk_size=2)
    return open_results(files / "tiny_ref")


def test_two_host_devices_equal_one(files, tiny_reference) -> None:
    out = files / "tiny_dev2"
    proc = _cli(
        "sweep",
        str(files / "tiny.toml"),
        "--out",
        str(out),
        "--devices",
        "2",
        "--chunk-size",
        "2",
        cache=files / "cache",
    )
    assert proc.returncode == 0, proc.stderr
    assert "over 2 device(s)" in proc.stdout and "compiled pndsc/state" in proc.stdout
    assert json.loads((out / "manifest.json").read_text())["device"]["local_devices"] == 2
    _same(open_results(out), tiny_reference)


def test_two_processes_equal_one(files, tiny_reference) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = files / "tiny_dist"
    cmd = [
        sys.executable,
        "-m",
        "auvjax.cli",
        "sweep",
        str(files / "tiny.toml"),
        "--out",
        str(out),
        "--chunk-size",
        "2",
        "--no-progress",
        "--compile-cache",
        str(files / "cache"),
        "--coordinator",
        f"127.0.0.1:{port}",
        "--num-processes",
        "2",
    ]
    procs = [
        subprocess.Popen(
            cmd + ["--process-id", str(i)], cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        for i in range(2)
    ]
    outputs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [o[1][-2000:] for o in outputs]
    assert "process 1/2" in outputs[0][0] and "process 2/2" in outputs[1][0] and "wrote" in outputs[0][0]
    sessions = json.loads((out / "manifest.json").read_text())["sessions"]
    assert sorted((s["process"], s["chunks_run"]) for s in sessions) == [(0, 1), (1, 1)]
    _same(open_results(out), tiny_reference)


def test_kill_and_resume_equals_uninterrupted(files) -> None:
    out = files / "kill_out"
    cmd = [
        sys.executable,
        "-m",
        "auvjax.cli",
        "sweep",
        str(files / "kill.toml"),
        "--out",
        str(out),
        "--chunk-size",
        "1",
        "--no-progress",
        "--compile-cache",
        str(files / "cache"),
    ]
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 240
    try:
        while not list((out / "chunks").glob("*.nc")):
            assert proc.poll() is None, "the sweep ended before any chunk was stored"
            assert time.monotonic() < deadline, "no chunk stored in time"
            time.sleep(0.002)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    stored = len(list((out / "chunks").glob("*.nc")))
    assert 1 <= stored < 12, f"killed after {stored} of 12 chunks: the test did not interrupt the sweep"
    assert not (out / "results.nc").exists()
    again = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=240, check=False)
    assert again.returncode == 0, again.stderr
    assert f"{stored} of this process's 12 already stored" in again.stdout
    sessions = json.loads((out / "manifest.json").read_text())["sessions"]
    assert [s["status"] for s in sessions] == ["killed", "finished"]  # the killed one's account is kept
    assert (
        sessions[0]["run_steps"] in (stored * 500, (stored - 1) * 500)
        and sessions[1]["run_steps"] == (12 - stored) * 500
    )
    reference = files / "kill_ref"
    run_sweep(load_sweep(files / "kill.toml"), reference, chunk_size=1)
    _same(open_results(out), open_results(reference), tol=0.0)


def test_dry_run_prints_plan_without_running(files, capsys) -> None:
    out = files / "dry"
    rc = main(
        [
            "sweep",
            str(files / "kill.toml"),
            "--out",
            str(out),
            "--dry-run",
            "--chunk-size",
            "5",
            "--compile-cache",
            "off",
        ]
    )
    text = capsys.readouterr().out
    assert rc == 0
    assert "12 runs = controller 1 x k1 12" in text and "3 chunk(s)" in text
    assert "MiB per chunk" in text and "time: ~" in text and "(new folder)" in text
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["sweep", "{dir}/nope.toml", "--out", "{dir}/o"], "sweep file '{dir}/nope.toml' does not exist"),
        (
            ["sweep", "{dir}/bad.toml", "--out", "{dir}/o"],
            "{dir}/bad.toml: invalid TOML: Invalid value (at line 2, column 6)",
        ),
        (
            ["sweep", "{dir}/bad_axis.toml", "--out", "{dir}/o"],
            "{dir}/bad_axis.toml: axes.kappa (line 3): kappa: values must lie in [0, 1)",
        ),
        (["sweep", "{dir}/bad_axis.toml"], "give --out DIR"),
        (["sweep", "{dir}/bad_axis.toml", "--dry-run", "--max-memory", "lots"], "--max-memory 'lots'"),
        (["sweep", "{dir}/bad_axis.toml", "--out", "o", "--num-processes", "2"], "needs --coordinator HOST:PORT"),
        (["sweep", "{dir}/bad_axis.toml", "--out", "o", "--process-id", "1"], "--process-id must lie in 0..0"),
        (["report", "{dir}/empty"], "no results.nc in {dir}/empty"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, expected) -> None:
    (tmp_path / "bad.toml").write_text("[axes]\nk1 = = 1\n")
    (tmp_path / "bad_axis.toml").write_text("[axes]\nk1 = [1.0]\nkappa = [0.5, 1.0]\n")
    (tmp_path / "empty").mkdir()
    argv = [a.format(dir=tmp_path) for a in argv] + ["--compile-cache", "off"] * (argv[0] == "sweep")
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert expected.format(dir=tmp_path) in err and len(err.splitlines()) == 1, err
