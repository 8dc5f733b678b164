"""The result store under damage and misuse: damaged, foreign and misplaced chunk files, lost
or damaged manifests, damaged merged files, a second sweep on a folder in use, full disks and
read-only file systems, finished folders that must not be rewritten, and the CF metadata
outside readers see.

Every fault ends either in one line and exit code 2, or in a rerun that recomputes exactly
what is damaged and ends bit-identical to an undamaged run. Tiny sweeps (4 runs x 0.02 s,
float64, chunks of 2) run in this process; the CLI cases run in subprocesses.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO_ROOT

import auvjax._io
from auvjax.sweep import SweepError, load_sweep, open_records, open_results, run_sweep, to_grid
from auvjax.sweep.manifest import folder_lock
from auvjax.sweep.store import StoreError

SMALL = """
name = "small"
duration = 0.02
seed = 3
x64 = true
[save]
every = 5
runs = 2
[axes]
k1 = [3.0, 6.0]
xi_gain = { values = [1.0, 2.0], relative = true }
"""

OTHER = SMALL.replace("seed = 3", "seed = 4").replace('name = "small"', 'name = "other"')


def _sweep(root: Path, text: str = SMALL, name: str = "small"):
    path = root / f"{name}.toml"
    path.write_text(text)
    return load_sweep(path)


def _assert_identical(a, b) -> None:
    assert set(a.data_vars) == set(b.data_vars)
    for name in a.data_vars:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    root = tmp_path_factory.mktemp("ref")
    sweep = _sweep(root)
    run_sweep(sweep, root / "out", chunk_size=2)
    return sweep, root / "out"


def _copy(reference, tmp_path: Path) -> Path:
    out = tmp_path / "out"
    shutil.copytree(reference[1], out)
    return out


def _rerun(sweep, out: Path, **kw):
    lines: list[str] = []
    run = run_sweep(sweep, out, log=lines.append, **kw)
    return run, "\n".join(lines)


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        (lambda p: p.write_bytes(p.read_bytes()[: p.stat().st_size // 2]), "unreadable"),
        (lambda p: p.write_bytes(b""), "unreadable (empty file)"),
        (lambda p: p.write_bytes(os.urandom(3000)), "unreadable"),
    ],
    ids=["truncated", "empty", "garbage"],
)
def test_damaged_chunk_is_named_and_recomputed(reference, tmp_path, damage, reason) -> None:
    sweep, ref = reference
    out = _copy(reference, tmp_path)
    (out / "results.nc").unlink()
    damage(out / "chunks" / "g00-c00000.nc")
    run, text = _rerun(sweep, out)
    assert f"g00-c00000.nc {reason}" in text and "recomputing it" in text
    assert run.chunks_run == 1 and run.results is not None
    _assert_identical(open_results(out), open_results(ref))
    _assert_identical(open_records(out), open_records(ref))


def test_foreign_chunk_is_not_merged(reference, tmp_path) -> None:
    sweep, ref = reference
    other = _sweep(tmp_path, OTHER, "other")
    run_sweep(other, tmp_path / "other", chunk_size=2)
    out = _copy(reference, tmp_path)
    (out / "results.nc").unlink()
    shutil.copy(tmp_path / "other" / "chunks" / "g01-c00001.nc", out / "chunks" / "g01-c00001.nc")
    run, text = _rerun(sweep, out)
    assert "g01-c00001.nc belongs to another sweep" in text and run.chunks_run == 1
    _assert_identical(open_results(out), open_results(ref))


def test_chunk_of_another_plan_is_recomputed(reference, tmp_path) -> None:
    """A same-named chunk file of this sweep holding other runs (another chunk size)."""
    sweep, ref = reference
    run_sweep(sweep, tmp_path / "ones", chunk_size=1)
    out = _copy(reference, tmp_path)
    (out / "results.nc").unlink()
    shutil.copy(tmp_path / "ones" / "chunks" / "g00-c00000.nc", out / "chunks" / "g00-c00000.nc")
    run, text = _rerun(sweep, out)
    assert "g00-c00000.nc was written under another chunk plan" in text and run.chunks_run == 1
    _assert_identical(open_results(out), open_results(ref))


def test_merge_refuses_a_damaged_chunk(reference, tmp_path) -> None:
    from auvjax.sweep.store import merge

    sweep, _ = reference
    out = _copy(reference, tmp_path)
    before = (out / "results.nc").read_bytes()
    (out / "chunks" / "g01-c00001.nc").write_bytes(b"\x89HDF\r\n")
    with pytest.raises(StoreError, match="g01-c00001.nc unreadable"):
        merge(out, sweep, run_sweep(sweep, tmp_path / "plan", chunk_size=2).plan)
    assert (out / "results.nc").read_bytes() == before


def test_lost_manifest_resumes_from_chunks_with_their_plan(reference, tmp_path) -> None:
    """Without manifest.json, even with another --chunk-size, nothing stored is recomputed."""
    sweep, ref = reference
    out = _copy(reference, tmp_path)
    (out / "manifest.json").unlink()
    (out / "results.nc").unlink()
    run, text = _rerun(sweep, out, chunk_size=3)
    assert "resuming from this sweep's chunk files" in text and run.chunks_run == 0
    _assert_identical(open_results(out), open_results(ref))
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"


def test_lost_manifest_refuses_another_sweep(reference, tmp_path) -> None:
    out = _copy(reference, tmp_path)
    (out / "manifest.json").unlink()
    other = _sweep(tmp_path, OTHER, "other")
    with pytest.raises(SweepError, match="holds results of another sweep"):
        run_sweep(other, out)
    assert sorted(p.name for p in (out / "chunks").iterdir()) == sorted(
        p.name for p in (reference[1] / "chunks").iterdir()
    )


@pytest.mark.parametrize(
    "text",
    ['{"format": "auvjax-sweep/1", "ident', "[1, 2, 3]", "\xff\xfe"],
    ids=["half-written", "a JSON list", "not UTF-8"],
)
def test_damaged_manifest_is_rebuilt(reference, tmp_path, text) -> None:
    sweep, ref = reference
    out = _copy(reference, tmp_path)
    (out / "manifest.json").write_bytes(text.encode("latin-1"))
    run, log = _rerun(sweep, out)
    assert "resuming from this sweep's chunk files" in log and run.chunks_run == 0
    _assert_identical(open_results(out), open_results(ref))


def test_edited_plan_is_rebuilt(reference, tmp_path) -> None:
    sweep, ref = reference
    out = _copy(reference, tmp_path)
    manifest = json.loads((out / "manifest.json").read_text())
    manifest["plan"]["groups"][0]["n_runs"] = 5
    manifest["status"] = "running"
    (out / "manifest.json").write_text(json.dumps(manifest))
    run, log = _rerun(sweep, out)
    assert "does not fit this sweep (edited?)" in log and run.chunks_run == 0
    _assert_identical(open_results(out), open_results(ref))


@pytest.mark.parametrize("name", ["results.nc", "records.nc"])
@pytest.mark.parametrize("damage", ["garbage", "missing"])
def test_merged_files_are_rebuilt(reference, tmp_path, name, damage) -> None:
    sweep, ref = reference
    out = _copy(reference, tmp_path)
    if damage == "missing":
        (out / name).unlink()
    else:
        (out / name).write_bytes(os.urandom(500))
    run, log = _rerun(sweep, out)
    assert "already complete" not in log and run.chunks_run == 0 and run.results is not None
    _assert_identical(open_results(out), open_results(ref))
    _assert_identical(open_records(out), open_records(ref))


def _tree(out: Path) -> dict[str, tuple[int, bytes]]:
    return {str(p.relative_to(out)): (p.stat().st_mtime_ns, p.read_bytes()) for p in out.rglob("*") if p.is_file()}


def test_finished_folder_is_never_rewritten(reference, tmp_path, monkeypatch) -> None:
    sweep, _ = reference
    out = _copy(reference, tmp_path)
    before = _tree(out)

    def no_write(path, data):
        raise OSError(errno.EROFS, "Read-only file system", str(path))

    monkeypatch.setattr(auvjax._io, "write_bytes_atomic", no_write)
    run, log = _rerun(sweep, out)
    assert "already complete" in log and run.chunks_run == 0 and run.results == out / "results.nc"
    assert _tree(out) == before


def test_second_sweep_on_a_folder_in_use_is_refused(reference, tmp_path) -> None:
    sweep, _ = reference
    out = tmp_path / "busy"
    with folder_lock(out):
        with pytest.raises(SweepError, match="is in use by another sweep"):
            run_sweep(sweep, out)
        (out / "chunks").mkdir()
        (out / "chunks" / ".g00-c00000.nc.123-abcd.tmp").write_bytes(b"in flight")
        r = _cli("sweep", str(reference[1].parent / "small.toml"), "--out", str(out))
        assert (out / "chunks" / ".g00-c00000.nc.123-abcd.tmp").exists()  # the other's file is untouched
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "is in use by another sweep" in r.stderr and "Traceback" not in r.stderr


def _cli(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    extra = ["--no-progress", "--compile-cache", "off"] if args[0] == "sweep" else []
    cmd = [sys.executable, "-m", "auvjax.cli", *args, *extra]
    return subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=timeout, check=False)


@contextlib.contextmanager
def _tmpfs(path: Path, size: str):
    """A small tmpfs at ``path`` (root on Linux), or skip."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True, check=False
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _remount(path: Path, options: str) -> None:
    subprocess.run(["mount", "-o", f"remount,{options}", str(path)], check=True)


