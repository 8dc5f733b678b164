"""``sin`` and ``cos`` of one angle from one range reduction, as plain vectorisable arithmetic.

XLA's CPU backend lowers ``jnp.sin``/``jnp.cos`` to one libm call per element; the rotation
``R(psi)`` (4) needs both at every RK4 stage, which made them a large share of a step. This
is the Cephes algorithm (S. L. Moshier, ``sinf.c``/``sin.c``): reduce ``|x|`` by ``pi/4`` in
three parts (Cody-Waite) to ``|z| <= pi/4``, evaluate the minimax polynomials of ``sin`` and
``cos`` on it and pick them by octant. Accuracy: about 1 ulp for ``|x| < 5e4`` (float32) and
``|x| < 1e9`` (float64); beyond, the error grows like the rounding of ``x`` itself, which is
then already larger than ``pi``'s share of an ulp. Derivatives use the exact rule
``d sin = cos dx``, ``d cos = -sin dx``.

:func:`sincos_shift` gives ``sin``/``cos`` of ``x + d`` from those of ``x`` for a small step
``|d| <= pi/4`` (the same polynomials on ``d``, no range reduction, then the addition
theorem): the RK4 stages of one step turn the heading by ``dt r / 2`` or ``dt r``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

# pi/4 = DP1 + DP2 + DP3, with DP1 and DP2 short enough that q * DP_i is exact.
_SPLIT = {
    np.dtype(np.float32): (0.78515625, 2.4187564849853515625e-4, 3.77489497744594108e-8),
    np.dtype(np.float64): (7.85398125648498535156e-1, 3.77489470793079817668e-8, 2.69515142907905952645e-15),
}
# Minimax coefficients in z^2, highest power first: sin z = z + z^3 P(z^2), cos z = 1 - z^2/2 + z^4 Q(z^2).
_SIN = {
    np.dtype(np.float32): (-1.9515295891e-4, 8.3321608736e-3, -1.6666654611e-1),
    np.dtype(np.float64): (
        1.58962301576546568060e-10,
        -2.50507477628578072866e-8,
        2.75573136213857245213e-6,
        -1.98412698295895385996e-4,
        8.33333333332211858878e-3,
        -1.66666666666666307295e-1,
    ),
}
_COS = {
    np.dtype(np.float32): (2.443315711809948e-5, -1.388731625493765e-3, 4.166664568298827e-2),
    np.dtype(np.float64): (
        -1.13585365213876817300e-11,
        2.08757008419747316778e-9,
        -2.75573141792967388112e-7,
        2.48015872888517045348e-5,
        -1.38888888888730564116e-3,
        4.16666666666665929218e-2,
    ),
}


def _horner(coefs: tuple[float, ...], x: Array) -> Array:
    out = jnp.full_like(x, coefs[0])
    for c in coefs[1:]:
        out = out * x + c
    return out


@jax.custom_jvp
def sincos(x: Array) -> tuple[Array, Array]:
    """``(sin x, cos x)`` elementwise, for float32 or float64 ``x`` (other dtypes: ``jnp``)."""
    dtype = np.dtype(x.dtype)
    if dtype not in _SPLIT:
        return jnp.sin(x), jnp.cos(x)
    dp1, dp2, dp3 = _SPLIT[dtype]
    ax = jnp.abs(x)
    q = jnp.floor(ax * (4.0 / np.pi))
    q = q + (q - 2.0 * jnp.floor(0.5 * q))  # round up to even: the octant q mod 8 is 0, 2, 4 or 6
    z = ((ax - q * dp1) - q * dp2) - q * dp3
    zz = z * z
    sin_z = z + z * zz * _horner(_SIN[dtype], zz)
    cos_z = 1.0 - 0.5 * zz + zz * zz * _horner(_COS[dtype], zz)
    octant = q - 8.0 * jnp.floor(0.125 * q)  # (no fmod: XLA would call libm per element)
    swap = (octant == 2.0) | (octant == 6.0)
    s = jnp.where(swap, cos_z, sin_z)
    c = jnp.where(swap, sin_z, cos_z)
    s = jnp.where((octant >= 4.0) != (x < 0), -s, s)
    c = jnp.where((octant == 2.0) | (octant == 4.0), -c, c)
    return s, c


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = sincos(x)
    return (s, c), (c * dx, -s * dx)


#: Largest ``|d|`` :func:`sincos_shift` accepts: the domain of the minimax polynomials.
SHIFT_LIMIT = np.pi / 4


def sincos_shift(s: Array, c: Array, d: Array) -> tuple[Array, Array]:
    """``(sin(x + d), cos(x + d))`` from ``s = sin x``, ``c = cos x``, for ``|d| <= SHIFT_LIMIT``.

    About 2 ulps; outside that range the result is wrong (callers check ``|d|``).
    """
    dtype = np.dtype(d.dtype)
    if dtype not in _SPLIT:
        return s * jnp.cos(d) + c * jnp.sin(d), c * jnp.cos(d) - s * jnp.sin(d)
    dd = d * d
    sin_d = d + d * dd * _horner(_SIN[dtype], dd)
    cos_d = 1.0 - 0.5 * dd + dd * dd * _horner(_COS[dtype], dd)
    return s * cos_d + c * sin_d, c * cos_d - s * sin_d
