"""Size guards of sweeps: plans of 1e9 runs are index arithmetic (never n_runs-sized arrays)
and equal to the plans that were materialised before, and sizes that cannot work (huge axes,
td_steps ring buffers, seeds beyond uint32, horizons beyond int32, results beyond memory)
are refused in one line before anything is allocated.

Nothing here runs a simulation but one tiny sweep that calibrates the results estimate.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
import tracemalloc
import warnings

import numpy as np
import pytest
from conftest import REPO_ROOT

from auvjax.cli import main
from auvjax.disturbance import run_key
from auvjax.sweep import SweepError, load_sweep, make_plan, open_records, open_results, run_sweep, sweep_from_dict
from auvjax.sweep.plan import (
    RUNS_PER_DEVICE,
    Chunk,
    Group,
    _balanced,
    bytes_per_run,
    check_results_size,
    chunk_inputs,
    plan_from_record,
    records_bytes,
    results_bytes,
)

#: 1e9 runs: 2 controllers x k1 x td_steps (in the middle) x seeds, records of every 1000th run.
BILLION = """
name = "billion"
duration = 100.0
seed = 11
[[controllers]]
law = "pndsc"
[[controllers]]
law = "ndsc"
[save]
every = 1000
runs = 1000
[axes]
k1 = { linspace = [1.0, 10.0, 500] }
td_steps = [2, 1]
seed = { count = 500000 }
"""


def _write(tmp_path, text: str, name: str = "s.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# --- the plan as it was materialised before (reference) -------------------------------------------


def _old_group_runs(sweep) -> list[tuple[int, int, int, np.ndarray]]:
    runs = np.arange(sweep.n_runs)
    multi = np.unravel_index(runs, sweep.shape)
    ctrl = multi[0]
    td = np.full(sweep.n_runs, int(sweep.scenario["gains"]["td_steps"]))
    for axis, idx in zip(sweep.axes, multi[1:]):
        if "td_steps" in axis.fields:
            td = np.asarray(axis.fields["td_steps"])[idx]
    save = np.zeros(sweep.n_runs, int)
    if sweep.save_every:
        save[runs % sweep.save_stride == 0] = sweep.save_every
    out = []
    for c in range(len(sweep.controllers)):
        for t in np.unique(td[ctrl == c]):
            for s in np.unique(save[(ctrl == c) & (td == t)]):
                sel = (ctrl == c) & (td == t) & (save == s)
                out.append((c, int(t), int(s), runs[sel]))
    return out


def _old_plan(sweep, chunk_size=None, max_memory=2 * 1024**3):
    """``(record, [(index, group, runs), ...])`` of the former materialised ``make_plan``."""
    groups, chunks = [], []
    for g, (c, td, save, runs) in enumerate(_old_group_runs(sweep)):
        controller = sweep.controllers[c]
        if chunk_size is not None:
            size = min(chunk_size, len(runs))
        else:
            fit = max(1, max_memory // bytes_per_run(sweep, controller, td, save))
            size = _balanced(len(runs), min(fit, RUNS_PER_DEVICE["cpu"]))
        label = f"{controller.label} td_steps={td}" + (f", saving every {save} steps" if save else "")
        n_chunks = math.ceil(len(runs) / size)
        groups.append(
            {
                "label": label,
                "controller": controller.label,
                "td_capacity": td,
                "save_every": save,
                "n_runs": len(runs),
                "chunk_size": size,
                "n_chunks": n_chunks,
            }
        )
        for start in range(0, len(runs), size):
            chunks.append((len(chunks), g, runs[start : start + size]))
    return {"groups": groups, "n_chunks": len(chunks)}, chunks, _old_group_runs(sweep)


EQUIVALENT = {
    "td_middle_save": """
duration = 0.1
seed = 7
[[controllers]]
law = "pndsc"
[[controllers]]
law = "ndsc"
[save]
every = 10
runs = 5
[axes]
k1 = { linspace = [1.0, 5.0, 3] }
td_steps = [2, 1, 2, 5]
seed = { count = 7 }
""",
    "td_first_save_3": """
