"""The one loop over ``step`` with reducers: the metrics, the tuner's cost sums and the study's
suprema are reducers of the same rollout, on the batch-minor engine as per run.

- a reducer beside the metrics leaves the metrics bit for bit as they are;
- the batch-minor engine equals ``vmap`` of the per-run loop for every reducer (to rounding);
- ``hold`` stops a diverging run with finite state and accumulators, and changes nothing for
  healthy runs;
- the tuner's value and gradient on 2 host devices equal 1 device's (subprocess).

float64, tiny horizons.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import REPO_ROOT, rel_err

from auvjax.core import METRICS, MetricsReducer, rollout
from auvjax.disturbance import run_key
from auvjax.engine import run_batch
from auvjax.params import batch_params, params_from_scenario
from auvjax.simulation import make_config
from auvjax.study.supremum import Suprema
from auvjax.tune.cost import CostSpec
from auvjax.tune.diffrollout import CostSums

DURATION = 0.1


#: The batches of the tests below (k1 per run; run i of a batch has seed i), simulated as one
#: batch of every run (explicit keys), each test reading its own runs: one program per engine
#: setting instead of one per batch size.
BATCHES = {
    "extra": [3.0, 5.0, 5e3, 7.0],
    "vmap": [3.0, 5.0, 7.0, 2.0, 4.0, 6.0, 8.0, 9.0, 5.5],
    "hold": [3.0, 5e3, 7.0],
    "checkpoint": [3.0, 6.0],
}
_SLICES, _at = {}, 0
for _name, _k1 in BATCHES.items():
    _SLICES[_name] = slice(_at, _at + len(_k1))
    _at += len(_k1)


def _batch(paper):
    cfg = make_config(paper, duration=DURATION)
    k1 = np.concatenate([np.asarray(v) for v in BATCHES.values()])
    params, in_axes, size = batch_params(params_from_scenario(paper, jnp.float64), {"k1": k1})
    seeds = jnp.asarray(np.concatenate([np.arange(len(v)) for v in BATCHES.values()]), jnp.uint32)
    keys = jax.vmap(run_key)(seeds, jnp.zeros(size, jnp.uint32))
    return cfg, params, in_axes, keys


REDUCERS = (MetricsReducer(), Suprema(), CostSums(CostSpec(tail_window=0.05)))


class _Runs:
    """The engine's outputs on the batch of every run, each computed once on first use."""

    def __init__(self, paper) -> None:
        self.cfg, self.params, self.in_axes, self.keys = _batch(paper)
        self._done: dict = {}

    def get(self, what: str, name: str) -> dict:
        if what not in self._done:
            cfg, params, in_axes, keys = self.cfg, self.params, self.in_axes, self.keys
            if what == "plain":
                out, _ = run_batch(cfg, params, in_axes, keys)
            elif what.startswith("ref"):
                hold = what == "ref-hold"
                one = lambda p, k: rollout(cfg, p, k, REDUCERS, hold=hold)[0]
                out = jax.jit(jax.vmap(one, in_axes=(in_axes, 0)))(params, keys)
            else:
                kw = {"reducers": REDUCERS, "hold": what != "reducers"}
                if what == "checkpoint":
                    kw["checkpoint"] = 17
                out, _ = run_batch(cfg, params, in_axes, keys, **kw)
            self._done[what] = {k: np.asarray(v) for k, v in out.items()}
        return {k: v[_SLICES[name]] for k, v in self._done[what].items()}


@pytest.fixture(scope="module")
def runs() -> _Runs:
    import auvjax

    return _Runs(auvjax.paper_scenario())


def test_extra_reducers_leave_the_metrics_unchanged(runs) -> None:
    plain, both = runs.get("plain", "extra"), runs.get("reducers", "extra")
    for name, value in plain.items():
        np.testing.assert_array_equal(np.asarray(both[name]), np.asarray(value), err_msg=name)
    assert {"filter_err_sup", "w_norm_tail_sup", "cost_tail_sq", "cost_energy"} <= set(both)


@pytest.mark.parametrize("hold", [False, True])
def test_batch_minor_engine_equals_vmap_of_the_per_run_loop(runs, hold) -> None:
    ours = runs.get("hold" if hold else "reducers", "vmap")
    ref = runs.get("ref-hold" if hold else "ref", "vmap")
    assert set(ours) == set(ref)
    for name, value in ref.items():
        a, b = np.asarray(ours[name]), np.asarray(value)
        np.testing.assert_array_equal(
            np.isnan(a) if a.dtype.kind == "f" else a, np.isnan(b) if b.dtype.kind == "f" else b
        )
        if a.dtype.kind == "f" and np.isfinite(b).any():
            assert rel_err(a[np.isfinite(b)], b[np.isfinite(b)]) < 1e-12, name


