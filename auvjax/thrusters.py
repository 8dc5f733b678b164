"""Thruster limits: saturation, rate limit, first-order lag and anti-windup (an actuator; docs/model.md §16).

Per follower and axis, at step ``k``, from the law's command ``tau(k)``:

- saturation ``sat(tau) = clip(tau, -tau_max, tau_max)``;
- rate limit ``u(k) = clip(sat(tau), u(k-1) - r_max dt, u(k-1) + r_max dt)``, ``u(-1) = 0``;
- lag ``tau_a(k) = a tau_a(k-1) + (1 - a) u(k)``, ``a = exp(-dt / T_a)`` (``T_a = 0``: none),
  ``tau_a(-1) = 0``; the plant's step ``k`` uses ``tau_a(k)``;
- anti-windup (optional): ``zeta' = -K_zeta zeta + M^{-1} (tau_a - tau)``, ``zeta(0) = 0``,
  forward Euler, and the law's ``z_2`` becomes ``nu - nu_d - zeta`` (``nu_hat - nu_d - zeta``).

The predictor (17) and the observer (39) see the applied ``tau_a`` (``predictor_input =
"applied"``, docs/model.md's choice) or the command (``"commanded"``): the law asks
:meth:`Thrusters.applied` for it. Unlimited values are ``inf``, so the chain is one traced
computation whatever is limited (``clip`` with ``inf`` bounds and ``a = 0`` return their input
exactly): ``tau_max``, ``rate_max``, ``T_a`` and ``K_zeta`` are traced and sweepable; only
whether anti-windup runs and which input the predictor sees are static.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax.numpy as jnp
import numpy as np
from jax import Array

from .declarations import Diagnostic
from .layout import reduce_leading

PREDICTOR_INPUTS = ("applied", "commanded")


class ThrusterParams(NamedTuple):
    """Traced limits, each ``(M, 3)`` (``inf``: unlimited) [scenario keys].

    Attributes:
      tau_max: saturation [``actuators.tau_max``]; rate_max: rate limit in N/s [``actuators.rate_max``];
      time_constant: lag ``T_a`` in s, 0 for none [``actuators.time_constant``];
      k_zeta: anti-windup gain [``gains.anti_windup.K_zeta``] (unused when anti-windup is off).
      aw_on: ``()`` 1 to subtract ``zeta`` from ``z_2``, 0 not to [``gains.anti_windup.on``, an
        extension of docs/model.md §16 so that one sweep compares anti-windup on and off; default 1].
    """

    tau_max: Array
    rate_max: Array
    time_constant: Array
    k_zeta: Array
    aw_on: Array


class ThrusterState(NamedTuple):
    """``u(k-1)``, ``tau_a(k-1)``, the anti-windup state ``zeta(t_k)`` and the lag factor
    ``a = exp(-dt / T_a)`` (a constant of the run, computed once), each ``(M, 3)``."""

    u: Array
    tau_a: Array
    zeta: Array
    lag: Array


class Thrust(NamedTuple):
    """What a law gets of the actuator at ``t_k``: ``applied(tau)`` (what the predictor and the
    observer see) and ``zeta`` (subtracted from ``z_2``; ``None`` without anti-windup)."""

    applied: Any
    zeta: Array | None


#: What the thrusters report per step, folded into metrics (:class:`auvjax.registry.Diagnostic`).
DIAGNOSTICS = (
    Diagnostic("tau_cmd_peak", "max_per_axis", units="N", long_name="peak |tau_cmd| per axis (the law's command)"),
    Diagnostic("sat_frac", "mean", long_name="fraction of steps in which some follower's command saturates"),
)


@dataclasses.dataclass(frozen=True)
class Thrusters:
    """The actuator chain of docs/model.md §16 (module docstring).

    Attributes:
      anti_windup: run the auxiliary system (``gains.anti_windup`` set).
      predictor_input: ``"applied"`` or ``"commanded"``.
    """

    anti_windup: bool = False
    predictor_input: str = "applied"
    name = "thrusters"
    DIAGNOSTICS = DIAGNOSTICS
    RECORDS = ("tau_cmd",)  # saved with the records: the law's command (tau is the applied thrust)

    def __post_init__(self) -> None:
        if self.predictor_input not in PREDICTOR_INPUTS:
            raise ValueError(f"predictor_input must be one of {PREDICTOR_INPUTS}, got {self.predictor_input!r}")

    def init(self, params: ThrusterParams, shape: tuple[int, ...], dtype: Any, dt: float) -> ThrusterState:
        zero = jnp.zeros(shape, dtype)
        lag = jnp.broadcast_to(jnp.exp(-dt / params.time_constant), shape).astype(dtype)  # T_a = 0: a = 0, no lag
        return ThrusterState(zero, zero, zero, lag)

    def _chain(self, params: ThrusterParams, state: ThrusterState, tau: Array, dt: float) -> tuple[Array, Array]:
        saturated = jnp.clip(tau, -params.tau_max, params.tau_max)
        step = params.rate_max * dt
        u = jnp.clip(saturated, state.u - step, state.u + step)
        return u, state.lag * state.tau_a + (1.0 - state.lag) * u

    def thrust(self, params: ThrusterParams, state: ThrusterState, dt: float) -> Thrust:
        """What the law sees at ``t_k`` (:class:`Thrust`)."""
        if self.predictor_input == "applied":
            applied = lambda tau: self._chain(params, state, tau, dt)[1]
        else:
            applied = lambda tau: tau
        return Thrust(applied, params.aw_on * state.zeta if self.anti_windup else None)

    def step(
        self, params: ThrusterParams, state: ThrusterState, tau: Array, dt: float, mass: Array
    ) -> tuple[ThrusterState, Array, dict]:
        """``(state at t_{k+1}, tau_a(k), diagnostics)`` for the command ``tau(k)``."""
        u, tau_a = self._chain(params, state, tau, dt)
        zeta = state.zeta
        if self.anti_windup:
            zeta = zeta + dt * (-params.k_zeta * zeta + (tau_a - tau) * (1.0 / mass))
        over = reduce_leading(jnp.abs(tau) > params.tau_max, 2, "any")
        diagnostics = {"tau_cmd_peak": jnp.abs(tau), "sat_frac": over.astype(tau.dtype), "tau_cmd": tau}
        return ThrusterState(u, tau_a, zeta, state.lag), tau_a, diagnostics


# -- the scenario's "actuators" table and gains.anti_windup (docs/model.md §16) ------------------------

#: Scenario keys of the actuators: the ``--set`` keys a scenario may gain.
SCENARIO_KEYS = (
    "actuators",
    "actuators.tau_max",
    "actuators.rate_max",
    "actuators.time_constant",
    "actuators.predictor_input",
    "gains.anti_windup",
    "gains.anti_windup.K_zeta",
    "gains.anti_windup.on",
)
#: Sweepable names -> field of :class:`ThrusterParams`.
FIELDS = {
    "actuators.tau_max": "tau_max",
    "actuators.rate_max": "rate_max",
    "actuators.time_constant": "time_constant",
    "gains.anti_windup.K_zeta": "k_zeta",
    "gains.anti_windup.on": "aw_on",
}


def uses_thrusters(data) -> bool:
    """Whether a scenario has thruster limits (an ``actuators`` table or ``gains.anti_windup``)."""
    return "actuators" in data or (isinstance(data.get("gains"), dict) and data["gains"].get("anti_windup") is not None)


def _actuators(data) -> dict:
    value = data.get("actuators")
    return value if isinstance(value, dict) else {}


def _anti_windup(data) -> dict | None:
    value = data.get("gains", {}).get("anti_windup") if isinstance(data.get("gains"), dict) else None
    return value if isinstance(value, dict) else None


def actuator_options(data) -> dict:
    """The static options of :class:`Thrusters` for a scenario."""
    return {
        "anti_windup": _anti_windup(data) is not None,
        "predictor_input": _actuators(data).get("predictor_input") or "applied",
    }


def thruster_params(data, dtype) -> ThrusterParams:
    """The :class:`ThrusterParams` of a validated scenario (``null`` limits are ``inf``)."""
    m = int(data["n_followers"])
    act, aw = _actuators(data), _anti_windup(data) or {}

    def per3(value, default: float) -> Array:
        arr = np.asarray(default if value is None else value, float)
        return jnp.asarray(np.broadcast_to(arr, (m, 3)), dtype)

    return ThrusterParams(
        tau_max=per3(act.get("tau_max"), np.inf),
        rate_max=per3(act.get("rate_max"), np.inf),
        time_constant=per3(act.get("time_constant"), 0.0),
        k_zeta=per3(aw.get("K_zeta"), 1.0),
        aw_on=jnp.asarray(float(aw.get("on", 1.0)), dtype),
    )


def value_problems(name: str, values, n_followers: int | None = None) -> list[str]:
    """Problems of the values of one actuator parameter, one line each."""
    try:
        arr = np.asarray(values, float)
    except (TypeError, ValueError):
        return [f"{name} must be numbers (got {values!r})"]
    if arr.dtype.kind != "f" or np.any(np.isnan(arr)):
        return [f"{name} must be numbers (got {values!r})"]
    if n_followers is not None and name != "gains.anti_windup.on" and arr.shape not in ((), (3,), (n_followers, 3)):
        return [f"{name} has shape {arr.shape}; expected one of {[(), (3,), (n_followers, 3)]}"]
    if name == "gains.anti_windup.on":
        if not np.all((arr == 0) | (arr == 1)):
            return [f"{name} must be 0 (off) or 1 (on) (got {arr.ravel()[:6].tolist()})"]
        return []
    if name == "actuators.time_constant":
        if np.any(arr < 0) or not np.all(np.isfinite(arr)):
            return [f"{name} must be finite and >= 0 s (0: no lag; got {arr.ravel()[:6].tolist()})"]
    elif np.any(arr <= 0):
        fix = " (null: unlimited)" if name != "gains.anti_windup.K_zeta" else " (null: anti-windup off)"
        return [f"{name} must be > 0{fix} (got {arr.ravel()[:6].tolist()})"]
    elif name == "gains.anti_windup.K_zeta" and not np.all(np.isfinite(arr)):  # 1e400 parses as inf
        return [f"{name} must be finite and > 0 (got {arr.ravel()[:6].tolist()})"]
    return []


def _type_problem(name: str, value, scalar: bool = False) -> str | None:
    """Why a JSON value of the scenario is not a number (``scalar``) or a number / list of
    numbers: strings, booleans, tables and ``null`` anywhere inside it, one line; else ``None``."""

    def numbers(v) -> bool:
        if isinstance(v, list) and not scalar:
            return all(numbers(x) for x in v)
        return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))

    if numbers(value):
        return None
    what = "a number" if scalar else "a number or a list of numbers"
    return f"{name} must be {what} (got {value!r})"


def scenario_problems(data) -> list[str]:
    """Every problem of a scenario's ``actuators`` table and ``gains.anti_windup`` (docs/model.md §16)."""
    if not uses_thrusters(data):
        return []
    m = int(data["n_followers"])
    problems: list[str] = []
    act = data.get("actuators", {})
    if not isinstance(act, dict):
        return [f"actuators must be a table (got {act!r})"]
    known = {"tau_max", "rate_max", "time_constant", "predictor_input"}
    if set(act) - known:
        problems.append(f"actuators has unknown keys {sorted(set(act) - known)}; valid: {sorted(known)}")
    for key in ("tau_max", "rate_max", "time_constant"):
        if act.get(key) is not None:
            wrong = _type_problem(f"actuators.{key}", act[key])
            problems += [wrong] if wrong else value_problems(f"actuators.{key}", act[key], m)
    if act.get("predictor_input") not in (None, *PREDICTOR_INPUTS):
        problems.append(f"actuators.predictor_input must be 'applied' or 'commanded' (got {act['predictor_input']!r})")
    aw = data.get("gains", {}).get("anti_windup")
    if aw is not None:
        if not isinstance(aw, dict) or "K_zeta" not in aw:
            problems.append(f"gains.anti_windup must be a table {{K_zeta}} or null (got {aw!r})")
        else:
            wrong = _type_problem("gains.anti_windup.K_zeta", aw["K_zeta"])
            problems += [wrong] if wrong else value_problems("gains.anti_windup.K_zeta", aw["K_zeta"], m)
            if set(aw) - {"K_zeta", "on"}:
                problems.append(f"gains.anti_windup has unknown keys {sorted(set(aw) - {'K_zeta', 'on'})}")
            if "on" in aw:  # one switch for the fleet: a number, 0 or 1
                wrong = _type_problem("gains.anti_windup.on", aw["on"], scalar=True)
                problems += (
                    [f"{wrong[:-1]}; 0: off, 1: on)"] if wrong else value_problems("gains.anti_windup.on", aw["on"])
                )
    return problems
