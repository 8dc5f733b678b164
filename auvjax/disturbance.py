"""Ocean disturbance: first-order Gauss-Markov process per axis (docs/model.md §4).

``tau_w' + c tau_w = w`` is simulated by its exact discretisation
``tau_w(t + dt) = a tau_w(t) + sigma sqrt(1 - a^2) n``, ``a = exp(-c dt)``,
``n ~ N(0, 1)``, where ``sigma`` is the stationary standard deviation.

The noise of a run is the whole horizon drawn at once from the run's key:
``n_k = jax.random.normal(key, (N, M, 3), dtype)[k]``, so it depends only on the key, and
a run of ``N`` steps is the first part of a longer one. The engine never builds that array:
:func:`standard_normal` computes the normals of step ``k`` directly, on arrays whose
innermost axis is the batch (threefry-2x32 of the flat counter ``k M 3 + e``, JAX's
partitionable bit layout, its uniform map). In float64 that is ``jax.random.normal`` bit for
bit; in float32 the uniform bits are the same and the inverse normal CDF is Giles' (2010)
single-precision ``erfinv`` on ``log((1 - u)(1 + u))`` — the approximation XLA uses, with a
plain log for ``log1p`` — which agrees with ``jax.random.normal`` to a few float32 ulps at
about a third of the cost. The hash is computed here, not by ``jax.random``, so the noise
does not depend on ``jax_threefry_partitionable`` (whose default, on, it matches); keys must
be threefry keys.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array, lax

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = 0x1BD11BDA

# Giles, "Approximating the erfinv function" (GPU Computing Gems, 2010), single precision:
# erfinv(x) = x p(w), w = -log((1 - x)(1 + x)), p a polynomial in w - 2.5 (w < 5) or sqrt(w) - 3.
_ERFINV_CENTRAL = (
    2.81022636e-08,
    3.43273939e-07,
    -3.5233877e-06,
    -4.39150654e-06,
    0.00021858087,
    -0.00125372503,
    -0.00417768164,
    0.246640727,
    1.50140941,
)
_ERFINV_TAIL = (
    -0.000200214257,
    0.000100950558,
    0.00134934322,
    -0.00367342844,
    0.00573950773,
    -0.0076224613,
    0.00943887047,
    1.00167406,
    2.83297682,
)


def run_key(seed: int | Array, index: int | Array = 0) -> Array:
    """The PRNG key of run ``index`` of a sweep with seed ``seed``."""
    return jax.random.fold_in(jax.random.PRNGKey(seed), index)


def _threefry2x32(k0: Array, k1: Array, x0: Array, x1: Array) -> tuple[Array, Array]:
    """Threefry-2x32 with 20 rounds (Salmon et al. 2011), unrolled, elementwise on uint32 arrays."""
    u = np.uint32
    ks = (k0, k1, k0 ^ k1 ^ u(_PARITY))
    x0, x1 = x0 + ks[0], x1 + ks[1]
    for i in range(5):
        for r in _ROTATIONS[i % 2]:
            x0 = x0 + x1
            x1 = ((x1 << u(r)) | (x1 >> u(32 - r))) ^ x0
        x0, x1 = x0 + ks[(i + 1) % 3], x1 + ks[(i + 2) % 3] + u(i + 1)
    return x0, x1


def _step_counters(k: Array, n: int) -> tuple[Array, Array]:
    """High and low words of the 64-bit flat counters ``k n + e``, ``e < n`` (exact for ``k < 2^32``)."""
    u = np.uint32
    k = jnp.asarray(k).astype(u)
    base_lo = k * u(n)  # mod 2^32
    base_hi = ((k >> u(16)) * u(n) + (((k & u(0xFFFF)) * u(n)) >> u(16))) >> u(16)
    lo = base_lo + jnp.arange(n, dtype=u)
    return base_hi + (lo < base_lo).astype(u), lo


def erfinv_f32(x: Array) -> Array:
    """Giles' single-precision ``erfinv`` for float32 ``|x| < 1`` (both branches, one select)."""
    w = -jnp.log((1.0 - x) * (1.0 + x))
    central, tail = w - np.float32(2.5), jnp.sqrt(w) - np.float32(3.0)
    p, q = np.float32(_ERFINV_CENTRAL[0]), np.float32(_ERFINV_TAIL[0])
    for a, b in zip(_ERFINV_CENTRAL[1:], _ERFINV_TAIL[1:]):
        p, q = p * central + np.float32(a), q * tail + np.float32(b)
    return jnp.where(w < np.float32(5.0), p, q) * x


