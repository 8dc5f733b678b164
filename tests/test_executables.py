"""Compiled programs stored on disk (auvjax.executables): a second process loads the executable
instead of tracing, lowering and compiling, with the same results bit for bit."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import env_without_session_cache

import auvjax
from auvjax import executables
from auvjax.engine import run_batch

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def store(tmp_path):
    """The folder of stored programs (started by the test); the store is off after it."""
    yield tmp_path / "executables"
    executables.start(None)


def _same(a, b) -> None:
    assert set(a.metrics) == set(b.metrics)
    for name in a.metrics:
        np.testing.assert_array_equal(a.metrics[name], b.metrics[name], err_msg=name)


def test_a_stored_program_is_loaded_not_traced_and_gives_the_same_results(store) -> None:
    plain = auvjax.simulate(duration=0.01, x64=True)  # through jax.jit, the store off
    executables.start(store.parent)
    before = dict(executables.COUNTS)
    first = auvjax.simulate(duration=0.01, x64=True)
    assert executables.COUNTS["compiled"] == before["compiled"] + 1
    assert len(list(store.glob("*.pkl"))) == 1
    executables._LOADED.clear()  # as a new process: only the file remains
    traced = run_batch._jitted()._cache_size()  # jax.jit's own variants
    second = auvjax.simulate(duration=0.01, x64=True)
    assert executables.COUNTS["loaded"] == before["loaded"] + 1
    assert run_batch._jitted()._cache_size() == traced  # nothing traced
    _same(plain, first)
    _same(first, second)
    auvjax.simulate(duration=0.01, x64=True, law="ndsc")  # another static configuration: another program
    auvjax.simulate(duration=0.02, x64=True)  # another horizon likewise
    assert len(list(store.glob("*.pkl"))) == 3


def test_a_damaged_file_is_compiled_again_and_rewritten(store) -> None:
    executables.start(store.parent)
    first = auvjax.simulate(duration=0.01, x64=True)
    (path,) = store.glob("*.pkl")
    path.write_bytes(b"not a program")
    executables._LOADED.clear()
    compiled = executables.COUNTS["compiled"]
    again = auvjax.simulate(duration=0.01, x64=True)
    assert executables.COUNTS["compiled"] == compiled + 1
    assert path.read_bytes() != b"not a program"
    _same(first, again)


def test_the_store_keeps_its_size_limit_removing_the_least_recently_used(store, monkeypatch) -> None:
    executables.start(store.parent)
    auvjax.simulate(duration=0.01, x64=True)
    (first,) = store.glob("*.pkl")
    auvjax.simulate(duration=0.02, x64=True)
    (second,) = set(store.glob("*.pkl")) - {first}
    os.utime(first, (2, 2))
    os.utime(second, (1, 1))  # the older of the two, until it is used
    executables._LOADED.clear()
    auvjax.simulate(duration=0.02, x64=True)  # loaded: now the most recently used
    assert second.stat().st_mtime > 2
    monkeypatch.setattr(executables, "MAX_BYTES", int(2.5 * max(first.stat().st_size, second.stat().st_size)))
    auvjax.simulate(duration=0.03, x64=True)  # a third program: past the limit
    left = set(store.glob("*.pkl"))
    assert first not in left and second in left and len(left) == 2
    monkeypatch.setattr(executables, "MAX_BYTES", 0)
    auvjax.simulate(duration=0.04, x64=True)  # the one just stored is kept, whatever the limit
    assert len(list(store.glob("*.pkl"))) == 1


def test_a_process_keeps_a_bounded_number_of_programs(store, monkeypatch) -> None:
    executables.start(store.parent)
    monkeypatch.setattr(executables, "MAX_PROGRAMS", 1)
    auvjax.simulate(duration=0.01, x64=True)
    auvjax.simulate(duration=0.02, x64=True)
    assert len(executables._LOADED) == 1  # the first was dropped from memory (its file stays)
    assert len(list(store.glob("*.pkl"))) == 2


class _Unrunnable:
    """A stored program this machine cannot run."""

    def __call__(self, *args, **kwargs):
        raise RuntimeError("cannot run here")


def test_a_loaded_program_that_cannot_run_is_compiled_anew(store, monkeypatch) -> None:
    executables.start(store.parent)
    first = auvjax.simulate(duration=0.01, x64=True)
    (path,) = store.glob("*.pkl")
    executables._LOADED.clear()
    monkeypatch.setattr(executables, "_load", lambda _path: _Unrunnable())
    compiled = executables.COUNTS["compiled"]
    again = auvjax.simulate(duration=0.01, x64=True)
    assert executables.COUNTS["compiled"] == compiled + 1 and not path.exists()
    _same(first, again)
    assert auvjax.simulate(duration=0.01, x64=True) is not None  # the new program serves later calls
    assert executables.COUNTS["compiled"] == compiled + 1


def test_keys_separate_what_changes_a_program(tmp_path) -> None:
    """Values in the static arguments count by their bits; a class outside auvjax by its source;
    a closure makes the call unkeyable (it goes through jax.jit)."""

    def key(statics):
        return executables._key(test_keys_separate_what_changes_a_program, statics, ((), {}), {})

    assert key({"a": 0.1}) != key({"a": np.nextafter(0.1, 1.0)})
    assert key({"a": np.zeros(3)}) != key({"a": np.array([0.0, 0.0, 1e-300])})
    assert key({"a": (1, 2)}) != key({"a": [1, 2]})
    module = tmp_path / "user_law_mod.py"
    module.write_text("import dataclasses\n@dataclasses.dataclass(frozen=True)\nclass Law:\n    k: float = 1.0\n")
    sys.path.insert(0, str(tmp_path))
    try:
        import user_law_mod

        first = key({"law": user_law_mod.Law()})
        module.write_text(module.read_text() + "    def extra(self):\n        return 2\n")
        assert not executables._sources_unchanged()  # an edit since it was hashed: nothing is stored
        executables._SOURCES.pop("user_law_mod", None)
        assert key({"law": user_law_mod.Law()}) != first
        (tmp_path / "user_base_mod.py").write_text("class Base:\n    def gain(self):\n        return 1\n")
        (tmp_path / "user_sub_mod.py").write_text(
            "import dataclasses\nfrom user_base_mod import Base\n@dataclasses.dataclass(frozen=True)\nclass Law(Base):\n    k: float = 1.0\n"
        )
        import user_sub_mod

        first = key({"law": user_sub_mod.Law()})
        (tmp_path / "user_base_mod.py").write_text("class Base:\n    def gain(self):\n        return 2\n")
        executables._SOURCES.pop("user_base_mod", None)
        assert key({"law": user_sub_mod.Law()}) != first  # its base class's module counts too
    finally:
        sys.path.remove(str(tmp_path))
        for name in ("user_law_mod", "user_base_mod", "user_sub_mod"):
            sys.modules.pop(name, None)
            executables._SOURCES.pop(name, None)
    assert key({"a": 1, "b": 2}) != key({"b": 2, "a": 1})  # mappings in their order, as tracing sees them
    scale = 2.0
    with pytest.raises(executables._Unkeyable):
        key({"f": lambda x: x * scale})
    with pytest.raises(executables._Unkeyable):  # a lambda has no name to tell it from another
        key({"f": lambda x: x})
    assert key({"f": _module_function}) == key({"f": _module_function})

    @dataclasses.dataclass(frozen=True)
    class Opaque:
        thing: object

    with pytest.raises(executables._Unkeyable):
        key({"o": Opaque(object())})


def _module_function(x, k=2.0):
    return x * k


def test_an_edit_after_the_store_starts_is_not_stored(store, monkeypatch) -> None:
    """A program compiled after the package's sources changed is not stored under the key of
    the code this process imported."""
    executables.start(store.parent)
    monkeypatch.setattr(executables, "_sources_unchanged", lambda: False)
    auvjax.simulate(duration=0.01, x64=True)
    assert not list(store.glob("*.pkl"))


def test_a_second_process_loads_the_program(tmp_path) -> None:
    """Across processes (the point of it): same metrics; no new file; a loaded program that
    calls LAPACK (H's solve) runs (it crashed before its kernels were bound first)."""
    cache = tmp_path / "cache"
    env = env_without_session_cache(AUVJAX_COMPILE_CACHE="off")
    cmd = [sys.executable, "-m", "auvjax.cli", "simulate", "--duration", "0.02", "--compile-cache", str(cache)]
    outs = []
    for i in range(2):
        out = tmp_path / f"m{i}.json"
        proc = subprocess.run(
            [*cmd, "--metrics-json", str(out)],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=240,
            env=env,
            check=False,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        outs.append(out.read_text())
        files = sorted(p.name for p in (cache / "executables").iterdir())
        if i == 0:
            stored = files
            assert len(stored) == 1
    assert files == stored
    assert outs[0] == outs[1]


@pytest.mark.parametrize("mode", ["reverse", "forward"])
def test_tuning_programs_are_stored_and_loaded(store, mode, monkeypatch) -> None:
    """The tune gradient (either mode) and the forward cost load in a second process, bit for bit."""
    import jax.numpy as jnp

    from auvjax.params import params_from_scenario
    from auvjax.simulation import make_config
    from auvjax.tune import objective
    from auvjax.tune.cost import CostSpec, coefficients
    from auvjax.tune.gains import initial_theta
    from auvjax.tune.problem import seed_keys

    data = auvjax.paper_scenario()
    cfg = dataclasses.replace(make_config(data, duration=0.02), tail_window=0.01)
    params = params_from_scenario(data, jnp.float64)
    theta = {k: jnp.asarray(v) for k, v in initial_theta(params, ("k1", "Gamma"), "fleet").items()}
    keys = seed_keys(np.array([0, 7]))
    adjacency = jnp.broadcast_to(params.adjacency, (2,) + params.adjacency.shape)
    args = (theta, params, keys, adjacency, {}, coefficients((1.0, 0.3, 0.2), (8.7, 9.6e10, 7.2)))
    static = {"cfg": cfg, "spec": CostSpec(tail_window=0.01), "chunk": 5 if mode == "reverse" else None}
    more = {} if mode == "reverse" else {"mode": "forward"}

    def run():
        objective._COMPILED.clear()
        grad = objective.compile_value_and_grad(*args, **static, **more)
        return grad(*args), objective.evaluate(*args, **static)

    plain = run()  # store off: jax.jit
    executables.start(store.parent)
    before = dict(executables.COUNTS)
    first = run()
    assert executables.COUNTS["compiled"] == before["compiled"] + 2
    assert len(list(store.glob("*.pkl"))) == 2
    executables._LOADED.clear()  # as a new process: only the files remain
    second = run()
    assert executables.COUNTS["loaded"] == before["loaded"] + 2
    assert executables.COUNTS["compiled"] == before["compiled"] + 2  # nothing traced or compiled
    assert objective.compile_value_and_grad(*args, **static, **more).memory_analysis() is not None
    executables._LOADED.clear()
    monkeypatch.setattr(executables, "_load", lambda _path: _Unrunnable())  # stored, but cannot run here
    third = run()
    assert executables.COUNTS["compiled"] == before["compiled"] + 4  # both compiled anew
    pairs = [(plain, first), (first, second), (first, third)]
    if mode == "reverse":  # the reverse-mode function as jitted before the store took it
        import jax

        old = jax.jit(jax.value_and_grad(objective.batch_cost, has_aux=True), static_argnames=objective._STATIC)
        pairs.append((plain[0], old(*args, **static)))
    for a, b in pairs:
        for x, y in zip(jax_leaves(a), jax_leaves(b), strict=True):
            np.testing.assert_array_equal(x, y)


def jax_leaves(tree):
    import jax

    return [np.asarray(x) for x in jax.tree.leaves(tree)]
