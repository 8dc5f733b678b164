"""Arguments and helpers shared by several subcommands."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

from .._io import write_json_atomic


class UserError(Exception):
    """Bad input found by a command: reported in one line, exit code 2 (re-exported by :mod:`auvjax.cli`)."""


def add_file_sets_arg(p: argparse.ArgumentParser, example: str, recorded: str) -> None:
    """``--set KEY=VALUE`` (into ``args.sets``): change a key of the command's TOML file for one run."""
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"change a key of the file for this run, e.g. --set duration=2 or --set {example} "
        f"(a TOML value; dotted keys reach into tables; repeatable; {recorded})",
    )


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario",
        default="paper",
        help="'paper' (built in), a shipped scenario name, fleet:M[,key=value] (auvjax.fleet) or a scenario JSON file",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=JSON",
        help="override a scenario field, e.g. --set gains.kappa=0.5 (repeatable)",
    )


def add_devices_arg(p: argparse.ArgumentParser) -> None:
    """How a command's JAX runs: ``--devices N``, host (CPU) devices to split batches over, and
    ``--compile-cache DIR``, JAX's persistent compilation cache (both applied by
    :func:`auvjax.cli.start_devices`, before anything starts JAX)."""
    from ..sharding import usable_cores

    p.add_argument(
        "--devices",
        type=int,
        metavar="N",
        help=f"host (CPU) devices to split batches over (default: one per usable core, {usable_cores()} here, "
        "unless XLA_FLAGS sets a count; 1: a single device). Results do not depend on it",
    )
    p.add_argument(
        "--compile-cache",
        default=default_compile_cache(),
        metavar="DIR",
        help="JAX persistent compilation cache: a second run with the same shapes loads its compiled "
        "programs from here ('off' to disable; default %(default)s)",
    )


def default_compile_cache() -> str:
    """``$AUVJAX_COMPILE_CACHE`` (a folder, or ``off``), else ``$XDG_CACHE_HOME/auvjax/jax``."""
    if os.environ.get("AUVJAX_COMPILE_CACHE"):
        return os.environ["AUVJAX_COMPILE_CACHE"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "auvjax", "jax")


def compile_cache_problem(folder: str, name: str = "--compile-cache") -> tuple[str, bool] | None:
    """Why ``--compile-cache folder`` cannot be used, and whether the command refuses it
    (``True``: a typo, exit code 2) or runs without the cache (``False``: a folder it may not
    write); ``None`` when it is usable (it is created when first written). Creates nothing.

    Refused: ``''`` (an unset shell variable: JAX would write ``executables/`` into the working
    folder), an existing file, a path through a file. Run without: a folder, or the nearest
    existing folder above it, that this user cannot write (a read-only home or shared cache)."""
    fix = "give a folder (created if needed), or --compile-cache off"
    what = f"{name} {folder!r}"
    if not folder.strip():
        return f"{what} is empty: {fix}", True
    if "://" in folder:  # a remote cache (gs://...): JAX's to check
        return None
    target = Path(folder).expanduser()
    if target.exists() and not target.is_dir():
        return f"{what} is an existing file, not a folder: {fix}", True
    parent = _nearest_existing(target.resolve())
    if not parent.is_dir():
        return f"{what}: {str(parent)!r} is a file, not a folder: {fix}", True
    if not os.access(parent, os.W_OK | os.X_OK):
        where = "folder" if parent == target.resolve() else f"folder {str(parent)!r} above it"
        return f"{what}: the {where} is not writable; running without the compilation cache", False
    return None


def start_compile_cache(args: argparse.Namespace) -> None:
    """Turn on the persistent compilation cache of ``--compile-cache`` (unless ``off``, or
    already set by the caller's JAX configuration). A folder that cannot be used is refused or
    run without, in one line (:func:`compile_cache_problem`)."""
    folder = getattr(args, "compile_cache", None)
    if folder is None or folder == "off":
        return
    from_env = folder == os.environ.get("AUVJAX_COMPILE_CACHE")  # the default, from the environment
    problem = compile_cache_problem(folder, "--compile-cache (AUVJAX_COMPILE_CACHE)" if from_env else "--compile-cache")
    if problem is not None:
        line, refuse = problem
        if refuse:
            raise UserError(line)
        print(f"auvjax {getattr(args, 'command', '')}: warning: {line}", file=sys.stderr)
        return
    import jax

    from .. import executables

    if not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", folder)
        # the small programs too (keys, parameters): each compiles in well under JAX's 1 s threshold,
        # but a dozen of them cost a second run most of its start-up
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    executables.start(jax.config.jax_compilation_cache_dir)  # whole programs: no tracing on a second run


def _nearest_existing(path: Path) -> Path:
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def check_writable_file(path: str | None, name: str = "output", create: bool = True, example: str = "out") -> None:
    """Fail before any work if ``path`` (given as option ``name``) cannot be written as a file:
    an existing folder, a file on the way, an unwritable folder. ``create``: make its folder."""
    if path is None:
        return
    target = Path(path).expanduser()
    if target.is_dir():
        raise IsADirectoryError(
            f"{name} {path!r} is an existing folder; name a file in it, e.g. {path.rstrip('/')}/{example}"
        )
    parent = _nearest_existing(target.resolve().parent)
    if not parent.is_dir():
        raise NotADirectoryError(f"cannot write {name} {path!r}: {str(parent)!r} is a file, not a folder")
    if not os.access(parent, os.W_OK):
        raise PermissionError(f"cannot write {name} {path!r}: folder {str(parent)!r} is not writable")
    if create:
        target.resolve().parent.mkdir(parents=True, exist_ok=True)


def check_writable_dir(path: str | None, name: str = "output folder") -> None:
    """Fail before any work if ``path`` cannot be (made into) a writable folder; creates nothing."""
    if path is None:
        return
    target = Path(path).expanduser()
    if target.exists() and not target.is_dir():
        raise NotADirectoryError(f"{name} {path!r} is an existing file; name a folder (it is created if needed)")
    parent = _nearest_existing(target.resolve())
    if not parent.is_dir():
        raise NotADirectoryError(f"cannot make {name} {path!r}: {str(parent)!r} is a file, not a folder")
    if not os.access(parent, os.W_OK):
        raise PermissionError(f"cannot write {name} {path!r}: folder {str(parent)!r} is not writable")


def write_json(path: str | Path, obj: Any) -> None:
    write_json_atomic(path, obj)
