"""Run folders: the folder rules that sweep, study and tune share.

Contract::

    kind = FolderKind(name, manifest, format, owned, error=FolderError, store_error=FolderError)
    kind.check_path(out)                           # refuse a path that exists and is not a folder
    with kind.lock(out, readonly_ok=False, lead=None) as locked: ...   # exclusive, or refused at once
    kind.load(out) -> (manifest, None) | (None, None) | (None, why)     # none, or damaged: why
    kind.read(out) -> manifest | None              # a damaged manifest raises kind.error
    kind.write(out, manifest)                      # durable and atomic, ``format`` set
    kind.finished(out, identity) -> manifest | None  # status "complete" with this identity
    kind.refuse_other(out, manifest, identity, what)  # another identity: one line naming it
    kind.refuse_foreign(out)                       # files that are not this kind's: one line
    kind.clear(out)                                # remove what this kind writes, nothing else
    kind.remove_stale(out, *subfolders)            # temporary files left by killed writers
    with kind.os_errors(action): ...               # OSError -> one kind.store_error line
    folder_lock(out, name="run")                   # the lock alone
    identity_of(obj) -> str                        # sha256 of an object's canonical JSON

A run folder holds one manifest (JSON: ``format``, ``identity``, ``status``, and what the
kind records) beside the files its kind writes (``owned``, names or ``fnmatch`` patterns).
The rules, the same for ``auvjax sweep``, ``auvjax study`` and ``auvjax tune``:

- **Locked.** While a run writes, it holds ``.lock`` (:mod:`filelock`); a second run on the
  folder is refused at once, in one line naming the folder. The processes of one
  ``jax.distributed`` run share the folder: only process 0 takes the lock.
- **Identity-checked.** A folder whose manifest has another identity (other settings) is
  refused unless ``--force``; a folder holding files that are not the kind's is refused unless
  ``--force`` (which then writes beside them). ``--force`` removes only the kind's own files.
- **Damage is named.** A manifest that is not JSON, not this kind's ``format``, or lacks the
  identity is reported with why; each kind then rebuilds it from what its results declare.
- **Durable.** Every file goes through :func:`auvjax._io.write_bytes_atomic` (a reader sees the
  old file or the new one); an ``OSError`` (full disk, read-only, permissions) ends in one
  line saying what to free or change and that running the same command again resumes.
- **Finished is final.** A rerun of a finished folder with intact results reads it and
  rewrites nothing (each kind checks its results before saying so).
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import fnmatch
import hashlib
import json
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from . import _io
from .scenario import ScenarioError

LOCK = ".lock"
#: Temporary files of :func:`auvjax._io.write_bytes_atomic` (and of the writers before it).
STALE = ".*.tmp"


class FolderError(ScenarioError):
    """A run folder that cannot be used as asked (in use, another run's, unwritable): one line, exit 2."""


def identity_of(obj: Any) -> str:
    """The sha256 of ``obj`` as canonical JSON (sorted keys): equal settings, equal identity."""
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def _is_lead() -> bool:
    import jax

    return jax.process_index() == 0


@contextlib.contextmanager
def folder_lock(
    out: str | Path,
    *,
    name: str = "run",
    error: type[ScenarioError] = FolderError,
    readonly_ok: bool = False,
    lead: bool | None = None,
) -> Iterator[bool]:
    """Hold ``out``'s exclusive lock (``.lock``) for the block; a folder in use raises ``error``.

    Yields ``True`` when locked; ``False`` when the folder cannot be written and ``readonly_ok``
    (a finished folder on a read-only file system is read, never written), and on the processes
    other than 0 of a distributed run (``lead`` ``None``: ``jax.process_index() != 0``).
    """
    from filelock import FileLock, Timeout

    if not (_is_lead() if lead is None else lead):
        yield True  # process 0 of this distributed run holds it for all of them
        return
    out = Path(out)
    lock = FileLock(out / LOCK, timeout=0)
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock.acquire()
    except Timeout:
        raise error(
            f"{out} is in use by another {name} (it holds {out / LOCK}); wait for it to finish, or give another --out"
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


@dataclasses.dataclass(frozen=True)
class FolderKind:
    """The folder rules of one kind of run (module docstring).

    Attributes:
      name: what the messages call a run of this kind ("sweep", "study", "tuning run").
      manifest: the manifest's file name; format: its ``format`` value.
      owned: everything this kind writes into its folder (names or ``fnmatch`` patterns),
        what ``clear`` removes; the lock and stale temporary files count as owned.
      error: raised for refusals; store_error: raised for an ``OSError``.
      required: manifest keys that must hold a dict (besides ``identity``).
      legacy: accept a manifest without ``format`` (written before there was one).
    """

    name: str
    manifest: str
    format: str
    owned: tuple[str, ...]
    error: type[ScenarioError] = FolderError
    store_error: type[ScenarioError] = FolderError
    required: tuple[str, ...] = ()
    legacy: bool = False

    def check_path(self, out: str | Path) -> None:
        if Path(out).exists() and not Path(out).is_dir():
            raise self.error(f"--out {str(out)!r} exists and is not a folder")

    def lock(self, out: str | Path, *, readonly_ok: bool = False, lead: bool | None = None):
        return folder_lock(out, name=self.name, error=self.error, readonly_ok=readonly_ok, lead=lead)

    def load(self, out: str | Path) -> tuple[dict[str, Any] | None, str | None]:
        """``(manifest, None)``, ``(None, None)`` when there is none, ``(None, why)`` when it is damaged."""
        path = Path(out) / self.manifest
        if not path.is_file():
            return None, None
        try:
            manifest = json.loads(path.read_bytes().decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError):
            return None, f"{path} is not valid JSON (half-written or edited)"
        fmt = manifest.get("format", None if self.legacy else "") if isinstance(manifest, dict) else ""
        if fmt not in (self.format, None):
            return None, f"{path} is not an auvjax {self.name} manifest ({self.format})"
        if not isinstance(manifest.get("identity"), str) or any(
            not isinstance(manifest.get(k), dict) for k in self.required
        ):
            return None, f"{path} lacks the {self.name} identity" + "".join(f" or the {k}" for k in self.required)
        return manifest, None

    def read(self, out: str | Path) -> dict[str, Any] | None:
        """The manifest, ``None`` when there is none; a damaged one raises ``error``."""
        manifest, problem = self.load(out)
        if problem:
            raise self.error(f"{problem}; run the {self.name} again to rebuild it, or remove the folder")
        return manifest

    def write(self, out: str | Path, manifest: dict[str, Any]) -> None:
        """Write the manifest (``format`` first), durably and atomically."""
        Path(out).mkdir(parents=True, exist_ok=True)
        record = {"format": self.format, **{k: v for k, v in manifest.items() if k != "format"}}
        _io.write_json_atomic(Path(out) / self.manifest, record, default=str)

    def finished(self, out: str | Path, identity: str) -> dict[str, Any] | None:
        """The manifest of a finished run of ``identity`` in ``out``, else ``None`` (read only)."""
        manifest, _ = self.load(out)
        if manifest is None or manifest["identity"] != identity or manifest.get("status") != "complete":
            return None
        return manifest

    def refuse_other(self, out: str | Path, manifest: dict[str, Any] | None, identity: str, what: str) -> None:
        """Raise when ``manifest`` is another run's; ``what`` names it ("results of a different sweep (...)")."""
        if manifest is not None and manifest.get("identity") != identity:
            raise self.error(f"{out} holds {what}; give another --out, or --force to replace them")

    def _owned(self, name: str) -> bool:
        return name == LOCK or fnmatch.fnmatchcase(name, STALE) or any(fnmatch.fnmatchcase(name, p) for p in self.owned)

    def foreign(self, out: str | Path) -> list[str]:
        """The names in ``out`` that this kind does not write."""
        out = Path(out)
        return sorted(p.name for p in out.iterdir() if not self._owned(p.name)) if out.is_dir() else []

    def refuse_foreign(self, out: str | Path) -> None:
        if foreign := self.foreign(out):
            raise self.error(
                f"{out} is not empty ({', '.join(foreign[:3])}...) and holds no {self.name}; "
                "give a new folder, or --force to write beside those files"
            )

    def clear(self, out: str | Path) -> None:
        """Remove the files this kind writes (``owned``), nothing else (the lock stays: it is held)."""
        out = Path(out)
        for path in sorted(out.iterdir()) if out.is_dir() else []:
            if path.name == LOCK or not self._owned(path.name):
                continue
            if path.is_dir():
                shutil.rmtree(path)
            else:
                path.unlink()

    def remove_stale(self, out: str | Path, *subfolders: str) -> None:
        """Remove the temporary files of killed or failed writers (never a finished file)."""
        for folder in (Path(out), *(Path(out) / s for s in subfolders)):
            for stale in folder.glob(STALE) if folder.is_dir() else []:
                shutil.rmtree(stale) if stale.is_dir() else stale.unlink()

    @contextlib.contextmanager
    def os_errors(self, action: str | Callable[[], str]) -> Iterator[None]:
        """Turn an ``OSError`` of the block into one ``store_error`` line ending in ``action``."""
        try:
            yield
        except OSError as exc:
            raise self.store_error(_io.os_error_line(exc, action() if callable(action) else action)) from None
