"""Several host devices: saved records equal one device's; a device count beyond reason is refused.

The host device count must be set before JAX starts, so the two-device runs are
subprocesses (float64, tiny horizons); they are compared bit for bit with this process's
one-device runs. The subprocesses share a persistent compile cache.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO_ROOT, env_without_session_cache

import auvjax
from auvjax.sharding import MAX_DEVICES_PER_CORE, usable_cores, use_host_devices
from auvjax.sweep import load_sweep, open_records, open_results, run_sweep

DURATION = 0.05
SAVE_EVERY = 10

#: The batches simulated on 2 devices: 4 runs (2 per device), 2 runs (1 per device), and
#: 4 runs with batched leader offsets (the ``leaders`` record then varies over the batch).
CASES = {
    "four": {"k1": [[3.0] * 3, [4.0] * 3, [5.0] * 3, [6.0] * 3]},
    "two": {"k1": [[3.0] * 3, [6.0] * 3]},
    "offsets": {"leader_offsets": None},
}


def _offsets() -> np.ndarray:
    base = np.asarray(auvjax.params_from_scenario(auvjax.paper_scenario()).leader_offsets, float)
    return np.stack([base + d for d in (0.0, 0.5, -0.5, 1.0)])


def _simulate(name: str) -> auvjax.Result:
    batch = {k: (_offsets() if v is None else np.asarray(v)) for k, v in CASES[name].items()}
    size = len(next(iter(batch.values())))
    return auvjax.simulate_batch(
        "paper", batch, seeds=np.arange(size), duration=DURATION, save_every=SAVE_EVERY, x64=True
    )


#: Every 2-device case of this file in one new process (the device count is set before JAX
#: starts): the batches of :data:`CASES` (keys ``NAME/m/...``, ``NAME/r/...``) and the graph per
#: run of :func:`_simulate_graphs` (keys ``graphs/...``). argv: the output file, and "batched" to
#: put the batched solve back for the graphs (to see that test fail without the fix).
_SCRIPT = """
import sys
from auvjax.sharding import use_host_devices
use_host_devices(2)
import jax, jax.numpy as jnp, numpy as np
import auvjax.graph
sys.path.insert(0, "tests")
import test_devices
assert len(jax.local_devices()) == 2, jax.local_devices()
out = {}
for name in test_devices.CASES:
    res = test_devices._simulate(name)
    out.update({f"{name}/m/{k}": v for k, v in res.metrics.items()})
    out.update({f"{name}/r/{k}": v for k, v in res.records.items()})
if sys.argv[2:] == ["batched"]:
    auvjax.graph._solve_each = jnp.linalg.solve
res = test_devices._simulate_graphs()
out.update({f"graphs/{k}": np.asarray(v) for k, v in res.metrics.items()})
np.savez(sys.argv[1], **out)
"""


@pytest.fixture(scope="module")
def two_devices(tmp_path_factory) -> dict[str, np.ndarray]:
    """The outputs of :data:`_SCRIPT` (one subprocess for the file's 2-device runs)."""
    path = tmp_path_factory.mktemp("two") / "two.npz"
    # it finishes in well under a minute; the graphs' batched solve never did
    proc = _run_script(_SCRIPT, str(path), timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return dict(np.load(path))


def _cli(*args: str, cache, timeout: float = 240) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "auvjax.cli", *args, "--no-progress", "--compile-cache", str(cache)]
    return subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=timeout, check=False)


def test_two_host_devices_save_records_equal_to_one(two_devices) -> None:
    two = two_devices
    for name in CASES:
        one = _simulate(name)
        for kind, values in (("m", one.metrics), ("r", one.records)):
            for key, value in values.items():
                got = two[f"{name}/{kind}/{key}"]
                assert got.shape == value.shape and got.dtype == value.dtype, (name, key)
                np.testing.assert_array_equal(got, value, err_msg=f"{name} {key}")
    assert not np.array_equal(one.records["leaders"][0], one.records["leaders"][1])  # offsets vary


SAVE_SWEEP = """
name = "saved"
duration = 0.05
seed = 5
x64 = true
[save]
every = 10
[axes]
k1 = [3.0, 4.0, 5.0, 6.0]
"""


def test_sweep_with_records_on_two_devices(tmp_path) -> None:
    spec = tmp_path / "saved.toml"
    spec.write_text(SAVE_SWEEP)
    out = tmp_path / "dev2"
    proc = _cli("sweep", str(spec), "--out", str(out), "--devices", "2", cache=tmp_path / "cache")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "over 2 device(s)" in proc.stdout
    run_sweep(load_sweep(spec), tmp_path / "ref")
    for opened in (open_results, open_records):
        got, ref = opened(out), opened(tmp_path / "ref")
        assert set(got.data_vars) == set(ref.data_vars)
        for name in ref.data_vars:
            np.testing.assert_array_equal(got[name].values, ref[name].values, err_msg=name)


