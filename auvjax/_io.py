"""Durable atomic file writes shared by the commands, the sweep store, studies and tuning.

Contract::

    write_bytes_atomic(path, data)                 # tmp file, fsync, os.replace, fsync folder
    write_json_atomic(path, obj, indent=2, default=None)
    with atomic_file(path) as tmp: writer(tmp)    # a writer that needs a file name (movies)
    jsonable(obj) -> JSON-ready copy       # NumPy/JAX arrays and scalars to lists and numbers, NaN to null
    os_error_line(exc, action) -> str              # one line: what failed, why, what to do

A reader sees the old file or the new one, never a part: the bytes go to a temporary name
beside ``path`` (it carries the process id and a random token, so several processes writing
into one folder, as a distributed sweep does, never share one), are flushed to the disk
(``fsync``) before the rename, and the folder is flushed after it, so a power loss cannot
leave a renamed but empty file. The file is created with mode 0666 less the umask, as
``open`` would. On any failure (a full disk, a read-only file system) the temporary file is
removed and the ``OSError`` propagates, with the target untouched.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # some file systems do not open folders; the rename stands anyway
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_bytes_atomic(path: str | Path, data: bytes | memoryview) -> None:
    """Write ``data`` to ``path`` durably and atomically (module docstring)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    with _replacing(tmp, path):
        try:
            view = memoryview(data).cast("B")
            while view:
                view = view[os.write(fd, view) :]
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """A temporary name beside ``path`` (same suffix, so a writer that picks its format by the
    name still does) for a writer that needs a file name, e.g. matplotlib's movie writers: when
    the block ends it is flushed and renamed over ``path``; when it raises, it is removed and
    ``path`` is untouched (module docstring)."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}-{secrets.token_hex(4)}.tmp{path.suffix}")
    with _replacing(tmp, path):
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def _replacing(tmp: Path, path: Path) -> Iterator[None]:
    """When the block ends, rename the written ``tmp`` over ``path`` and sync the folder; when it
    raises, remove ``tmp`` (``path`` untouched) and raise."""
    try:
        yield
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def write_json_atomic(path: str | Path, obj: Any, *, indent: int = 2, default: Any = None) -> None:
    """Write ``obj`` as JSON to ``path`` with :func:`write_bytes_atomic`."""
    write_bytes_atomic(path, (json.dumps(obj, indent=indent, default=default) + "\n").encode())


def jsonable(obj: Any) -> Any:
    """A JSON-ready copy of ``obj``: dicts, lists and tuples element by element, NumPy (or JAX)
    arrays to nested lists, NumPy scalars to Python numbers, NaN and ±inf to ``None``; strings,
    ``None`` and other objects as they are."""
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    if isinstance(obj, np.generic) or hasattr(obj, "__array__"):
        return jsonable(np.asarray(obj).tolist())
    return obj


_ADVICE = {
    errno.ENOSPC: "free disk space",
    errno.EDQUOT: "free space within your disk quota",
    errno.EROFS: "the file system is read-only: give a writable folder",
    errno.EACCES: "permission denied: make it writable or give another folder",
    errno.EPERM: "not permitted: make it writable or give another folder",
}


def os_error_line(exc: OSError, action: str) -> str:
    """``"cannot write X: No space left on device; free disk space, then ..."``, in one line."""
    where = f" {exc.filename}" if exc.filename else ""
    why = exc.strerror or str(exc)
    advice = _ADVICE.get(exc.errno or 0, "fix the cause")
    return f"cannot write{where}: {why}; {advice}, then {action}"