def test_hold_stops_a_diverging_run_and_leaves_the_others(runs) -> None:
    plain, held = runs.get("reducers", "hold"), runs.get("hold", "hold")
    assert list(np.asarray(held["diverged"])) == [False, True, False]
    for name, value in plain.items():
        a, b = np.asarray(held[name]), np.asarray(value)
        np.testing.assert_array_equal(a[[0, 2]], b[[0, 2]], err_msg=name)  # healthy runs: bit for bit
    for name in ("cost_tail_sq", "cost_energy", "cost_transient", "filter_err_sup"):
        assert np.all(np.isfinite(np.asarray(held[name])[1])), name  # held at the last good values
    assert np.isnan(np.asarray(held["e_tail_max"])[1])


def test_checkpoint_changes_nothing_forward(runs) -> None:
    plain, nested = runs.get("hold", "checkpoint"), runs.get("checkpoint", "checkpoint")
    for name, value in plain.items():
        np.testing.assert_array_equal(np.asarray(nested[name]), np.asarray(value), err_msg=name)


def test_checkpoint_with_records_is_refused(paper) -> None:
    cfg = dataclasses.replace(make_config(paper, duration=DURATION), save_every=10)
    params = params_from_scenario(paper, jnp.float64)
    with pytest.raises(ValueError, match="checkpoint and save_every"):
        rollout(cfg, params, run_key(0, 0), METRICS, checkpoint=10)


def _tune_value_and_grad() -> dict[str, np.ndarray]:
    """The tuner's value, ok flags and gradient (float64, 4 seeds, one diverging) on this
    process's devices."""
    import auvjax
    from auvjax.tune.cost import coefficients
    from auvjax.tune.gains import initial_theta
    from auvjax.tune.objective import value_and_grad
    from auvjax.tune.problem import seed_keys

    data = auvjax.paper_scenario()
    cfg = make_config(data, duration=0.1)
    params = params_from_scenario(data, jnp.float64)
    theta = {k: jnp.asarray(v) for k, v in initial_theta(params, ("k1", "Gamma", "kappa"), "fleet").items()}
    keys = seed_keys(np.arange(4))
    adjacency = jnp.broadcast_to(params.adjacency, (4,) + params.adjacency.shape)
    coef = coefficients((1.0, 0.3, 0.2), (8.7, 9.6e10, 7.2))
    (value, aux), grad = value_and_grad(
        theta,
        params,
        keys,
        adjacency,
        {"k2": jnp.array([1.0, 1.0, 1e4, 1.0])},
        coef,
        cfg=cfg,
        spec=CostSpec(tail_window=0.05),
        chunk=10,
    )
    return {"value": np.asarray(value), "ok": np.asarray(aux["ok"])} | {
        f"g_{k}": np.asarray(v) for k, v in grad.items()
    }


#: The same on 2 host devices, in a new process (the device count is set before JAX starts).
_TUNE_SCRIPT = """
import sys
from auvjax.sharding import use_host_devices
use_host_devices(2)
import jax, numpy as np
sys.path.insert(0, "tests")
import test_reducers
assert jax.config.jax_enable_x64
assert len(jax.local_devices()) == 2
np.savez(sys.argv[1], **test_reducers._tune_value_and_grad())
"""


def test_tuning_gradient_on_two_devices_equals_one(tmp_path) -> None:
    path = tmp_path / "grad2.npz"
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    r = subprocess.run(
        [sys.executable, "-c", _TUNE_SCRIPT, str(path)],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )  # fmt: skip (one call)
    assert r.returncode == 0, r.stderr[-3000:]
    two = np.load(path)
    assert len(jax.local_devices()) == 1  # this process: one host device (tests/conftest.py)
    one = _tune_value_and_grad()
    assert set(two.files) == set(one)
    np.testing.assert_array_equal(one["ok"], [True, True, False, True])
    for name in one:
        assert rel_err(two[name], one[name]) <= 1e-13, name
    assert np.all(np.isfinite(one["g_k1"])) and float(np.abs(one["g_k1"]).max()) > 0
