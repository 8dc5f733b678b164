"""Batching, compilation and dtype: vmap equals loop, position/batch-size independence,
jit equals eager, no recompilation on a second call, float32 preserved.

Short horizons (0.3 s) with saved records; everything here is float64 unless stated.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest
from conftest import rel_err

import auvjax
from auvjax.core import rollout
from auvjax.disturbance import run_key
from auvjax.engine import run_batch

DURATION = 0.3
SAVE = 10
TOL = 1e-12

#: A second Assumption-1 topology: F1 <- L6, F2 <- L7, F3 <- L8, F4 <- F1, L6, F5 <- F2, F3.
OTHER_ADJ = np.zeros((8, 8))
for i, js in {0: [5], 1: [6], 2: [7], 3: [0, 5], 4: [1, 2]}.items():
    OTHER_ADJ[i, js] = 1.0


def _assert_same(a: auvjax.Result, b: auvjax.Result, tol: float = TOL) -> None:
    assert a.metrics.keys() == b.metrics.keys()
    for k in a.metrics:
        np.testing.assert_array_equal(np.isnan(a.metrics[k]), np.isnan(b.metrics[k]), err_msg=k)
        if a.metrics[k].dtype == bool:
            np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=k)
        else:
            ok = ~np.isnan(a.metrics[k])
            assert rel_err(a.metrics[k][ok], b.metrics[k][ok]) <= tol, k
    assert a.records.keys() == b.records.keys()
    for k in a.records:
        assert rel_err(a.records[k], b.records[k]) <= tol, k


def _alone(paper: dict, overrides: list[str], seed: int, **config) -> auvjax.Result:
    sc = auvjax.apply_overrides(paper, overrides)
    return auvjax.simulate(sc, seed=seed, x64=True, duration=DURATION, save_every=SAVE, **config)


def test_batch_equals_loop_state_feedback(paper: dict) -> None:
    adj = np.array(paper["adjacency"], float)
    k2_per_follower = np.array(paper["gains"]["k2"], float) * np.linspace(0.8, 1.2, 5)[:, None]  # (M, 3)
    batch = {
        "k1": np.array([5.0, 3.0, 8.0]),  # (B,)
        "Gamma": np.array([1e4, 5e3, 2e4]),
        "kappa": np.array([0.01, 0.5, 0.0]),
        "k2": np.stack([np.broadcast_to(paper["gains"]["k2"], (5, 3))] * 2 + [k2_per_follower]),  # (B, M, 3)
        "model.mass": np.array([[200.0, 250.0, 80.0], [220.0, 240.0, 90.0], [200.0, 250.0, 80.0]]),  # (B, 3)
        "adjacency": np.stack([adj, 2.0 * adj, OTHER_ADJ]),
    }
    seeds = np.array([0, 11, 5])
    res = auvjax.simulate_batch(paper, batch, seeds=seeds, x64=True, duration=DURATION, save_every=SAVE)
    assert res.metrics["e_peak"].shape == (3,)
    assert res.metrics["tau_peak"].shape == (3, 3)
    assert res.records["eta"].shape == (3, round(DURATION / 1e-3) // SAVE, 5, 3)
    assert res.records["t"].ndim == 1
    for i in range(3):
        overrides = [
            f"gains.k1={batch['k1'][i]}",
            f"gains.Gamma={batch['Gamma'][i]}",
            f"gains.kappa={batch['kappa'][i]}",
            f"gains.k2={batch['k2'][i].tolist()}",
            f"model.m={batch['model.mass'][i].tolist()}",
            f"adjacency={batch['adjacency'][i].tolist()}",
        ]
        _assert_same(res.run(i), _alone(paper, overrides, int(seeds[i])))
    # The runs really differ from each other (the batch axis is not ignored).
    assert rel_err(res.records["tau"][1], res.records["tau"][0]) > 1e-3
    assert rel_err(res.records["tau"][2], res.records["tau"][0]) > 1e-3


def test_batch_equals_loop_output_feedback(paper: dict) -> None:
    batch = {
        "K1_observer": np.array([[21.9, 21.8, 21.8], [15.0, 15.0, 15.0]]),
        "K2_observer": np.array([118.1, 80.0]),
        "kappa": np.array([0.01, 0.2]),
        "gamma_filter": np.array([0.02, 0.05]),
    }
    seeds = np.array([3, 4])
    res = auvjax.simulate_batch(
        paper, batch, seeds=seeds, x64=True, feedback="output", duration=DURATION, save_every=SAVE
    )
    assert "eta_hat" in res.records and "obs_err_tail_max" in res.metrics
    for i in range(2):
        overrides = [
            f"gains.K1_observer={batch['K1_observer'][i].tolist()}",
            f"gains.K2_observer={[float(batch['K2_observer'][i])] * 3}",
            f"gains.kappa={batch['kappa'][i]}",
            f"gains.gamma_filter={batch['gamma_filter'][i]}",
        ]
        _assert_same(res.run(i), _alone(paper, overrides, int(seeds[i]), feedback="output"))
    assert rel_err(res.records["eta_hat"][1], res.records["eta_hat"][0]) > 1e-6


def test_td_steps_batch_equals_loop(paper: dict) -> None:
    """td_steps in a batch shares one ring buffer of capacity max(td); each run equals its own."""
    res = auvjax.simulate_batch(
        paper, {"td_steps": np.array([3, 1])}, seeds=np.array([1, 1]), x64=True, duration=DURATION, save_every=SAVE
    )
    assert res.config.law.buffer_capacity == 3
    for i, td in enumerate((3, 1)):
        alone = _alone(paper, [f"gains.td_steps={td}"], 1)
        assert alone.config.law.buffer_capacity == td
        _assert_same(res.run(i), alone)
    assert rel_err(res.records["f_hat"][1], res.records["f_hat"][0]) > 1e-6


def test_results_do_not_depend_on_the_ring_buffer_size(paper: dict) -> None:
    """A run's results are the same bit for bit at any buffer capacity >= its td_steps (td = 1
    included, whose capacity-1 path has no buffer at all)."""
    for td, capacities in ((1, (1, 4)), (2, (2, 5))):
        runs = [
            auvjax.simulate(
                auvjax.apply_overrides(paper, [f"gains.td_steps={td}"]),
                seed=3,
                x64=True,
                duration=DURATION,
                save_every=SAVE,
                buffer_capacity=cap,
            )
            for cap in capacities
        ]
        assert [r.config.law.buffer_capacity for r in runs] == list(capacities)
        for name in runs[0].metrics:
            np.testing.assert_array_equal(runs[0].metrics[name], runs[1].metrics[name], err_msg=f"td={td} {name}")
        for name in runs[0].records:
            np.testing.assert_array_equal(runs[0].records[name], runs[1].records[name], err_msg=f"td={td} {name}")


def test_a_sweep_over_td_steps_compiles_once(tmp_path) -> None:
    """Groups that differ only in td_steps run with one buffer size: one compile for all."""
    from auvjax.sweep import load_sweep, run_sweep
    from auvjax.sweep.plan import ring_capacity

    path = tmp_path / "td.toml"
    path.write_text("duration = 0.05\nx64 = true\n[axes]\ntd_steps = [1, 2, 3]\nkappa = [0.02, 0.2]\n")
    sweep = load_sweep(path)
    assert ring_capacity(sweep) == 3
    before = run_batch._cache_size()
    result = run_sweep(sweep, tmp_path / "out")
    assert result.chunks_run == 3 and run_batch._cache_size() == before + 1


def test_independent_of_position_and_batch_size(paper: dict) -> None:
    """A run's result depends on its parameters and seed only, not on its neighbours in the batch."""
    kappa = 0.3
    seed = 42
    small = auvjax.simulate_batch(
        paper,
        {"kappa": np.array([kappa, 0.05])},
        seeds=np.array([seed, 9]),
        x64=True,
        duration=DURATION,
        save_every=SAVE,
    )
    large = auvjax.simulate_batch(
        paper,
        {"kappa": np.array([0.0, 0.9, 0.2, kappa])},
        seeds=np.array([1, 2, 3, seed]),
        x64=True,
        duration=DURATION,
        save_every=SAVE,
    )
    single = _alone(paper, [f"gains.kappa={kappa}"], seed)
    _assert_same(small.run(0), large.run(3))
    _assert_same(single, large.run(3))
    assert rel_err(large.records["f_hat"][0], large.records["f_hat"][3]) > 1e-6


