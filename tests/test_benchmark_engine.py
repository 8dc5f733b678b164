"""What the engine's speed work must not change: the noise, the trigonometry, batch = loop.

- the batch-minor threefry draws step ``k`` of ``jax.random.normal(key, (N, M, 3))``: bit for
  bit in float64, within a few float32 ulps in float32 (its own ``erfinv``);
- the vectorised ``sincos`` is accurate to an ulp or two and differentiates exactly;
- ``run_batch`` (batch-minor, chunked, padded) equals ``vmap(rollout)`` for a batch that
  spans several chunks and does not divide into them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import rel_err

import auvjax
from auvjax import engine
from auvjax.core import rollout
from auvjax.disturbance import run_key, standard_normal
from auvjax.engine import run_batch
from auvjax.params import batch_params
from auvjax.trig import sincos


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_batch_minor_noise_is_step_k_of_jax_random_normal(dtype) -> None:
    keys = jax.vmap(run_key)(jnp.arange(37, dtype=jnp.uint32), jnp.full(37, 5, jnp.uint32))  # (B, 2)
    horizon = 1200
    ref = np.asarray(jax.vmap(lambda key: jax.random.normal(key, (horizon, 5, 3), dtype))(keys))  # (B, N, 5, 3)
    draw = jax.jit(lambda kb, k: standard_normal(kb, k, (5, 3), dtype))
    for k in (0, 1, 2, 999, horizon - 1):
        ours = np.moveaxis(np.asarray(draw(keys.T, jnp.int32(k))), -1, 0)  # (B, 5, 3)
        assert ours.dtype == dtype
        if dtype == jnp.float64:
            np.testing.assert_array_equal(ours, ref[:, k])
        else:  # same uniform bits; Giles' erfinv against XLA's: a few ulps of |n| <= ~5.4
            np.testing.assert_allclose(ours, ref[:, k], rtol=2e-6, atol=2e-6)
    one = standard_normal(keys[3], jnp.int32(7), (5, 3), dtype)  # one run: (2,) key
    np.testing.assert_allclose(one, ref[3, 7], rtol=2e-6 if dtype == jnp.float32 else 0, atol=0)


def test_noise_counters_carry_into_the_high_word() -> None:
    """Past 2^32 normals the flat counter's high word counts (as in ``jax.random``'s layout)."""
    from jax.extend.random import threefry_2x32
    from scipy.special import erfinv

    from auvjax.disturbance import _step_counters

    key = run_key(4, 2)
    for k in (286_331_153, 286_331_154, 2**31 - 1):  # 15 k crosses 2^32 between the first two
        hi, lo = _step_counters(jnp.int32(k), 15)
        flat = k * 15 + np.arange(15, dtype=np.int64)
        np.testing.assert_array_equal(np.asarray(hi), flat >> 32)
        np.testing.assert_array_equal(np.asarray(lo), flat & 0xFFFFFFFF)
        count = jnp.asarray(np.concatenate([flat >> 32, flat & 0xFFFFFFFF]).astype(np.uint32))
        bits = np.asarray(threefry_2x32(key, count)).astype(np.uint32)
        b0, b1 = bits[:15], bits[15:]
        # float32: (b0 ^ b1) >> 9 is the mantissa of 1 + u, u uniform on [0, 1), mapped to [-1, 1)
        unit = ((b0 ^ b1) >> np.uint32(9) | np.uint32(0x3F800000)).view(np.float32) - np.float32(1)
        lo32 = np.nextafter(np.float32(-1), np.float32(0))
        uniform = np.maximum(lo32, unit * (np.float32(1) - lo32) + lo32).astype(np.float64)
        ours = np.asarray(standard_normal(key, jnp.int32(k), (5, 3), jnp.float32)).ravel()
        np.testing.assert_allclose(ours, np.sqrt(2) * erfinv(uniform), rtol=2e-6, atol=2e-6)
        if jax.config.jax_enable_x64:  # float64: the 64 bits b0:b1, 52 of them the mantissa
            bits64 = (b0.astype(np.uint64) << np.uint64(32)) | b1.astype(np.uint64)
            unit = ((bits64 >> np.uint64(12)) | np.uint64(0x3FF0000000000000)).view(np.float64) - 1.0
            lo64 = np.nextafter(-1.0, 0.0)
            uniform = np.maximum(lo64, unit * (1.0 - lo64) + lo64)
            ours = np.asarray(standard_normal(key, jnp.int32(k), (5, 3), jnp.float64)).ravel()
            np.testing.assert_allclose(ours, np.sqrt(2) * erfinv(uniform), rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("dtype,tol", [(np.float32, 2.5e-7), (np.float64, 5e-16)])
def test_sincos_accuracy(dtype, tol) -> None:
    x = np.concatenate(
        [np.linspace(-30, 30, 100001), np.linspace(-4e4, 4e4, 20001), [0.0, np.pi / 4, np.pi / 2, -np.pi]]
    )
    x = x.astype(dtype)
    s, c = jax.jit(sincos)(jnp.asarray(x))
    assert s.dtype == dtype and c.dtype == dtype
    exact = x.astype(np.float64)
    assert np.max(np.abs(np.asarray(s, np.float64) - np.sin(exact))) < tol
    assert np.max(np.abs(np.asarray(c, np.float64) - np.cos(exact))) < tol
    ds, dc = jax.grad(lambda t: sincos(t)[0])(0.7), jax.grad(lambda t: sincos(t)[1])(0.7)
    assert abs(float(ds) - np.cos(0.7)) < 1e-15 and abs(float(dc) + np.sin(0.7)) < 1e-15


def test_run_batch_equals_vmap_of_rollout_across_chunks(paper: dict) -> None:
    chunk = engine.CHUNK
    size = 2 * chunk + 7  # three chunks, the last one padded
    cfg = auvjax.make_config(paper, duration=0.03, save_every=10)
    base = auvjax.params_from_scenario(paper, jnp.float64)
    params, in_axes, _ = batch_params(base, {"k1": np.linspace(2.0, 8.0, size), "kappa": np.linspace(0.0, 0.5, size)})
    keys = jax.vmap(run_key)(jnp.arange(size, dtype=jnp.uint32), jnp.zeros(size, jnp.uint32))
    metrics, records = run_batch(cfg, params, in_axes, keys)
    ref_metrics, ref_records = jax.jit(jax.vmap(lambda p, k: rollout(cfg, p, k), in_axes=(in_axes, 0)))(params, keys)
    for name, value in ref_metrics.items():
        assert value.shape == metrics[name].shape, name
        ours, ref = np.asarray(metrics[name]), np.asarray(value)
        if ref.dtype == bool:
            np.testing.assert_array_equal(ours, ref, err_msg=name)
        else:
            np.testing.assert_array_equal(np.isnan(ours), np.isnan(ref), err_msg=name)
            ok = ~np.isnan(ref)
            assert rel_err(ours[ok], ref[ok]) < 1e-12, name
    for name, value in ref_records.items():
        assert rel_err(records[name], value) < 1e-12, name
    assert rel_err(records["tau"][-1], records["tau"][0]) > 1e-3  # the runs differ


@pytest.mark.parametrize("dtype,tol", [(np.float32, 4e-7), (np.float64, 1e-14)])
def test_sincos_shift_is_the_addition_theorem(dtype, tol) -> None:
    from auvjax.trig import SHIFT_LIMIT, sincos_shift

    rng = np.random.default_rng(0)
    x = rng.uniform(-40, 40, 20000).astype(dtype)
    d = np.concatenate([rng.uniform(-SHIFT_LIMIT, SHIFT_LIMIT, 19996), [0, 1e-30, SHIFT_LIMIT, -SHIFT_LIMIT]]).astype(
        dtype
    )
    s, c = sincos(jnp.asarray(x))
    s2, c2 = jax.jit(sincos_shift)(s, c, jnp.asarray(d))
    exact = x.astype(np.float64) + d.astype(np.float64)  # (in float64 itself rounded by up to 3.6e-15)
    assert s2.dtype == dtype
    assert np.max(np.abs(np.asarray(s2, np.float64) - np.sin(exact))) < tol
    assert np.max(np.abs(np.asarray(c2, np.float64) - np.cos(exact))) < tol


@pytest.mark.parametrize("yaw_rate", [0.7, 2000.0])
def test_batch_minor_rk4_equals_direct_rk4(yaw_rate) -> None:
    """The shifted stage rotations agree with direct ones; past pi/4 per stage the step is redone."""
    from auvjax.vehicle import Model, _rk4, _rk4_shifted, plant_step

    rng = np.random.default_rng(1)
    m, b, dt = 5, 16, 1e-3
    model = Model(*(jnp.asarray(rng.uniform(50, 250, (m, 3, 1))) for _ in range(3)), jnp.zeros((m, 3, 1)))
    eta = jnp.asarray(rng.normal(0, 3, (m, 3, b)))
    nu = jnp.asarray(rng.normal(0, 1, (m, 3, b))).at[:, 2].set(yaw_rate)
    tau, tau_w = (jnp.asarray(rng.normal(0, 100, (m, 3, b))) for _ in range(2))
    direct = jax.jit(_rk4, static_argnums=(5, 6))(model, eta, nu, tau, tau_w, dt, 1)
    batched = jax.jit(plant_step, static_argnums=(5, 6, 7))(model, eta, nu, tau, tau_w, dt, "rk4", 1)
    for ours, ref in zip(batched, direct):
        assert rel_err(ours, ref) < 1e-14
    from auvjax.trig import SHIFT_LIMIT

    shifted = jax.jit(lambda *a: _rk4_shifted(*a, dt, 1))(model, eta, nu, tau, tau_w)
    if yaw_rate * dt / 2 > SHIFT_LIMIT:  # the stage turns are too large: the direct step, bit for bit
        for ours, ref in zip(shifted, direct):
            np.testing.assert_array_equal(np.asarray(ours), np.asarray(ref))
    else:  # the shifted step itself, equal to the direct one up to rounding
        assert rel_err(shifted[0], direct[0]) < 1e-14


_TUNING_SCRIPT = """
import sys, numpy as np, auvjax
r = auvjax.simulate_batch("paper", {"k1": np.linspace(3.0, 7.0, 40)}, seeds=np.arange(40), duration=0.2, save_every=50)
np.savez(sys.argv[1], **{k: np.asarray(v) for k, v in r.metrics.items()}, eta=np.asarray(r.records["eta"]))
"""


def test_xla_tuning_leaves_results_bit_for_bit(tmp_path) -> None:
    """``run_batch``'s XLA options (512-bit vectors, region analysis) change speed, not one bit."""
    import os
    import subprocess
    import sys

    out = {}
    for mode in ("on", "off"):
        env = dict(os.environ, AUVJAX_XLA_TUNING=mode, JAX_ENABLE_X64="0")
        path = tmp_path / f"{mode}.npz"
        subprocess.run([sys.executable, "-c", _TUNING_SCRIPT, str(path)], env=env, check=True, timeout=300)
        out[mode] = dict(np.load(path))
    assert out["on"]["eta"].dtype == np.float32 and out["on"]["eta"].shape[0] == 40
    for name, value in out["on"].items():
        np.testing.assert_array_equal(value, out["off"][name], err_msg=name)
    bad = subprocess.run(
        [sys.executable, "-c", "import auvjax.engine"],
        env=dict(os.environ, AUVJAX_XLA_TUNING="fast"),
        capture_output=True,
        check=False,
        text=True,
        timeout=120,
    )
    assert bad.returncode != 0 and "AUVJAX_XLA_TUNING must be 'on' or 'off', got 'fast'" in bad.stderr
