"""The manifest of a sweep folder and the checks that make re-running it safe.

Contract::

    check_dir(out_dir, sweep, force) -> dict | None   # the manifest to resume, or None (fresh)
    clear_dir(out_dir)                                # remove only what a sweep writes
    new_manifest(sweep, plan) -> dict
    write_manifest(out_dir, manifest); read_manifest(out_dir) -> dict | None
    write_session(out_dir, session); read_sessions(out_dir) -> list[dict]

``manifest.json`` holds the sweep file's text and sha256, the sweep's identity hash (what
the runs depend on: parsed file less name/description, plus the base scenario), the chunk
plan, the package/JAX versions and the device, the seed, and when finished the sessions
that ran it with their wall, compile and run times. A folder whose manifest has another
identity is refused unless ``force``. Each process of each invocation writes its own
session file (``sessions/``), so concurrent processes never write the same file.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import platform
import shutil
import sys
from collections.abc import Callable, Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

from .._io import write_json_atomic
from .plan import Plan, plan_from_record
from .spec import Sweep
from .store import CHUNKS, RECORDS, RESULTS, chunk_identity
from .toml import SweepError

MANIFEST = "manifest.json"
SESSIONS = "sessions"
FORMAT = "auvjax-sweep/1"
LOCK = ".lock"
#: Everything a sweep writes into its folder (all that ``--force`` removes but the held lock).
OWNED = (MANIFEST, RESULTS, RECORDS, CHUNKS, SESSIONS, "report", LOCK)


def _write_json(path: Path, obj: Any) -> None:
    write_json_atomic(path, obj, default=str)


def load_manifest(out_dir: str | Path) -> tuple[dict[str, Any] | None, str | None]:
    """``(manifest, None)``, ``(None, None)`` when there is none, ``(None, why)`` when it is damaged."""
    path = Path(out_dir) / MANIFEST
    if not path.is_file():
        return None, None
    try:
        manifest = json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        return None, f"{path} is not valid JSON (half-written or edited)"
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        return None, f"{path} is not an auvjax sweep manifest ({FORMAT})"
    if not isinstance(manifest.get("identity"), str) or not isinstance(manifest.get("plan"), dict):
        return None, f"{path} lacks the sweep identity or the chunk plan"
    return manifest, None


def read_manifest(out_dir: str | Path) -> dict[str, Any] | None:
    """The manifest, ``None`` when there is none; a damaged one raises :class:`SweepError`."""
    manifest, problem = load_manifest(out_dir)
    if problem:
        raise SweepError(f"{problem}; run the sweep again to rebuild it, or remove the folder")
    return manifest


def write_manifest(out_dir: str | Path, manifest: dict[str, Any]) -> None:
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    _write_json(Path(out_dir) / MANIFEST, manifest)


def _declared(out: Path) -> dict[str, dict[str, Any]]:
    """identity -> plan record over the chunk files that open and say whose they are."""
    found: dict[str, dict[str, Any]] = {}
    folder = out / CHUNKS
    for path in sorted(folder.glob("*.nc")) if folder.is_dir() else []:
        declared = chunk_identity(path)
        if declared is not None:
            found.setdefault(declared[0], declared[1])
    return found


def check_dir(
    out_dir: str | Path, sweep: Sweep, force: bool, say: Callable[[str], None] | None = None
) -> dict[str, Any] | None:
    """The manifest to resume from, ``None`` for a fresh start; refuse another sweep's folder.

    Without a usable manifest (deleted, half-written, edited), the folder is resumed from its
    chunk files when they are this sweep's (the returned manifest then has ``rebuilt`` set),
    and refused when any chunk file or ``results.nc`` declares another sweep.
    """
    say = say or (lambda _msg: None)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {str(out)!r} exists and is not a folder")
    if force:
        return None
    manifest, problem = load_manifest(out)
    if manifest is not None and manifest["identity"] != sweep.identity:
        old = manifest.get("sweep", {})
        raise SweepError(
            f"{out} holds results of a different sweep ({old.get('name')!r} from {old.get('path')}, "
            f"sha256 {str(old.get('sha256'))[:12]}); give another --out, or --force to replace them"
        )
    if manifest is not None:
        try:
            plan_from_record(sweep, manifest["plan"])
            return manifest
        except (ValueError, KeyError, TypeError):
            manifest, problem = None, f"{out / MANIFEST} records a chunk plan that does not fit this sweep (edited?)"
    if not out.is_dir():
        return None
    foreign = [p.name for p in out.iterdir() if p.name not in OWNED]
    if foreign and problem is None:
        raise SweepError(
            f"{out} is not empty ({', '.join(sorted(foreign)[:3])}...) and holds no sweep; "
            "give a new folder, or --force to write beside those files"
        )
    declared = _declared(out)
    others = [i for i in declared if i != sweep.identity]
    results_id = _results_identity(out)
    if results_id is not None and results_id != sweep.identity:
        others.append(results_id)
    what = problem or f"{out} has no {MANIFEST}"
    if others:
        raise SweepError(
            f"{what}, and it holds results of another sweep (identity {others[0][:12]}); "
            "give another --out, or --force to replace them"
        )
    if sweep.identity in declared:
        try:
            plan_from_record(sweep, declared[sweep.identity])
        except (ValueError, KeyError, TypeError):
            say(f"{what}; its chunk files record a plan that does not fit: starting a new plan")
            return None
        say(f"{what}: resuming from this sweep's chunk files")
        return {"identity": sweep.identity, "plan": declared[sweep.identity], "status": "running", "rebuilt": True}
    if problem:
        say(f"{problem}: starting afresh (no chunk file of this sweep to resume from)")
    return None


def _results_identity(out: Path) -> str | None:
    path = out / RESULTS
    if not path.is_file():
        return None
    try:
        import xarray

        with xarray.open_dataset(path, engine="h5netcdf") as ds:
            return str(ds.attrs.get("identity"))
    except MemoryError:
        raise
    except Exception:  # noqa: BLE001 - a damaged results.nc declares nothing; it is rebuilt
        return None


def clear_dir(out_dir: str | Path) -> None:
    """Remove the files a sweep writes (``OWNED``), nothing else (the lock stays: it is held)."""
    out = Path(out_dir)
    for name in OWNED:
        path = out / name
        if name == LOCK:
            continue
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


@contextlib.contextmanager
def folder_lock(out_dir: str | Path, *, readonly_ok: bool = False) -> Iterator[bool]:
    """Hold the folder's exclusive lock (``.lock``, :mod:`filelock`) for the block.

    A second sweep on a folder in use raises :class:`SweepError` at once. Yields ``True``
    when locked; ``False`` when the folder cannot be written and ``readonly_ok`` (a
    finished folder on a read-only file system is read, never written).
    """
    from filelock import FileLock, Timeout

    out = Path(out_dir)
    lock = FileLock(out / LOCK, timeout=0)
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock.acquire()
    except Timeout:
        raise SweepError(
            f"{out} is in use by another sweep (it holds {out / LOCK}); wait for it to finish, or give another --out"
        ) from None
    except OSError as exc:
        if readonly_ok and exc.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
            yield False
            return
        raise
    try:
        yield True
    finally:
        lock.release()


def environment() -> dict[str, Any]:
    """Package versions and the device, for the manifest."""
    import jax

    versions = {"python": sys.version.split()[0]}
    for pkg in ("auvjax", "jax", "jaxlib", "numpy", "xarray", "h5netcdf"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = None
    local = jax.local_devices()
    device = {
        "platform": local[0].platform,
        "kind": local[0].device_kind,
        "local_devices": len(local),
        "global_devices": jax.device_count(),
        "processes": jax.process_count(),
        "host": platform.node(),
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
    }
    return {"versions": versions, "device": device}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def new_manifest(sweep: Sweep, plan: Plan) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "status": "running",
        "identity": sweep.identity,
        "sweep": {"name": sweep.name, "path": sweep.path, "sha256": sweep.sha256, "text": sweep.text},
        "seed": sweep.seed,
        "n_runs": sweep.n_runs,
        "n_steps": sweep.n_steps,
        "dims": list(sweep.dims),
        "shape": list(sweep.shape),
        "plan": plan.record(),
        **environment(),
    }


def write_session(out_dir: str | Path, session: dict[str, Any]) -> None:
    folder = Path(out_dir) / SESSIONS
    folder.mkdir(parents=True, exist_ok=True)
    _write_json(folder / f"{session['started'].replace(':', '')}-p{session['process']}.json", session)


def read_sessions(out_dir: str | Path) -> list[dict[str, Any]]:
    folder = Path(out_dir) / SESSIONS
    if not folder.is_dir():
        return []
    sessions = []
    for path in sorted(folder.glob("*.json")):
        try:
            session = json.loads(path.read_bytes().decode("utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue  # a session file cut short by a kill or a full disk: its account is lost, not the runs
        if isinstance(session, dict) and "status" in session and "process" in session:
            sessions.append(session)
    return sessions