def test_chunk_size_follows_the_state_and_leaves_results_bit_for_bit(paper: dict, monkeypatch) -> None:
    """Runs per CPU chunk shrink with a run's loop state (a fleet's chunk stays in cache); the
    results do not depend on the chunk."""
    import jax.numpy as jnp

    from auvjax import engine
    from auvjax.fleet import fleet_scenario
    from auvjax.layout import to_batch_minor
    from auvjax.params import batch_params, params_from_scenario

    def chunk_of(data):
        params, in_axes, _ = batch_params(params_from_scenario(data, jnp.float32), {})
        return engine.chunk_size(auvjax.make_config(data, duration=0.1), to_batch_minor(params, in_axes))

    assert chunk_of(paper) == engine.CHUNK
    sizes = [chunk_of(fleet_scenario(m)) for m in (20, 100, 1000)]
    assert sizes[0] > sizes[1] == sizes[2] == engine.MIN_CHUNK and all(c % 8 == 0 for c in sizes)
    kw = {"seeds": np.arange(20), "x64": True, "duration": DURATION, "save_every": SAVE}
    whole = auvjax.simulate_batch(paper, **kw)
    monkeypatch.setattr(engine, "CHUNK_BYTES", 1)
    monkeypatch.setattr(engine, "MIN_CHUNK", 8)  # 8 runs per chunk: 2 chunks per device, the last padded
    # A fresh jit (its own cache) sees the new chunk size; the process's caches stay as they are.
    fresh = engine._PerPlatform(engine._run_batch, ("cfg", "in_axes", "reducers", "hold", "checkpoint"))
    monkeypatch.setattr(auvjax.simulation, "run_batch", fresh)
    parts = auvjax.simulate_batch(paper, **kw)
    assert fresh._cache_size() == 1
    for name, value in whole.metrics.items():
        np.testing.assert_array_equal(value, parts.metrics[name], err_msg=name)
    for name, value in whole.records.items():
        np.testing.assert_array_equal(value, parts.records[name], err_msg=name)


