"""Unconstrained parameterisation of the tuned gains.

The optimiser works on ``theta``, a dict ``name -> array`` of unconstrained values:

- positive gains (``k1``, ``k2``, ``xi_gain``, ``Gamma``, ``gamma_filter``, the observer
  gains ``K1_observer``, ``K2_observer``): ``theta = log g``, ``g = exp(theta)``;
- the forgetting factor of (18), ``0 < kappa < 1``: ``theta = logit kappa``,
  ``kappa = sigmoid(theta)``;
- with thruster limits and anti-windup on (docs/model.md §16, ``gains.anti_windup`` in the
  scenario), the anti-windup gain ``gains.anti_windup.K_zeta`` (named by its scenario key,
  as in sweeps), positive: ``theta = log K_zeta``.

So every ``theta`` maps to admissible gains (docs/model.md §7, §9) and an optimiser step is a
relative change of the gain. With ``share="fleet"`` one value per axis (``(3,)``, or ``()``
for the per-follower scalars) is shared by all followers, as in the paper; with
``share="follower"`` every follower has its own (``(M, 3)`` or ``(M,)``). Names are those
of :class:`~auvjax.params.Params` (the scenario's ``gains.xi`` is ``xi_gain``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..params import Params, get_field, replace_fields

#: Gains of the anti-windup of the thruster limits (docs/model.md §16), by their scenario key; tunable
#: only when the scenario sets ``gains.anti_windup`` (on).
ANTI_WINDUP = ("gains.anti_windup.K_zeta",)
#: Gains tuned in log space.
POSITIVE = ("k1", "k2", "xi_gain", "Gamma", "gamma_filter", "K1_observer", "K2_observer") + ANTI_WINDUP
#: Gains tuned in logit space.
UNIT_INTERVAL = ("kappa",)
#: Every tunable built-in gain; with the positive gains of registered laws, see :func:`tunable`.
TUNABLE = POSITIVE + UNIT_INTERVAL


def tunable() -> tuple[str, ...]:
    """Every tunable gain: :data:`TUNABLE` and the positive gains registered laws declare."""
    from ..registry import param_fields

    return TUNABLE + tuple(name for name, f in sorted(param_fields().items()) if f.positive and name not in TUNABLE)


#: Ways to share gains between followers.
SHARES = ("fleet", "follower")


def constrain(name: str, theta: Array) -> Array:
    """Gain value from its unconstrained ``theta``."""
    return jax.nn.sigmoid(theta) if name in UNIT_INTERVAL else jnp.exp(theta)


def unconstrain(name: str, value: np.ndarray) -> np.ndarray:
    """``theta`` from a gain value (NumPy, host side)."""
    value = np.asarray(value, float)
    if name in UNIT_INTERVAL:
        return np.log(value) - np.log1p(-value)
    return np.log(value)


def initial_theta(params: Params, names: Sequence[str], share: str) -> dict[str, np.ndarray]:
    """``theta`` of the gains in ``params`` (one run, host arrays); raises ``ValueError``.

    ``share="fleet"`` needs the followers to have equal values of each tuned gain.
    """
    theta = {}
    for name in names:
        if name not in tunable():
            raise ValueError(f"cannot tune {name!r}: tunable gains are {list(tunable())}")
        if name in ANTI_WINDUP and not hasattr(params.actuator, "k_zeta"):
            raise ValueError(
                f"{name} is a gain of the thruster limits' anti-windup: the scenario has none (docs/model.md §16)"
            )
        value = np.asarray(get_field(params, name), float)  # (M, 3) or (M,)
        if share == "fleet":
            if not np.all(value == value[:1]):
                raise ValueError(f'{name} differs between followers; tune it with share = "follower"')
            value = value[0]
        elif share != "follower":
            raise ValueError(f"share must be one of {list(SHARES)}, got {share!r}")
        if name in UNIT_INTERVAL and np.any((value <= 0) | (value >= 1)):
            raise ValueError(f"{name} must lie strictly inside (0, 1) to be tuned (got {value.tolist()})")
        if name not in UNIT_INTERVAL and np.any(value <= 0):
            raise ValueError(f"{name} must be > 0 to be tuned (got {value.tolist()})")
        theta[name] = unconstrain(name, value)
    return theta


def gains_from_theta(theta: Mapping[str, Array]) -> dict[str, Array]:
    """The constrained gains, same shapes as ``theta``."""
    return {name: constrain(name, t) for name, t in theta.items()}


def apply_theta(params: Params, theta: Mapping[str, Array]) -> Params:
    """``params`` with the tuned gains replaced (broadcast to the per-follower shape)."""
    out = {}
    for name, t in theta.items():
        base = get_field(params, name)
        value = constrain(name, t).astype(base.dtype)
        out[name] = jnp.broadcast_to(value, base.shape)
    return replace_fields(params, **out)


def batch_overrides(gain_sets: Sequence[Mapping[str, np.ndarray]], repeats: int) -> dict[str, np.ndarray]:
    """Sweep overrides for :func:`auvjax.simulation.simulate_batch`: each gain set ``repeats`` times.

    Returns ``name -> (len(gain_sets) * repeats, ...)``, gain set major.
    """
    names = list(gain_sets[0])
    return {n: np.concatenate([np.repeat(np.asarray(g[n])[None], repeats, axis=0) for g in gain_sets]) for n in names}
