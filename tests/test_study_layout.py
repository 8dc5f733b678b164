"""A study's parts share one compile per controller (one layout), with every result unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from auvjax.engine import run_batch
from auvjax.study import load_study
from auvjax.study.runner import MIN_SHARED_CALL, run_study, shared_layout
from auvjax.sweep import open_results, run_sweep

STUDY = f"""
name = "layout"
duration = 0.04
seeds = {MIN_SHARED_CALL}
x64 = false   # as the shipped studies
[set]
time.tail_window = 0.02
[axes]
k1 = [4.0, 8.0]
Gamma = [3000.0, 10000.0, 30000.0]
td_steps = [1, 2]
topology = ["base", "chain"]
[topologies]
chain = "F1<-L6; F2<-F1; F3<-F2; F4<-F3; F5<-F4"
[bound]
sup_seeds = 1
[compare]
controllers = [{{ law = "pndsc", feedback = "state" }}, {{ law = "ndsc", feedback = "state" }}]
[stats]
n_boot = 200
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    path = tmp_path_factory.mktemp("layout") / "layout.toml"
    path.write_text(STUDY)
    return load_study(path)


def test_layout_is_shared(study) -> None:
    laid, calls = shared_layout({part: study.sweep(part) for part in study.sweeps})
    fields = {"k1", "Gamma", "td_steps", "adjacency"}
    assert all(set(sw.batch_fields) == fields and sw.buffer_capacity == 2 for sw in laid.values())
    assert set(calls.values()) == {MIN_SHARED_CALL}  # the gcd of 64, 96, 64, 64 and 32 runs per controller
    assert all(laid[p].identity == study.sweep(p).identity for p in laid)  # the layout is not the runs


def test_parts_share_one_compile_and_match_parts_run_alone(study, tmp_path) -> None:
    """Four parts of one law (and the compare part's PNDSC runs) compile once; NDSC once more;
    each part's stored results equal the same sweep run alone, with its own layout, bit for bit."""
    before = run_batch._cache_size()
    run_study(study, tmp_path / "study", report=False)
    # PNDSC's gain parts and comparison, NDSC's comparison, the suprema pass: three compiles
    assert run_batch._cache_size() - before == 3
    for part in study.sweeps:
        run_sweep(study.sweep(part), tmp_path / "alone" / part)
        alone = open_results(tmp_path / "alone" / part)
        shared = open_results(tmp_path / "study" / "store" / part)
        assert set(alone.data_vars) == set(shared.data_vars)
        for name in alone.data_vars:
            np.testing.assert_array_equal(shared[name].values, alone[name].values, err_msg=f"{part}: {name}")