def _threefry_normal(key: Array, k: Array, shape: tuple[int, ...], dtype) -> Array:
    batch = key.shape[1:]
    u = np.uint32
    n = int(np.prod(shape))
    count_hi, count_lo = _step_counters(k, n)
    ex = (1,) * len(batch)
    b0, b1 = _threefry2x32(key[0], key[1], count_hi.reshape((n,) + ex), count_lo.reshape((n,) + ex))
    dtype = np.dtype(dtype)
    if dtype == np.float64:
        bits = (b0.astype(np.uint64) << np.uint64(32)) | b1.astype(np.uint64)
        mantissa = (bits >> np.uint64(12)) | np.uint64(np.array(1.0).view(np.uint64))
    elif dtype == np.float32:
        mantissa = ((b0 ^ b1) >> u(9)) | u(np.array(1.0, np.float32).view(np.uint32))
    else:
        raise TypeError(f"noise dtype must be float32 or float64, got {dtype}")
    unit = lax.bitcast_convert_type(mantissa, dtype) - np.array(1.0, dtype)  # uniform [0, 1)
    lo = np.nextafter(np.array(-1.0, dtype), np.array(0.0, dtype), dtype=dtype)
    hi = np.array(1.0, dtype)
    uniform = lax.max(jnp.asarray(lo), unit * (hi - lo) + lo)  # [-1 + ulp, 1)
    inverse = erfinv_f32(uniform) if dtype == np.float32 else lax.erf_inv(uniform)
    return (np.array(np.sqrt(2), dtype) * inverse).reshape(tuple(shape) + b0.shape[1:])


def standard_normal(key: Array, k: Array, shape: tuple[int, ...], dtype) -> Array:
    """Step ``k`` of ``jax.random.normal(key, (N,) + shape, dtype)`` for keys with trailing batch axes.

    ``key``: raw ``(2, *b)`` uint32 threefry keys (one run: ``(2,)``); ``k``: the step index
    (shared, ``0 <= k < 2^31``). Returns ``shape + b``; run ``j``'s slice is its own key's draw
    (bit for bit in float64, to a few ulps in float32: see the module docstring).
    """
    key = jnp.asarray(key)
    if key.dtype != np.uint32 or key.shape[:1] != (2,):
        raise ValueError(
            f"the disturbance noise needs raw threefry2x32 keys of shape (2, ...) uint32, got {key.dtype}{list(key.shape)}:"
            " keep jax_default_prng_impl at 'threefry2x32'"
        )
    return _threefry_normal(key, k, tuple(shape), dtype)


def disturbance_step(tau_w: Array, rate: Array, std: Array, dt: float, key: Array, k: Array) -> Array:
    """One exact Gauss-Markov step (docs/model.md §4, step 11 of §10); trailing batch axes allowed."""
    a = jnp.exp(-rate * dt)
    noise = standard_normal(key, k, tau_w.shape[:2], tau_w.dtype)
    return a * tau_w + std * jnp.sqrt(1.0 - a * a) * noise


def stream_uniforms(key: Array, stream: int, k: Array, n: int, dtype) -> Array:
    """``n`` uniforms in ``[0, 1)`` of step ``k`` from stream ``stream`` of the run's key: ``(n, *b)``.

    The stream's key is the threefry hash of the counter ``(2^32 - 1, stream)`` under the run's
    key, a counter the disturbance's noise never reaches (its high word is ``k M 3 // 2^32``),
    so other random parts of a run (the communication channel's losses and mode switches)
    draw independently of the disturbance: switching them on leaves a seed's disturbance as it
    was. 24 bits each, the same values in float32 and float64.
    """
    key = jnp.asarray(key)
    u = np.uint32
    s0, s1 = _threefry2x32(key[0], key[1], jnp.full(key.shape[1:], u(0xFFFFFFFF)), jnp.full(key.shape[1:], u(stream)))
    count_hi, count_lo = _step_counters(k, n)
    ex = (1,) * (key.ndim - 1)
    b0, _ = _threefry2x32(s0, s1, count_hi.reshape((n,) + ex), count_lo.reshape((n,) + ex))
    return (b0 >> u(8)).astype(dtype) * np.array(2.0**-24, dtype)
