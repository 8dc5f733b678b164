"""Tuning checkpoints: JSON for the scalars and history, ``.npz`` for the arrays, atomic.

A checkpoint is a folder ``DIR/checkpoints/iter_NNNNNN/`` holding ``state.json`` (the next
iteration, the cost scales, the history, the config text) and ``arrays.npz`` (the leaves
of ``theta`` and of the optimiser state, in ``jax.tree_util`` order). It is written under a
temporary name (its files by :func:`auvjax._io.write_bytes_atomic`) and renamed into place,
then ``DIR/checkpoints/latest.json`` is replaced (atomically) to point at it, so a crash at
any moment leaves the previous checkpoint readable. Arrays keep their dtype and bits, so a resumed run continues bit for bit.

A checkpoint counts only when both files read to the end (:func:`checkpoint_problem`): a
truncated ``arrays.npz``, a damaged ``state.json``, a ``latest.json`` that is damaged,
missing or names such a folder fall back to the newest intact ``iter_*`` folder
(:func:`latest_checkpoint`, saying why in ``notes``), whose iterations are then redone, bit
for bit as the first time; :func:`repair_pointer` points ``latest.json`` at it again.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
from pathlib import Path
from typing import Any

import jax
import numpy as np

from .. import _io
from .config import ConfigError

FORMAT = "auvjax-tune-checkpoint/1"


def save_checkpoint(root: Path, iteration: int, trees: dict[str, Any], meta: dict[str, Any], keep: int = 2) -> Path:
    """Write checkpoint ``iteration`` under ``root`` (``DIR/checkpoints``) and point ``latest`` at it.

    ``trees`` maps a name to a pytree of arrays (saved as ``name/i`` leaves); ``meta`` is
    JSON-serialisable. The ``keep`` newest checkpoints are kept.
    """
    root.mkdir(parents=True, exist_ok=True)
    name = f"iter_{iteration:06d}"
    final = root / name
    tmp = root / f".{name}.{os.getpid()}.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    arrays = {}
    for tree_name, tree in trees.items():
        for i, leaf in enumerate(jax.tree_util.tree_leaves(tree)):
            arrays[f"{tree_name}/{i}"] = np.asarray(leaf)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    _io.write_bytes_atomic(tmp / "arrays.npz", buffer.getbuffer())
    _io.write_bytes_atomic(
        tmp / "state.json", json.dumps({"format": FORMAT, "iteration": iteration, **meta}, indent=1).encode()
    )
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    _io.write_bytes_atomic(root / "latest.json", json.dumps({"checkpoint": name, "iteration": iteration}).encode())
    done = sorted(p for p in root.glob("iter_*") if p.is_dir())
    for old in done[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def checkpoint_problem(path: Path) -> str | None:
    """Why the checkpoint folder ``path`` cannot be resumed from (a file missing, truncated or
    not a checkpoint's), or ``None`` when both files read to the end."""
    try:
        meta = json.loads((path / "state.json").read_bytes())
    except FileNotFoundError:
        return "has no state.json"
    except (OSError, ValueError):
        return "has a damaged state.json (not JSON)"
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or not isinstance(meta.get("iteration"), int):
        return "has a state.json that is not a tuning checkpoint's"
    try:
        with np.load(path / "arrays.npz") as data:
            for key in data.files:
                data[key]  # reads every array to the end (a truncated file fails here)
    except FileNotFoundError:
        return "has no arrays.npz"
    except MemoryError:
        raise
    except Exception as exc:  # noqa: BLE001 - zipfile/zlib/NumPy raise many types for a damaged file
        return f"has a damaged arrays.npz ({type(exc).__name__})"
    return None


def _pointer(root: Path) -> tuple[Path | None, str | None]:
    """The folder ``latest.json`` names (``None`` when it is missing or damaged) and why not."""
    pointer = root / "latest.json"
    if not pointer.is_file():
        return None, None
    try:
        name = json.loads(pointer.read_bytes())["checkpoint"]
    except (OSError, ValueError, KeyError, TypeError):
        return None, f"{pointer} is damaged"
    if not isinstance(name, str) or not re.fullmatch(r"iter_\d{6}", name):
        return None, f"{pointer} names no checkpoint ({name!r})"
    return root / name, None


def latest_checkpoint(root: Path, notes: list[str] | None = None) -> Path | None:
    """The checkpoint to resume from: the intact folder ``latest.json`` points at, else the
    newest intact ``iter_*`` folder; ``None`` when there is none. What was passed over, and why,
    is appended to ``notes`` (one line each)."""
    named, why = _pointer(root)
    notes = [] if notes is None else notes
    if why:
        notes.append(why)
    folders = sorted((p for p in root.glob("iter_*") if p.is_dir()), reverse=True) if root.is_dir() else []
    for path in ([named] if named is not None else []) + [p for p in folders if p != named]:
        problem = checkpoint_problem(path) if path.is_dir() else "is missing"
        if problem is None:
            return path
        notes.append(f"checkpoint {path} {problem}")
    return None


def repair_pointer(root: Path, path: Path) -> None:
    """Point ``latest.json`` at ``path`` (when it names another folder, or is damaged)."""
    named, _ = _pointer(root)
    if named != path:
        iteration = json.loads((path / "state.json").read_bytes())["iteration"]
        _io.write_bytes_atomic(
            root / "latest.json", json.dumps({"checkpoint": path.name, "iteration": iteration}).encode()
        )


def load_checkpoint(path: Path, templates: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read a checkpoint; ``templates`` give each tree's structure, shapes and dtypes.

    Returns ``(trees, meta)``; raises :class:`ConfigError` when the arrays do not fit the
    templates (a checkpoint of another configuration).
    """
    meta = json.loads((path / "state.json").read_text())
    if meta.get("format") != FORMAT:
        raise ConfigError(f"{path}: not an auvjax tuning checkpoint (format {meta.get('format')!r})")
    trees = {}
    with np.load(path / "arrays.npz") as data:
        for name, template in templates.items():
            leaves, treedef = jax.tree_util.tree_flatten(template)
            loaded = []
            for i, ref in enumerate(leaves):
                key = f"{name}/{i}"
                ref = np.asarray(ref)
                if key not in data or data[key].shape != ref.shape or data[key].dtype != ref.dtype:
                    raise ConfigError(f"{path}: {key} does not match this configuration (shape or dtype differs)")
                loaded.append(data[key])
            if f"{name}/{len(leaves)}" in data:
                raise ConfigError(f"{path}: {name} has more leaves than this configuration")
            trees[name] = jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(x) for x in loaded])
    return trees, meta
