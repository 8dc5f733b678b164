"""Compiled programs kept on disk, so a second process skips tracing, lowering and compiling.

Contract::

    start(folder)                 # keep executables in folder/executables (None: stop)
    call(jitted, fn, static_names, options, args, kwargs) -> outputs | MISS
    executable(jitted, fn, static_names, options, args, kwargs) -> compiled program | None

JAX's persistent compilation cache (``--compile-cache``) skips XLA's compile, but a second
process still traces and lowers the whole rollout (seconds, in Python) before it can look
the program up. Here the compiled executable itself is stored
(:func:`jax.experimental.serialize_executable.serialize`) under a key computed from the call
without tracing:

- the static arguments, walked field by field in their order (dataclasses, tuples, mappings,
  arrays by their bytes, floats by ``repr``, which round-trips; functions only when they are
  module-level names, with their defaults); a value of another kind, or a class defined
  outside auvjax whose source cannot be read, makes the call *unkeyable*: it goes through
  ``jax.jit`` as before;
- the dynamic arguments' tree and abstract values (shape, dtype, weak type) and shardings;
- JAX's and jaxlib's versions, the devices (kind, platform version), JAX's settings
  (``jax_enable_x64``, ...; all but the cache, log and traceback ones of
  :data:`IGNORED_SETTINGS`), ``XLA_FLAGS``, the compiler options, the sources of the auvjax
  package (hashed when the store starts, so an edit after that is not stored under the old
  code's key) and of the modules of every class (with its bases) or function met outside it.

Under ``jax_disable_jit``, ``jax_debug_nans`` or ``jax_debug_infs``, and for a remote cache
folder (``gs://...``), every call goes through ``jax.jit``. The files are pickles: keep the
folder as private as the code you run.

A miss compiles through ``jitted.lower(...).compile()`` (the persistent cache still serves
XLA's part), stores the executable atomically (only a program whose custom calls are in
:data:`SAFE_CALLS` or LAPACK's: a kernel bound only when a program using it is lowered would
crash a program loaded without lowering), and keeps it in memory for the process. The folder
holds at most :data:`MAX_BYTES` (1 GiB): past it, the least recently stored or loaded
programs are removed. A file
that cannot be read or loaded is compiled again and rewritten; a store that fails (a full
disk, an unpicklable tree) is skipped. The outputs are those of the same ``jax.jit`` call,
bit for bit: the same lowered program, compiled with the same options.
"""

from __future__ import annotations

import dataclasses
import enum
import hashlib
import inspect
import os
import pickle
import re
import sys
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

#: Returned by :func:`call` when the cache is off or the call is unkeyable.
MISS = object()

_FOLDER: list[Path | None] = [None]
_LOADED: dict[str, Any] = {}
#: Programs a process keeps in memory (:data:`_LOADED`; the oldest is dropped past it).
MAX_PROGRAMS = 64
_SOURCES: dict[str, str] = {}
#: What this process did, for tests and logs: compiled, loaded (from disk), reused (in memory).
COUNTS = {"compiled": 0, "loaded": 0, "reused": 0}


def programs(fn) -> int:
    """How many programs of ``fn`` this process holds from the store (compiled or loaded)."""
    return sum(1 for name in _LOADED.values() if name[0] == f"{fn.__module__}.{fn.__qualname__}")


def start(folder: str | os.PathLike | None) -> None:
    """Keep compiled programs in ``folder/executables`` from now on (``None``: stop; a remote
    folder such as ``gs://...``: off). The auvjax sources are hashed now."""
    remote = folder is not None and "://" in str(folder)
    _FOLDER[0] = None if folder is None or remote else Path(folder).expanduser() / "executables"
    _LOADED.clear()
    _SOURCES.clear()
    if _FOLDER[0] is not None:
        _source_hash("auvjax")


class _Unkeyable(Exception):
    pass


def _source_hash(module_name: str) -> str:
    """Hash of a module's source file (of every file of the auvjax package for ``auvjax``)."""
    if module_name not in _SOURCES:
        h = hashlib.sha256()
        if module_name == "auvjax":
            root = Path(__file__).resolve().parent
            for path in sorted(p for p in root.rglob("*") if p.suffix in (".py", ".toml", ".json")):
                h.update(str(path.relative_to(root)).encode())
                h.update(path.read_bytes())
        else:
            module = sys.modules.get(module_name)
            try:
                h.update(Path(inspect.getsourcefile(module) or "").read_bytes())
            except (TypeError, OSError) as exc:
                raise _Unkeyable(module_name) from exc
        _SOURCES[module_name] = h.hexdigest()
    return _SOURCES[module_name]