duration = 0.1
[save]
every = 5
runs = 3
[axes]
td_steps = [3, 1]
kappa = [0.0, 0.1, 0.5]
seed = { count = 4 }
""",
    "td_last_save_4": """
duration = 0.1
law = ["pndsc", "ndsc"]
[save]
every = 5
runs = 4
[axes]
seed = { count = 5 }
k1 = [2.0, 3.0, 4.0]
td_steps = [1, 4, 4]
""",
    "save_all": """
duration = 0.1
[save]
every = 5
[axes]
td_steps = [1, 2]
k1 = [2.0, 3.0, 4.0]
""",
    "save_only_run_0": """
duration = 0.1
law = ["pndsc", "ndsc"]
[save]
every = 5
runs = 1000
[axes]
td_steps = [1, 2]
k1 = [2.0, 3.0, 4.0]
""",
    "set_td": """
duration = 0.1
[set]
gains.td_steps = 3
[axes]
k1 = [2.0, 3.0]
seed = { count = 3 }
""",
}
SHIPPED = ("paper_gains", "laws", "monte_carlo", "topologies")


def _sweeps(tmp_path):
    out = [(name, load_sweep(_write(tmp_path, text, f"{name}.toml"))) for name, text in EQUIVALENT.items()]
    return out + [(name, load_sweep(REPO_ROOT / "sweeps" / "sweep" / f"{name}.toml")) for name in SHIPPED]


@pytest.mark.parametrize("chunk_size", [None, 1, 3, 100])
def test_lazy_plan_equals_the_materialised_plan(tmp_path, chunk_size) -> None:
    for name, sweep in _sweeps(tmp_path):
        record, chunks, groups = _old_plan(sweep, chunk_size)
        for plan in (make_plan(sweep, chunk_size=chunk_size), plan_from_record(sweep, record)):
            assert plan.record() == record, name
            assert len(plan.chunks) == len(chunks), name
            for new, (index, group, runs) in zip(plan.chunks, chunks):
                assert (new.index, new.group, new.size) == (index, group, len(runs)), name
                np.testing.assert_array_equal(new.runs, runs, err_msg=name)
            for g, (c, td, save, runs) in zip(plan.groups, groups):
                assert (g.controller, g.td_capacity, g.save_every) == (sweep.controllers[c], td, save), name
                np.testing.assert_array_equal(np.asarray(g.runs), runs, err_msg=name)


def test_runs_and_chunks_behave_like_arrays(tmp_path) -> None:
    sweep = load_sweep(_write(tmp_path, EQUIVALENT["td_middle_save"]))
    plan = make_plan(sweep, chunk_size=4)
    _, _, groups = _old_plan(sweep, 4)
    for g, (_, _, _, old) in zip(plan.groups, groups):
        runs = g.runs
        assert len(runs) == g.n_runs == len(old) and runs.shape == (len(old),)
        np.testing.assert_array_equal(runs[1:-1], old[1:-1])
        np.testing.assert_array_equal(runs[::3], old[::3])
        assert runs[0] == old[0] and runs[-1] == old[-1] and isinstance(runs[0], int)
        np.testing.assert_array_equal(runs[np.array([0, -1])], old[[0, -1]])
        np.testing.assert_array_equal(runs % 5 == 0, old % 5 == 0)
        assert list(runs) == old.tolist()
        with pytest.raises(IndexError):
            runs[len(old)]
    chunks = list(plan.chunks)
    assert [c.name for c in plan.chunks[2:5]] == [c.name for c in chunks[2:5]]
    assert plan.chunks[-1] == chunks[-1] and plan.chunks[-1] in set(chunks)
    assert isinstance(plan.chunks[0], Chunk) and isinstance(plan.groups[0], Group)


def test_billion_run_plan_is_index_arithmetic(tmp_path) -> None:
    sweep = load_sweep(_write(tmp_path, BILLION))
    assert sweep.n_runs == 10**9
    tracemalloc.start()
    t0 = time.perf_counter()
    plan = make_plan(sweep)
    record = plan.record()
    elapsed = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert elapsed < 20 and peak < 200 * 2**20, (elapsed, peak)  # the saved runs' positions: 1e6 x 8 B
    assert sum(g["n_runs"] for g in record["groups"]) == 10**9 and len(plan.groups) == 8
    assert sum(g.save_every > 0 for g in plan.groups) == 4
    assert sum(g.n_runs for g in plan.groups if g.save_every) == 10**6
    # any chunk, anywhere, is its group's runs: same controller and td_steps, saved iff r % 1000 == 0
    for k in (0, 1, len(plan.chunks) // 3, len(plan.chunks) // 2 + 7, len(plan.chunks) - 1):
        chunk = plan.chunks[k]
        group = plan.groups[chunk.group]
        runs = chunk.runs
        assert len(runs) == chunk.size and np.all(np.diff(runs) > 0)
        multi = np.unravel_index(runs, sweep.shape)
        assert np.all(multi[0] == sweep.controllers.index(group.controller))
        assert np.all(sweep.axis("td_steps").labels[multi[2]] == group.td_capacity)
        assert np.all((runs % 1000 == 0) == (group.save_every > 0))
    # chunk boundaries tile each group: the last run of a chunk precedes the first of the next
    for k in (10, len(plan.chunks) // 2):
        a, b = plan.chunks[k], plan.chunks[k + 1]
        if a.group == b.group:
            assert a.stop == b.start and a.runs[-1] < b.runs[0]
    # the last run of the sweep runs with its own key
    last = plan.chunks[len(plan.chunks) - 1]
    group = plan.groups[last.group]
    _, keys, _ = chunk_inputs(sweep, group, last.runs)
    np.testing.assert_array_equal(np.asarray(keys)[last.size - 1], np.asarray(run_key(11, int(last.runs[-1]))))
    assert plan_from_record(sweep, record).record() == record


def test_dry_run_of_a_billion_runs_answers_in_seconds(tmp_path, capsys) -> None:
    path = _write(tmp_path, BILLION)
    t0 = time.perf_counter()
    rc = main(["sweep", str(path), "--dry-run", "--compile-cache", "off"])
    elapsed = time.perf_counter() - t0
    text = capsys.readouterr().out
    assert rc == 0 and elapsed < 20, elapsed
    assert "1000000000 runs = controller 2 x k1 500 x td_steps 2 x seed 500000" in text
    assert "8 group(s)" in text and "MiB per chunk" in text and "time: ~" in text
    assert "results: ~" in text and "records ~" in text


def test_dry_run_of_a_billion_runs_in_a_subprocess(tmp_path) -> None:
    path = _write(tmp_path, BILLION.replace("[save]\nevery = 1000\nruns = 1000\n", ""))
    cmd = [sys.executable, "-m", "auvjax.cli", "sweep", str(path), "--dry-run", "--compile-cache", "off"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=120, check=False)
    elapsed = time.perf_counter() - t0
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert "1000000000 runs" in proc.stdout and "4 group(s)" in proc.stdout
    assert elapsed < 30, elapsed


REFUSED = [
    (
        "[axes]\nk1 = { linspace = [1.0, 2.0, 10000000000] }\n",
        "axes.k1 (line 2): linspace count 10000000000 is too large",
    ),
    ("[axes]\nGamma = { logspace = [1, 2, 1e10] }\n", "logspace count 10000000000 is too large"),
    (
        "[axes]\nseed = { count = 100000000000 }\n",
        "seed count 100000000000 is too large: an entry takes 8 B, so an axis holds at most",
    ),
    ("[axes]\ntopology = { random = { count = 10000000, p = 0.5 } }\n", "random count 10000000 is too large"),
    ("[axes]\nmodel_scale = { random = { count = 100000000, spread = 0.1 } }\n", "random count 100000000 is too large"),
    ("[axes]\nGamma = { logspace = [2, 400, 5] }\n", "logspace [2, 400, 5] reaches 1e400, beyond float64"),
    ("[axes]\nk1 = { linspace = [-1e308, 1e308, 5] }\n", "values must be finite"),
    ("[axes]\nk1 = { linspace = [1.0, 2.0, inf] }\n", "linspace must be [start, stop, count]"),
    ("[axes]\nk1 = { linspace = [true, 2.0, 3] }\n", "linspace must be [start, stop, count]"),
    ("[axes]\nGamma = [1e39]\n", "axes.Gamma (line 2): Gamma: 1e+39 overflows float32"),
    ("seed = 4294967296\n[axes]\nk1 = [1.0]\n", "seed (line 1): seed must lie in 0..4294967295"),
    ("[axes]\nseed = [1, 4294967296]\n", "seed entries must be <= 4294967295"),
    (
        "[axes]\nk1 = { linspace = [1.0, 2.0, 100000] }\nkappa = { linspace = [0.0, 0.5, 1000] }\nseed = { count = 100 }\n",
        "sweep has 1e+10 runs (controller 1 x k1 100000 x kappa 1000 x seed 100): run r's disturbance key is",
    ),
    (
        "duration = 3e6\ndt = 0.001\n[axes]\nk1 = [1.0]\n",
        "duration (line 1): duration 3e+06 s at dt 0.001 s is 3e+09 steps",
    ),
    ("duration = 2147483648.0\ndt = 1.0\n[axes]\nk1 = [1.0]\n", "more than the 2147483647 a run can take"),
    ("duration = 1e300\ndt = 1e-300\n[axes]\nk1 = [1.0]\n", "int32"),
    ("[set]\ntime.dt = 1e-9\n[axes]\nk1 = [1.0]\n", "2147483647"),  # the scenario's own check, or the sweep's
    (
        '[axes]\nxi_gain = { values = [1.0, 2.0], relative = "yes" }\n',
        "relative must be true or false (a TOML boolean; got 'yes')",
    ),
    ("[axes]\nxi_gain = { values = [1.0, 2.0], relative = 1 }\n", "relative must be true or false"),
    ("[axes]\ntd_steps = [1, 1e10]\n", "td_steps entries must be <= 2147483647"),
    ("[set]\ngains.td_steps = 4294967296\n[axes]\nk1 = [1.0]\n", "gains.td_steps = 4294967296"),
    ("[save]\nevery = true\n[axes]\nk1 = [1.0]\n", "save.every must be an integer"),
    (
        "[save]\nevery = 10\nruns = 2\n[axes]\nk1 = { linspace = [1.0, 2.0, 10000] }\nseed = { count = 10000 }\n",
        "save (line 1): [save] runs = 2 saves records of 50000000 of the 100000000 runs; at most 16777216",
    ),
    ("[axes]\ntopology = { random = { count = 2, p = 0.5, seed = 1.5 } }\n", "seed (integer >= 0)"),
]


@pytest.mark.parametrize(("text", "expected"), REFUSED)
def test_sizes_are_refused_in_one_line(tmp_path, capsys, text: str, expected: str) -> None:
    path = _write(tmp_path, text)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rc = main(["sweep", str(path), "--dry-run", "--compile-cache", "off"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and expected in err and len(err.splitlines()) == 1, err
    assert err.startswith(f"auvjax sweep: error: {path}: "), err
    assert not caught, [str(w.message) for w in caught]


def test_logspace_overflow_prints_no_warning(tmp_path) -> None:
    path = _write(tmp_path, "[axes]\nGamma = { logspace = [0, 400, 5] }\n")
    cmd = [sys.executable, "-W", "default", "-m", "auvjax.cli", "sweep", str(path), "--dry-run"]
    proc = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2 and proc.stdout == ""
    assert len(proc.stderr.splitlines()) == 1 and "beyond float64" in proc.stderr, proc.stderr


@pytest.mark.parametrize(
    ("text", "extra", "expected"),
    [
        (
            "[axes]\ntd_steps = [1, 100000000]\n",
            [],
            (
                "one run of pndsc/state td_steps=100000000 needs ~",
                "of it the ring buffer of td_steps = 100000000 past",
                "more than the memory budget 2 GiB (--max-memory): lower td_steps or raise --max-memory",
            ),
        ),
        ("[axes]\ntd_steps = [1000000000]\n", ["--max-memory", "1000T"], ("more than this machine's",)),
        (
            "[axes]\ntd_steps = [1000]\nseed = { count = 1000000 }\n",
            ["--max-memory", "1000T", "--chunk-size", "1000000"],
            ("a chunk of 1000000 runs of pndsc/state td_steps=1000 needs ~", "lower --chunk-size or --max-memory"),
        ),
    ],
)
def test_run_memory_is_refused_before_allocating(tmp_path, capsys, text, extra, expected) -> None:
    path = _write(tmp_path, text)
    rc = main(["sweep", str(path), "--dry-run", "--compile-cache", "off", *extra])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and all(e in err for e in expected) and len(err.splitlines()) == 1, err
    with pytest.raises(SweepError, match="one run of|a chunk of"):
        make_plan(load_sweep(path), max_memory=2**50 if extra else 2**31, chunk_size=10**6 if extra else None)


def test_set_td_steps_is_refused(tmp_path, capsys) -> None:
    """``[set] gains.td_steps``: refused by the scenario's check or, failing that, by the plan's."""
    path = _write(tmp_path, "[set]\ngains.td_steps = 100000000\n[axes]\nk1 = [1.0]\n")
    rc = main(["sweep", str(path), "--dry-run", "--compile-cache", "off"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "td_steps = 100000000" in err and len(err.splitlines()) == 1, err


def test_largest_accepted_sizes_work(tmp_path) -> None:
    """The limits are inclusive: seed 2**32-1 keys as run_key does, 2**31-1 steps load."""
    sweep = sweep_from_dict({"seed": 2**32 - 1, "axes": {"seed": [0, 2**32 - 1]}, "common_disturbance": True})
    plan = make_plan(sweep)
    _, keys, _ = chunk_inputs(sweep, plan.groups[0], plan.groups[0].runs)
    np.testing.assert_array_equal(np.asarray(keys)[1], np.asarray(run_key(2**32 - 1, 2**32 - 1)))
    assert sweep_from_dict({"duration": 2.0**31 - 1, "dt": 1.0, "axes": {"k1": [1.0]}}).n_steps == 2**31 - 1
    # 2**32 runs fit uint32 run indices
    big = {"axes": {"k1": {"linspace": [1.0, 2.0, 2**16]}, "seed": {"count": 2**16}}}
    assert sweep_from_dict(big).n_runs == 2**32
    with pytest.raises(SweepError, match="at most 4294967296 runs"):
        sweep_from_dict(dict(big, law=["pndsc", "ndsc"]))
    # common_disturbance keys runs by the seed axis: more runs are allowed (then the merge is the limit)
    huge = sweep_from_dict(dict(big, law=["pndsc", "ndsc"], common_disturbance=True))
    with pytest.raises(
        SweepError, match=r"sweep has 8\.59e\+09 runs \(controller 2 x k1 65536 x seed 65536\): the merged"
    ):
        check_results_size(huge, memory=2**30)


def test_results_estimate(tmp_path) -> None:
    data = {
        "duration": 0.02,
        "x64": True,
        "save": {"every": 5},
        "feedback": "output",  # one group: one compile
        "axes": {"k1": [3.0, 6.0], "topology": {"values": ["base"], "random": {"count": 1, "seed": 4, "p": 0.4}}},
    }
    sweep = sweep_from_dict(data)
    run_sweep(sweep, tmp_path / "out")
    results, records = open_results(tmp_path / "out"), open_records(tmp_path / "out")
    assert 0.8 < (results_bytes(sweep) - records_bytes(sweep)) / results.nbytes < 1.25
    assert 0.8 < records_bytes(sweep) / records.nbytes < 1.25
    assert check_results_size(sweep) == results_bytes(sweep)
