"""Tuning checkpoints: JSON for the scalars and history, ``.npz`` for the arrays, atomic.

A checkpoint is a folder ``DIR/checkpoints/iter_NNNNNN/`` holding ``state.json`` (the next
iteration, the cost scales, the history, the config text) and ``arrays.npz`` (the leaves
of ``theta`` and of the optimiser state, in ``jax.tree_util`` order). It is written under a
temporary name (its files by :func:`auvjax._io.write_bytes_atomic`) and renamed into place,
then ``DIR/checkpoints/latest.json`` is replaced (atomically) to point at it, so a crash at
any moment leaves the previous checkpoint readable. Arrays keep their dtype and bits, so a resumed run continues bit for bit.
"""

from __future__ import annotations

import io
import json
import os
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


def latest_checkpoint(root: Path) -> Path | None:
    """The folder ``latest.json`` points at, or ``None`` when there is no checkpoint."""
    pointer = root / "latest.json"
    if not pointer.is_file():
        return None
    try:
        name = json.loads(pointer.read_text())["checkpoint"]
    except (json.JSONDecodeError, KeyError, TypeError):
        raise ConfigError(f"{pointer} is damaged; delete it to restart from the newest iter_* folder by hand") from None
    path = root / name
    if not (path / "state.json").is_file() or not (path / "arrays.npz").is_file():
        raise ConfigError(f"checkpoint {path} named by {pointer} is incomplete")
    return path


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