_LIBRARIES = ("auvjax", "builtins", "numpy", "jax", "jaxlib", "abc", "typing", "collections", "enum")


def _qualified(module: str | None, qualname: str) -> str:
    module = module or ""
    if module.split(".")[0] not in _LIBRARIES:
        return f"{module}.{qualname}@{_source_hash(module)}"  # a user's class or function: its source counts
    return f"{module}.{qualname}"


def _type_name(t: type) -> str:
    bases = [b for b in t.__mro__[1:] if (b.__module__ or "").split(".")[0] not in _LIBRARIES]
    return "<".join(
        [_qualified(t.__module__, t.__qualname__), *(_qualified(b.__module__, b.__qualname__) for b in bases)]
    )


def _walk(x: Any, out: list[str]) -> None:
    if x is None or isinstance(x, (bool, str, bytes)):
        out.append(f"{type(x).__name__}:{x!r}")
    elif isinstance(x, enum.Enum):
        out.append(f"{_type_name(type(x))}:{x.name}")
    elif isinstance(x, (int, np.integer)):
        out.append(f"{_type_name(type(x))}:{int(x)}")
    elif isinstance(x, (float, np.floating)):
        out.append(f"{_type_name(type(x))}:{float(x)!r}")
    elif isinstance(x, (np.ndarray, _jax_array())):
        if np.asarray(x).dtype == object:
            raise _Unkeyable("object array")
        try:
            a = np.asarray(x)
        except Exception as exc:
            raise _Unkeyable(type(x)) from exc
        out.append(f"array:{a.dtype}:{a.shape}:{hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()}")
    elif dataclasses.is_dataclass(x) and not isinstance(x, type):
        out.append(f"{_type_name(type(x))}(")
        for f in dataclasses.fields(x):
            out.append(f.name)
            _walk(getattr(x, f.name), out)
        out.append(")")
    elif isinstance(x, (tuple, list, frozenset, set)):
        items = sorted(x, key=repr) if isinstance(x, (set, frozenset)) else x
        out.append(f"{_type_name(type(x))}[{len(items)}")
        for item in items:
            _walk(item, out)
        out.append("]")
    elif isinstance(x, Mapping):  # in iteration order: what tracing sees
        out.append(f"{_type_name(type(x))}{{{len(x)}")
        for key in x:
            _walk(key, out)
            _walk(x[key], out)
        out.append("}")
    elif isinstance(x, type):
        out.append(f"type:{_type_name(x)}")
    elif isinstance(x, types.FunctionType) and x.__closure__ is None and _module_level(x):
        out.append(f"function:{_qualified(x.__module__, x.__qualname__)}")
        _walk(x.__defaults__, out)
        _walk(x.__kwdefaults__, out)
    else:
        raise _Unkeyable(type(x))


def _module_level(fn: types.FunctionType) -> bool:
    """Whether ``fn`` is what its module holds under its name (not a lambda or a local function)."""
    module = sys.modules.get(fn.__module__ or "")
    return module is not None and "." not in fn.__qualname__ and getattr(module, fn.__qualname__, None) is fn


def _jax_array() -> type:
    import jax

    return jax.Array


def _leaf(x: Any) -> str:
    import jax

    sharding = getattr(x, "sharding", None)
    where = "host" if sharding is None else repr(sharding)
    aval = jax.typeof(x)  # what jax.jit keys on: shape, dtype and weak type (a Python float is weak)
    return f"{aval.shape}:{aval.dtype}:{aval.weak_type}:{where}"


#: JAX settings that do not change a compiled program (caches, logs, tracebacks, printing);
#: every other setting is part of the key.
IGNORED_SETTINGS = frozenset(
    (
        "jax_log_compiles",
        "jax_explain_cache_misses",
        "jax_log_checkpoint_residuals",
        "jax_raise_persistent_cache_errors",
        "jax_persistent_cache_min_compile_time_secs",
        "jax_persistent_cache_min_entry_size_bytes",
        "jax_persistent_cache_enable_xla_caches",
        "jax_enable_compilation_cache",
        "jax_compilation_cache_dir",
        "jax_compilation_cache_check_contents",
        "jax_compilation_cache_max_size",
        "jax_traceback_filtering",
        "jax_debug_log_modules",
        "jax_logging_level",
        "jax_pprint_use_color",
        "jax_tracer_error_num_traceback_frames",
        "jax_compiler_detailed_logging_min_ops",
        "jax_cpu_get_local_topology_timeout_minutes",
        "jax_cpu_get_global_topology_timeout_minutes",
    )
)