def test_jit_equals_eager(paper: dict) -> None:
    """The un-jitted rollout run op by op (disable_jit) equals the compiled one, ~20 steps."""
    cfg = auvjax.make_config(paper, duration=0.02, save_every=2)
    assert cfg.n_steps == 20
    params = auvjax.params_from_scenario(paper, np.float64)
    key = run_key(3, 0)
    jitted_metrics, jitted_records = jax.jit(rollout, static_argnums=0)(cfg, params, key)
    with jax.disable_jit():
        eager_metrics, eager_records = rollout(cfg, params, key)
    assert jitted_records.keys() == eager_records.keys()
    for k in eager_records:
        assert rel_err(jitted_records[k], eager_records[k]) < 1e-12, k
    for k in eager_metrics:
        a, b = np.asarray(jitted_metrics[k]), np.asarray(eager_metrics[k])
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b), err_msg=k)
        if a.dtype != bool:
            ok = ~np.isnan(b)
            assert rel_err(a[ok], b[ok]) < 1e-12, k
    # The eager path really ran the dynamics.
    assert np.max(np.abs(eager_records["tau"])) > 1.0
    assert eager_records["eta"].shape == (10, 5, 3)


def test_eager_rollout_save_every_1(paper: dict) -> None:
    cfg = auvjax.make_config(paper, duration=0.005, save_every=1)
    params = auvjax.params_from_scenario(paper, np.float64)
    with jax.disable_jit():
        _, records = rollout(cfg, params, run_key(0, 0))
    assert records["eta"].shape == (5, 5, 3)
    _, jitted = jax.jit(rollout, static_argnums=0)(cfg, params, run_key(0, 0))
    np.testing.assert_allclose(np.asarray(records["eta"]), np.asarray(jitted["eta"]), rtol=1e-12, atol=0)
    np.testing.assert_allclose(np.asarray(records["tau"]), np.asarray(jitted["tau"]), rtol=1e-9, atol=1e-9)


