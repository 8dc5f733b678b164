"""The suprema reducer of Theorem 1 runs beside the metrics, reproduces the runs and measures what it claims."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import auvjax
from auvjax.channel import Messages, StateMessage, neighbour_sums
from auvjax.core import init_state, step
from auvjax.disturbance import run_key
from auvjax.graph import make_graph
from auvjax.laws._common import surface_error, virtual_control
from auvjax.leaders import leader_states
from auvjax.study.supremum import SUP_NAMES, Suprema
from auvjax.vehicle import rotate

DURATION = 0.1


def _sups(paper, batch=None, **kw):
    result = auvjax.simulate_batch(paper, batch, x64=True, duration=DURATION, reducers=(Suprema(),), **kw)
    return {k: result.metrics[k] for k in SUP_NAMES}, result.metrics


def test_same_runs_as_simulate_batch(paper: dict) -> None:
    batch = {"k1": np.array([5.0, 8.0, 3.0])}
    seeds = np.array([0, 4, 9])
    sups, metrics = _sups(paper, batch, seeds=seeds)
    ref = auvjax.simulate_batch(paper, batch, seeds=seeds, x64=True, duration=DURATION)
    for k in ref.metrics:
        np.testing.assert_array_equal(metrics[k], ref.metrics[k])  # the same loop: the same runs, bit for bit
    assert sups["filter_err_sup"].shape == (3, 5)
    assert np.all(sups["w_norm_sup"] >= sups["w_norm_tail_sup"])
    assert np.all(sups["filter_err_sup"] > 0)


@pytest.mark.parametrize("law", ["pndsc", "ndsc"])
def test_filter_error_and_weight_norm_against_direct_computation(paper: dict, law: str) -> None:
    sups, _ = _sups(paper, seeds=np.array([3]), law=law)
    cfg = auvjax.make_config(paper, law=law, duration=DURATION)
    params = auvjax.params_from_scenario(paper, jnp.float64)
    graph = jax.jit(make_graph, static_argnums=1)(params.adjacency, 5)  # one program, not one per operation
    s = jax.jit(partial(init_state, cfg))(params, run_key(0, 3))  # seeds=[3]: run_key(0, 3)

    @jax.jit
    def advance(s):
        """nu_d - alpha at step k, and the state of step k + 1 (one compiled program per law)."""
        t = s.k.astype(jnp.float64) * cfg.dt  # t_k, as float(k) * dt
        pos, vel = leader_states(t, params.leader_offsets)
        neighbours = neighbour_sums(graph, Messages(StateMessage(s.eta, rotate(s.eta[:, 2], s.nu)), pos, vel, s.eta))
        z1 = surface_error(graph, s.eta, neighbours)
        alpha = virtual_control(params.gains.k1, graph, s.eta[:, 2], z1, neighbours)  # (11)
        return s.ctrl.nu_d - alpha, step(cfg, params, graph, s)[0]

    filt, wn = np.zeros(5), np.zeros(5)
    for _ in range(cfg.n_steps):
        gap, s = advance(s)
        filt = np.maximum(filt, np.linalg.norm(np.asarray(gap), axis=-1))
        wn = np.maximum(wn, np.sqrt(np.sum(np.asarray(s.ctrl.weights[0]) ** 2, axis=(-2, -1))))
    np.testing.assert_allclose(sups["filter_err_sup"][0], filt, rtol=1e-7)
    np.testing.assert_allclose(sups["w_norm_sup"][0], wn, rtol=1e-12)