def _stored_chunks_valid(sweep, out: Path) -> int:
    from auvjax.sweep.manifest import read_manifest
    from auvjax.sweep.plan import plan_from_record
    from auvjax.sweep.store import check_chunk

    plan = plan_from_record(sweep, read_manifest(out)["plan"])
    present = [c for c in plan.chunks if (out / "chunks" / f"{c.name}.nc").exists()]
    assert all(check_chunk(out, c, sweep, plan) is None for c in present)
    return len(present)


def test_full_disk_then_resume(reference, tmp_path) -> None:
    """A tmpfs too small for the sweep: one line and exit 2, nothing half-written, then resume."""
    sweep, ref = reference
    disk = tmp_path / "disk"
    with _tmpfs(disk, "96k"):
        out = disk / "out"
        r = _cli("sweep", str(reference[1].parent / "small.toml"), "--out", str(out), "--chunk-size", "2")
        assert r.returncode == 2, r.stderr
        err = r.stderr.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in r.stderr, err
        assert "No space left on device; free disk space, then run the same command again: it resumes" in err
        assert not list(out.rglob("*.tmp")), list(out.rglob("*.tmp"))
        assert not (out / "results.nc").exists()
        _stored_chunks_valid(sweep, out)
        _remount(disk, "size=8m")
        r = _cli("sweep", str(reference[1].parent / "small.toml"), "--out", str(out))
        assert r.returncode == 0, r.stderr
        _assert_identical(open_results(out), open_results(ref))