def _key(fn, statics: dict[str, Any], dynamic: tuple, options: dict[str, Any]) -> str:
    import jax
    import jaxlib

    parts: list[str] = [fn.__module__, fn.__qualname__]
    _walk(statics, parts)
    _walk(options, parts)
    leaves, tree = jax.tree.flatten(dynamic)
    parts.append(str(tree))
    parts.extend(_leaf(x) for x in leaves)
    settings = {k: v for k, v in jax.config.values.items() if k not in IGNORED_SETTINGS}
    devices = jax.devices()
    parts += [
        jax.__version__,
        jaxlib.__version__,
        repr(devices),
        repr([(d.platform, d.device_kind) for d in devices]),
        str(getattr(devices[0].client, "platform_version", "")),
        repr(sorted(settings.items())),
        os.environ.get("XLA_FLAGS", ""),
        _source_hash("auvjax"),
    ]
    return hashlib.sha256("\x00".join(parts).encode()).hexdigest()


def call(jitted, fn, static_names: tuple[str, ...], options: dict[str, Any], args: tuple, kwargs: dict) -> Any:
    """``jitted(*args, **kwargs)`` from a stored executable (module docstring), or :data:`MISS`."""
    program = executable(jitted, fn, static_names, options, args, kwargs)
    if program is None:
        return MISS
    dyn_args, dyn_kwargs = _dynamic(fn, static_names, args, kwargs)
    return program(*dyn_args, **dyn_kwargs)


def executable(
    jitted,
    fn,
    static_names: tuple[str, ...],
    options: dict[str, Any],
    args: tuple,
    kwargs: dict,
    compile_options: dict[str, Any] | None = None,
):
    """The compiled program of ``jitted(*args, **kwargs)``: loaded from the store, or compiled
    (``jitted.lower(...).compile(compile_options)``) and stored; ``None`` when the store is
    off or the call is unkeyable. Called with the dynamic arguments only. A loaded program
    that fails on its first call (other than for its arguments: ``TypeError``,
    ``ValueError``) is removed from the store, compiled anew in its place, and the call is
    made with that (:class:`_FirstCallChecked`)."""
    import jax

    folder = _FOLDER[0]
    if folder is None or jax.config.jax_disable_jit or jax.config.jax_debug_nans or jax.config.jax_debug_infs:
        return None
    names = list(inspect.signature(fn).parameters)
    statics = {n: a for n, a in zip(names, args) if n in static_names}
    statics.update({n: v for n, v in kwargs.items() if n in static_names})
    keyed = options if compile_options is None else {"jit": options, "compile": compile_options}
    try:
        key = _key(fn, statics, _dynamic(fn, static_names, args, kwargs), keyed)
    except _Unkeyable:
        return None
    if key in _LOADED:
        COUNTS["reused"] += 1
        return _LOADED[key][1]
    name = f"{fn.__module__}.{fn.__qualname__}"
    path = folder / f"{key}.pkl"

    def compile_now(store: bool):
        lowered = jitted.lower(*args, **kwargs)
        compiled = lowered.compile() if compile_options is None else lowered.compile(compile_options)
        COUNTS["compiled"] += 1
        if store and _loadable(lowered.as_text()) and _sources_unchanged():
            _store(path, compiled)
        return compiled

    compiled = _load(path)
    if compiled is None:
        program = compile_now(store=True)
    else:
        COUNTS["loaded"] += 1
        program = _FirstCallChecked(compiled, path, lambda: compile_now(store=False))
    if len(_LOADED) >= MAX_PROGRAMS:  # the oldest goes, as a bounded jit cache's would
        _LOADED.pop(next(iter(_LOADED)))
    _LOADED[key] = (name, program)
    return program


def _dynamic(fn, static_names: tuple[str, ...], args: tuple, kwargs: dict) -> tuple[tuple, dict]:
    names = list(inspect.signature(fn).parameters)
    dyn_args = tuple(a for n, a in zip(names, args) if n not in static_names)
    return dyn_args, {n: v for n, v in kwargs.items() if n not in static_names}