@pytest.mark.parametrize("n", [0, -1, MAX_DEVICES_PER_CORE * usable_cores() + 1, 100000])
def test_use_host_devices_refuses_unreasonable_counts(monkeypatch, n: int) -> None:
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    with pytest.raises(ValueError, match=rf"^{n} host devices requested: use 1 to \d+ .*is the fastest$"):
        use_host_devices(n)
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_enable_fast_math=false"  # left as it was


def test_use_host_devices_sets_the_flag(monkeypatch) -> None:
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=3 --xla_cpu_enable_fast_math=false")
    use_host_devices(2)
    assert os.environ["XLA_FLAGS"] == "--xla_cpu_enable_fast_math=false --xla_force_host_platform_device_count=2"


def test_every_command_runs_with_the_persistent_compile_cache(tmp_path) -> None:
    """--compile-cache serves simulate (and every command that runs JAX), not sweeps alone:
    the first run writes compiled programs there, a second run with the same shapes adds none."""

    cache = tmp_path / "cache"
    env = env_without_session_cache(AUVJAX_COMPILE_CACHE="off")
    cmd = [sys.executable, "-m", "auvjax.cli", "simulate", "--duration", "0.05", "--compile-cache", str(cache)]
    for i in range(2):
        proc = subprocess.run(
            [*cmd, "--out", str(tmp_path / f"r{i}.json")],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=240,
            check=False,
            env=env,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        entries = sorted(p.name for p in cache.iterdir())
        if i == 0:
            first = entries
            assert any(name.startswith("jit__run_batch") for name in first), first
    assert entries == first
    from auvjax.cli import build_parser

    for command in (["simulate"], ["figures"], ["tune", "x.toml"], ["sweep", "x.toml"], ["study", "comm", "x.toml"]):
        args = build_parser().parse_args(
            [*command, "--compile-cache", "off"] + (["--out", "o"] * (command[0] != "simulate"))
        )
        assert args.compile_cache == "off", command


def _run_script(script: str, *args: str, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", script, *args],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def _simulate_graphs() -> auvjax.Result:
    """The graphs case of :data:`_SCRIPT`: 64 runs, four 40-follower graphs, a delayed channel."""
    from auvjax.fleet import fleet_scenario

    fleets = [fleet_scenario(40, seed=s) for s in range(4)]
    adjacency = np.stack([np.asarray(fleets[i % 4]["adjacency"], float) for i in range(64)])
    scenario = dict(fleets[0], comm={"delay_steps": 5, "max_delay_steps": 8})
    return auvjax.simulate_batch(scenario, {"adjacency": adjacency}, seeds=np.arange(64), duration=0.01)


def test_a_graph_per_run_on_two_devices_finishes_as_on_one_device(two_devices) -> None:
    """64 runs, a graph per run for 40 followers (four generated k-NN graphs), a delayed channel,
    on 2 host devices (:data:`_SCRIPT`): with the graphs' solves batched (LAPACK on a batch of
    systems inside the program split over the devices) this call never returned, every thread idle."""
    one = _simulate_graphs()
    assert np.all(np.isfinite(one.metrics["e_tail_max"]))
    assert {f"graphs/{k}" for k in one.metrics} <= set(two_devices)
    for key, value in one.metrics.items():  # float32: a few tail sums differ in the last bit
        np.testing.assert_allclose(two_devices[f"graphs/{key}"], np.asarray(value), rtol=1e-6, atol=0, err_msg=key)


def test_graph_solves_are_one_system_at_a_time_under_vmap() -> None:
    """The batched program holds LAPACK solves of single systems (in a loop), never of a batch,
    and H equals the unbatched solve's bit for bit."""
    import re

    import jax
    import jax.numpy as jnp

    from auvjax.fleet import fleet_scenario
    from auvjax.graph import make_graph

    adjacency = jnp.stack([jnp.asarray(fleet_scenario(12, seed=s)["adjacency"], float) for s in range(3)])
    batched = jax.jit(jax.vmap(lambda a: make_graph(a, 12).hull_weights))
    text = batched.lower(adjacency).compile().as_text()
    calls = [line for line in text.splitlines() if re.search(r'custom_call_target="lapack_\w*getrf', line)]
    assert calls, "no LAPACK LU factorisation found: the check below would pass vacuously"
    for line in calls:  # the factorised operand: one N x N matrix, not (B, N, N)
        shapes = re.findall(r"f(?:32|64)\[([\d,]*)\]", line.split("custom-call(")[1])
        assert all(len(s.split(",")) == 2 for s in shapes), line
    got = batched(adjacency)
    for i in range(3):
        np.testing.assert_array_equal(np.asarray(got[i]), np.asarray(make_graph(adjacency[i], 12).hull_weights))