def test_full_disk_during_the_merge_leaves_no_tmp(reference, tmp_path, monkeypatch) -> None:
    """ENOSPC while writing records.nc (simulated: the write of that file fails)."""
    sweep, ref = reference
    out = _copy(reference, tmp_path)
    (out / "results.nc").unlink()
    (out / "records.nc").unlink()
    real = os.write

    def full(fd, data):
        if ".records.nc." in os.readlink(f"/proc/self/fd/{fd}"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd, data)

    monkeypatch.setattr(auvjax._io.os, "write", full)
    with pytest.raises(StoreError, match="No space left on device; free disk space, then run the same command"):
        run_sweep(sweep, out)
    monkeypatch.undo()
    assert not list(out.rglob("*.tmp")) and not (out / "results.nc").exists()
    run, _ = _rerun(sweep, out)
    assert run.chunks_run == 0
    _assert_identical(open_results(out), open_results(ref))


def test_read_only_file_system(reference, tmp_path) -> None:
    """A finished folder on a read-only file system is read; an unfinished one fails in one line."""
    disk = tmp_path / "ro"
    with _tmpfs(disk, "8m"):
        done = disk / "done"
        shutil.copytree(reference[1], done)
        todo = disk / "todo"
        shutil.copytree(reference[1], todo)
        (todo / "results.nc").unlink()
        _remount(disk, "ro")
        toml = str(reference[1].parent / "small.toml")
        r = _cli("sweep", toml, "--out", str(done))
        assert r.returncode == 0 and "already complete" in r.stdout, r.stderr
        r = _cli("sweep", toml, "--out", str(todo))
        err = r.stderr.strip()
        assert r.returncode == 2 and len(err.splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
        assert "Read-only file system" in err and "give a writable folder" in err


def test_report_of_a_damaged_results_file_is_one_line(reference, tmp_path) -> None:
    out = _copy(reference, tmp_path)
    (out / "results.nc").write_bytes(b"not netCDF at all")
    r = _cli("report", str(out))
    err = r.stderr.strip()
    assert r.returncode == 2 and len(err.splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "results.nc is unreadable" in err and "again with the sweep file to rebuild it" in err


def test_store_files_follow_the_umask(tmp_path) -> None:
    old = os.umask(0o022)
    try:
        path = tmp_path / f"{uuid.uuid4().hex}.json"
        auvjax._io.write_json_atomic(path, {"a": 1})
        assert path.stat().st_mode & 0o777 == 0o644
    finally:
        os.umask(old)


def test_cf_metadata_and_gridded_view(reference) -> None:
    import h5py
    import xarray as xr

    _, ref = reference
    ds = xr.open_dataset(ref / "results.nc", engine="h5netcdf")
    assert ds.attrs["Conventions"].startswith("CF-")
    for name, var in {**ds.data_vars, **ds.coords}.items():
        assert var.attrs.get("long_name"), name
        if var.dtype.kind in "iufb":
            assert "units" in var.attrs, name
    assert ds["e_tail_max"].attrs["units"] == "m" and ds["settle_time"].attrs["units"] == "s"
    assert ds["tau_peak"].attrs["units"] == "N" and "N m" in ds["tau_peak"].attrs["comment"]
    assert ds["xi_gain"].attrs["relative"] == 1 and ds["k1"].attrs["relative"] == 0
    assert json.loads(ds["xi_gain"].attrs["base_value"])[0] == [2000.0, 2500.0, 800.0]
    # docs/store.md's one-liner
    grid = ds.set_index(run=ds.attrs["sweep_dims"].split()).unstack("run")
    ours = to_grid(open_results(ref))
    for name in ("e_tail_max", "tau_peak", "diverged"):
        a = grid[name].transpose(*ours[name].dims)
        np.testing.assert_array_equal(a.values, ours[name].values, err_msg=name)
    ds.close()
    with h5py.File(ref / "results.nc") as f:  # what ncread / h5dump see
        assert f["e_tail_max"].attrs["units"] in (b"m", "m")
    rec = xr.open_dataset(ref / "records.nc", engine="h5netcdf")
    assert rec["time"].attrs["units"] == "s" and rec["eta"].attrs["units"] == "m"
    rec.close()


def test_sweep_too_large_to_merge_keeps_its_chunks(reference, tmp_path, monkeypatch) -> None:
    """Merged results larger than the machine's memory: the chunks are stored and are the results."""
    import xarray as xr

    from auvjax.sweep import runner

    sweep, ref = reference
    monkeypatch.setattr(runner, "machine_memory", lambda platform="cpu": 1000)
    out = tmp_path / "big"
    run, log = _rerun(sweep, out, chunk_size=2)
    assert "they stay in" in log and "unmerged" in log and run.results is None
    assert not (out / "results.nc").exists()
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "complete" and manifest["merged"] is False
    chunks = [xr.open_dataset(p, engine="h5netcdf") for p in sorted((out / "chunks").glob("*.nc"))]
    ours = xr.concat([c[["e_tail_max"]] for c in chunks], "run").sortby("run")
    np.testing.assert_array_equal(ours.e_tail_max.values, open_results(ref).e_tail_max.values)
    before = _tree(out)
    run, _ = _rerun(sweep, out)
    after = _tree(out)
    assert run.chunks_run == 0
    assert {k: v for k, v in after.items() if not k.startswith("sessions")} == {
        k: v for k, v in before.items() if not k.startswith("sessions")
    }  # the manifest and every chunk untouched


def test_chunk_file_over_results_is_refused_then_rebuilt(reference, tmp_path, capsys) -> None:
    """A chunk file copied over ``results.nc``: ``auvjax report`` says so in one line (it read
    ``KeyError: 'dims'`` before), and a rerun of the sweep rebuilds the merged file."""
    from auvjax.cli import main

    sweep, ref = reference
    out = _copy(reference, tmp_path)
    shutil.copy(out / "chunks" / "g00-c00000.nc", out / "results.nc")
    assert main(["report", str(out), "--compile-cache", "off"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "results.nc is a chunk file, not the merged file" in err, err
    run, log = _rerun(sweep, out)
    assert "already complete" not in log and run.chunks_run == 0
    _assert_identical(open_results(out), open_results(ref))


def _enospc_after(limit: int):
    """An ``os.write`` that writes up to ``limit`` bytes of each file, then fails as a full disk."""
    real, written = os.write, {}

    def write(fd, data):
        left = limit - written.get(fd, 0)
        if left <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        n = real(fd, memoryview(data)[:left])
        written[fd] = written.get(fd, 0) + n
        return n

    return write


@pytest.mark.parametrize("output", ["--out", "--metrics-json", "--plot", "--animate"])
def test_simulate_on_a_full_disk_leaves_nothing_behind(tmp_path, monkeypatch, capsys, output) -> None:
    """Issue 33: on a full disk ``simulate`` left a 65,536-byte GIF or a 0-byte NPZ. Every output
    is written whole to a temporary name, then renamed: a full disk (simulated part-way through
    the write) ends in one line, exit code 2, and no file, whole or partial, temporary or not."""
    import matplotlib.animation

    from auvjax.cli import main

    target = {"--out": "run.npz", "--metrics-json": "m.json", "--plot": "figs", "--animate": "run.gif"}[output]
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(auvjax._io.os, "write", _enospc_after(256))

    def finish(self):  # Pillow writes through a Python file: a full disk part-way through the GIF
        Path(self.outfile).write_bytes(b"\0" * 65536)
        raise OSError(errno.ENOSPC, "No space left on device", self.outfile)

    monkeypatch.setattr(matplotlib.animation.PillowWriter, "finish", finish)
    code = main(["simulate", "--duration", "0.01", "--no-disturbance", output, target, "--compile-cache", "off"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "No space left on device; free disk space" in err, err
    left = [str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file()]
    assert left == [], left