class _FirstCallChecked:
    """A loaded executable (attributes as the ``Compiled`` it wraps). If its first call
    raises (a program this machine cannot run), the stored file is removed and the program
    compiled anew by ``recompile`` takes its place for that call and every later one; an
    error of the arguments (``TypeError``, ``ValueError``) is the caller's and is raised."""

    def __init__(self, compiled, path: Path, recompile):
        self._compiled, self._path, self._recompile = compiled, path, recompile

    def __getattr__(self, name: str):
        if name.startswith("__") or name in ("_compiled", "_path", "_recompile"):
            raise AttributeError(name)  # not yet set (a copy, a pickle): no recursion
        return getattr(self._compiled, name)

    def __call__(self, *args, **kwargs):
        if self._recompile is None:
            return self._compiled(*args, **kwargs)
        try:
            out = self._compiled(*args, **kwargs)
        except (TypeError, ValueError):
            raise
        except Exception:  # noqa: BLE001 - a stored program this machine cannot run: compiled anew
            self._path.unlink(missing_ok=True)
            self._compiled = self._recompile()
            out = self._compiled(*args, **kwargs)
        self._recompile = None  # checked: the arguments of the first call are no longer held
        return out


def _sources_unchanged() -> bool:
    """Whether every source hashed so far still reads the same (an edit since: do not store)."""
    seen = dict(_SOURCES)
    _SOURCES.clear()
    try:
        return all(_source_hash(name) == digest for name, digest in seen.items())
    except _Unkeyable:
        return False
    finally:
        _SOURCES.clear()
        _SOURCES.update(seen)


#: Custom calls a loaded program may make: SPMD markers, and LAPACK's kernels, which
#: :func:`_load` binds first. A program calling any other is not stored (a kernel that is
#: bound only when a program using it is lowered would crash a loaded one).
SAFE_CALLS = ("Sharding", "SPMDFullToShardShape", "SPMDShardToFullShape")


def _loadable(text: str) -> bool:
    targets = set(re.findall(r"custom_call\s*@([\w.]+)", text))
    return all(t in SAFE_CALLS or t.startswith("lapack_") for t in targets)


def _load(path: Path):
    import jax
    from jax.experimental.serialize_executable import deserialize_and_load

    try:
        # LAPACK's kernels (H's linear solve) are bound when a program using them is lowered;
        # a program loaded without lowering needs them bound first (as jax.export does).
        from jax._src.lax.linalg import initialize_lapack
    except ImportError:
        return None  # this JAX cannot bind them: compile instead
    try:
        initialize_lapack()
        payload, in_tree, out_tree, ids = pickle.loads(path.read_bytes())
        try:
            os.utime(path)  # recently used: the last to be pruned (MAX_BYTES)
        except OSError:
            pass
        by_id = {d.id: d for d in jax.devices()}
        return deserialize_and_load(payload, in_tree, out_tree, execution_devices=[by_id[i] for i in ids])
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 - damaged or from another build: compiled again, rewritten
        return None


def _store(path: Path, compiled) -> None:
    import jax
    from jax.experimental.serialize_executable import serialize

    from ._io import write_bytes_atomic

    try:
        shardings = jax.tree.leaves(compiled.input_shardings)  # the devices it runs on, in order
        ids = [d.id for d in shardings[0]._device_assignment] if shardings else [jax.devices()[0].id]
        blob = pickle.dumps((*serialize(compiled), ids))
        path.parent.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(path, blob)
        _prune(path.parent, keep=path)
    except Exception:  # noqa: BLE001 - best effort: the run goes on without a stored program
        return


#: The store's size limit: past it, the least recently used programs (by modification time,
#: which a load renews) are removed. Every edit of auvjax changes every key, so without a
#: limit a working checkout's folder would only grow.
MAX_BYTES = 1 << 30


def _prune(folder: Path, keep: Path) -> None:
    """Remove the least recently used ``*.pkl`` of ``folder`` until it holds at most
    :data:`MAX_BYTES` (never ``keep``, the program just stored)."""
    files = []
    for f in folder.glob("*.pkl"):
        try:
            st = f.stat()
        except OSError:  # removed by another process meanwhile
            continue
        files.append((st.st_mtime, st.st_size, f))
    total = sum(size for _, size, _ in files)
    for _, size, f in sorted(files, key=lambda t: t[0]):
        if total <= MAX_BYTES:
            break
        if f != keep:
            f.unlink(missing_ok=True)
            total -= size