def test_second_call_does_not_recompile(paper: dict) -> None:
    config = {"x64": True, "duration": DURATION, "save_every": SAVE}
    auvjax.simulate_batch(paper, {"kappa": np.array([0.1, 0.2])}, seeds=np.array([0, 1]), **config)
    size = run_batch._cache_size()
    # New values of traced quantities (batched gains, seeds, scenario gains, graph weights): no recompile.
    again = auvjax.apply_overrides(paper, ["gains.k1=7.0", "gains.Gamma=2000.0"])
    again["adjacency"] = (2.0 * np.array(paper["adjacency"], float)).tolist()
    auvjax.simulate_batch(again, {"kappa": np.array([0.4, 0.5])}, seeds=np.array([8, 9]), **config)
    assert run_batch._cache_size() == size
    # A different static structure (step count) does compile: the counter is live.
    auvjax.simulate_batch(paper, {"kappa": np.array([0.4, 0.5])}, seeds=np.array([8, 9]), **{**config, "duration": 0.2})
    assert run_batch._cache_size() == size + 1


def test_float32_default_preserves_dtype(paper: dict) -> None:
    """x64=False (the default) computes in float32 even though conftest enabled x64 globally."""
    f32 = auvjax.simulate(paper, duration=DURATION, save_every=SAVE)
    f64 = auvjax.simulate(paper, x64=True, duration=DURATION, save_every=SAVE)
    for name, value in f32.metrics.items():
        expected = np.bool_ if name == "diverged" else np.float32
        assert value.dtype == expected, (name, value.dtype)
    for name, value in f32.records.items():
        assert value.dtype == np.float32, (name, value.dtype)
    for name, value in f64.records.items():
        assert value.dtype == np.float64, (name, value.dtype)
    # float32 is a faithful (if less precise) version of the float64 run.
    for name in ("eta", "nu", "tau", "f_hat"):
        err = rel_err(f32.records[name], f64.records[name])
        assert 0 < err < 1e-3, (name, err)


def test_float32_output_feedback_dtype(paper: dict) -> None:
    res = auvjax.simulate(paper, feedback="output", duration=0.05, save_every=5)
    assert res.records["eta_hat"].dtype == np.float32
    assert res.metrics["obs_err_tail_max"].dtype == np.float32


@pytest.mark.parametrize(
    "batch,match",
    [
        ({"kappa": np.array([0.1, 1.2])}, "kappa"),
        ({"k1": np.array([5.0, -1.0])}, "k1"),
        ({"nonexistent": np.array([1.0])}, "batchable fields"),
        ({"k1": np.array([1.0, 2.0]), "kappa": np.array([0.1, 0.2, 0.3])}, "batch size"),
    ],
)
def test_bad_batch_rejected(paper: dict, batch: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        auvjax.simulate_batch(paper, batch, duration=0.01)


@pytest.mark.parametrize(
    "config,match",
    [
        ({"law": "pid"}, "unknown law"),
        ({"feedback": "partial"}, "unknown feedback"),
        ({"law": "ndsc", "feedback": "output"}, "output feedback exists for law 'pndsc' only"),
        ({"integrator": "rk45"}, "integrator"),
        ({"save_every": -1}, "save_every"),
        ({"law_options": {"predictor_init": "zero"}}, "predictor_init"),
        ({"feedback": "output", "law_options": {"nu_hat_init": "eta"}}, "nu_hat_init"),
        ({"dt": 0.0}, "dt must be a number > 0"),
        ({"duration": -1.0}, "duration must be a number > 0"),
    ],
)
def test_bad_config_rejected(paper: dict, config: dict, match: str) -> None:
    before = run_batch._cache_size()
    with pytest.raises(ValueError, match=match):
        auvjax.simulate(paper, **{"duration": 0.01, **config})
    assert run_batch._cache_size() == before


def test_seed_means_run_key_0_s(paper: dict) -> None:
    """simulate(seed=s) is replicate s of a seed-0 sweep and tune's seed s: the key run_key(0, s)."""
    from auvjax.tune.problem import seed_keys

    config = {"x64": True, "duration": DURATION, "save_every": SAVE}  # _alone's program (compiled already)
    one = auvjax.simulate(paper, seed=3, **config)
    keyed = auvjax.simulate_batch(paper, None, keys=np.asarray(seed_keys(np.array([3]))), **config).run(0)
    np.testing.assert_array_equal(one.records["tau"], keyed.records["tau"])
    np.testing.assert_array_equal(np.asarray(seed_keys(np.array([3])))[0], np.asarray(run_key(0, 3)))
