"""The scenario's ``comm`` and ``switching`` tables of the acoustic channel (docs/model.md §15):
their keys, their checks (every problem in one list) and what the channel is built from
(:func:`channel_options`, static; :func:`comm_params`, traced). The kernel is
:mod:`auvjax.comm`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .comm import LOSS_MODELS, SWITCHING, CommParams, capacity_for

#: Scenario keys of the channel: the ``--set`` keys a scenario may gain.
SCENARIO_KEYS = (
    "comm",
    "comm.period_steps",
    "comm.delay_steps",
    "comm.max_delay_steps",
    "comm.trigger",
    "comm.trigger.c0",
    "comm.trigger.c1",
    "comm.trigger.c2",
    "comm.loss",
    "comm.loss.model",
    "comm.loss.p",
    "comm.loss.p_gb",
    "comm.loss.p_bg",
    "comm.loss.loss_good",
    "comm.loss.loss_bad",
    "comm.acoustic",
    "comm.acoustic.sound_speed",
    "comm.acoustic.base_delay_s",
    "switching",
    "switching.modes",
    "switching.dwell_s",
    "switching.kind",
)
#: Sweepable names (the scenario keys) -> field of :class:`CommParams`.
FIELDS = {
    "comm.period_steps": "period",
    "comm.delay_steps": "delay",
    "comm.loss.p": "loss_p",
    "comm.loss.p_gb": "p_gb",
    "comm.loss.p_bg": "p_bg",
    "comm.loss.loss_good": "loss_good",
    "comm.loss.loss_bad": "loss_bad",
    "comm.trigger.c0": "c0",
    "comm.trigger.c1": "c1",
    "comm.trigger.c2": "c2",
    "comm.acoustic.sound_speed": "sound_speed",
    "comm.acoustic.base_delay_s": "base_delay",
    "switching.dwell_s": "dwell",
}
PROBABILITIES = ("comm.loss.p", "comm.loss.p_gb", "comm.loss.p_bg", "comm.loss.loss_good", "comm.loss.loss_bad")
NONNEGATIVE = ("comm.trigger.c0", "comm.trigger.c1", "comm.trigger.c2", "comm.acoustic.base_delay_s")
POSITIVE = ("comm.acoustic.sound_speed", "switching.dwell_s")


def uses_comm(data) -> bool:
    """Whether a scenario switches the channel of docs/model.md §15 on (it has ``comm`` or ``switching``)."""
    return "comm" in data or "switching" in data


def _table(data, key: str) -> dict:
    value = data.get(key)
    return value if isinstance(value, dict) else {}


def _sub(comm: dict, key: str) -> dict:
    value = comm.get(key)
    return value if isinstance(value, dict) else {}


def max_delay_steps(data) -> int:
    """The static delay bound: ``comm.max_delay_steps``, else the largest ``comm.delay_steps``."""
    comm = _table(data, "comm")
    if comm.get("max_delay_steps") is not None:
        return int(comm["max_delay_steps"])
    return int(np.max(np.asarray(comm.get("delay_steps", 0)))) if not comm.get("acoustic") else 0


def channel_options(data, min_period: int | None = None) -> dict:
    """The static options of :class:`CommChannel` for a scenario (``min_period``: the least
    period over a batch, when it sweeps ``comm.period_steps``)."""
    comm = _table(data, "comm")
    loss = _sub(comm, "loss")
    periods = np.asarray(comm.get("period_steps", 1))
    low = int(np.min(periods)) if min_period is None else int(min_period)
    delay = max_delay_steps(data)
    return {
        "capacity": capacity_for(delay, low),
        "max_delay": delay,
        "trigger": bool(comm.get("trigger")),
        "loss": str(loss.get("model", "none")) if loss else "none",
        "acoustic": bool(comm.get("acoustic")),
        "switching": str(_table(data, "switching").get("kind", "periodic")) if "switching" in data else "none",
    }


def comm_params(data, dtype) -> CommParams:
    """The channel's :class:`CommParams` of a validated scenario (defaults: docs/model.md §15)."""
    m, n = int(data["n_followers"]), int(data["n_followers"]) + int(data["n_leaders"])
    comm, switching = _table(data, "comm"), _table(data, "switching")
    loss, trigger, acoustic = _sub(comm, "loss"), _sub(comm, "trigger"), _sub(comm, "acoustic")

    def edges(value) -> np.ndarray:
        arr = np.asarray(value, float)
        return np.broadcast_to(arr, (n, n))[:m] if arr.ndim else np.full((m, n), float(arr))

    scalar = lambda table, key, default: jnp.asarray(float(table.get(key, default)), dtype)
    modes = switching.get("modes") or [data["adjacency"]]
    dwell = np.broadcast_to(np.asarray(switching.get("dwell_s", np.inf), float), (len(modes),))
    return CommParams(
        period=jnp.asarray(np.broadcast_to(np.asarray(comm.get("period_steps", 1)), (n,)), jnp.int32),
        delay=jnp.asarray(edges(comm.get("delay_steps", 0)), jnp.int32),
        loss_p=jnp.asarray(edges(loss.get("p", 0.0)), dtype),
        p_gb=scalar(loss, "p_gb", 0.0),
        p_bg=scalar(loss, "p_bg", 1.0),
        loss_good=scalar(loss, "loss_good", 0.0),
        loss_bad=scalar(loss, "loss_bad", 1.0),
        c0=scalar(trigger, "c0", 0.0),
        c1=scalar(trigger, "c1", 0.0),
        c2=scalar(trigger, "c2", 0.0),
        sound_speed=scalar(acoustic, "sound_speed", 1500.0),
        base_delay=scalar(acoustic, "base_delay_s", 0.0),
        modes=jnp.asarray(np.asarray(modes, float), dtype),
        dwell=jnp.asarray(dwell, dtype),
    )


def _numbers(value) -> np.ndarray | None:
    try:
        arr = np.asarray(value, float)
    except (TypeError, ValueError):
        return None
    return arr if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) else None


def value_problems(name: str, values, max_delay: int | None) -> list[str]:
    """Problems of the values of one channel parameter (a scenario's or a batch's), one line each,
    quoting the offending values (``max_delay``: the bound of the delays; ``None``: no bound given)."""
    arr = _numbers(values)
    if arr is None:
        return [f"{name} must be finite numbers (got {values!r})"]

    def bad(mask) -> list:  # the offending values, not the first entries of a broadcast matrix
        values = sorted(set(np.asarray(arr)[np.broadcast_to(mask, arr.shape)].ravel().tolist()))[:6]
        return [int(v) if float(v).is_integer() else v for v in values]

    if name in ("comm.period_steps", "comm.delay_steps") and np.any(arr != np.round(arr)):
        return [f"{name} must be integers (got {bad(arr != np.round(arr))})"]
    if name == "comm.period_steps" and np.any(arr < 1):
        return [f"{name} must be >= 1 (got {bad(arr < 1)}): a node sends at most once a step"]
    if name == "comm.delay_steps" and np.any(arr < 0):
        return [f"{name} must be >= 0 steps (got {bad(arr < 0)})"]
    if name == "comm.delay_steps" and max_delay is not None and np.any(arr > max_delay):
        fix = "raise comm.max_delay_steps (the buffer capacity) or shorten the delays"
        return [f"{name} must lie in [0, comm.max_delay_steps = {max_delay}] (got {bad(arr > max_delay)}); {fix}"]
    if name in PROBABILITIES and np.any((arr < 0) | (arr > 1)):
        return [f"{name} must be probabilities in [0, 1] (got {bad((arr < 0) | (arr > 1))})"]
    if name in NONNEGATIVE and np.any(arr < 0):
        return [f"{name} must be >= 0 (got {bad(arr < 0)})"]
    if name in POSITIVE and np.any(arr <= 0):
        return [f"{name} must be > 0 (got {bad(arr <= 0)})"]
    return []


def scenario_problems(data, graph_problems) -> list[str]:
    """Every problem of a scenario's ``comm`` and ``switching`` tables (docs/model.md §15), one line each.

    ``graph_problems(adjacency, label)`` lists an adjacency's problems (Assumption 1), so every
    switching mode is checked like the fixed adjacency, naming the mode and the follower.
    """
    if not uses_comm(data):
        return []
    problems: list[str] = []
    m, n = int(data["n_followers"]), int(data["n_followers"]) + int(data["n_leaders"])
    comm = data.get("comm", {})
    if not isinstance(comm, dict):
        return [f"comm must be a table (got {comm!r})"]
    known = {"period_steps", "delay_steps", "max_delay_steps", "trigger", "loss", "acoustic"}
    if set(comm) - known:
        problems.append(f"comm has unknown keys {sorted(set(comm) - known)}; valid: {sorted(known)}")
    max_delay = comm.get("max_delay_steps")
    if max_delay is not None and (not isinstance(max_delay, int) or isinstance(max_delay, bool) or max_delay < 0):
        problems.append(f"comm.max_delay_steps must be an integer >= 0 (got {max_delay!r})")
        max_delay = None
    if comm.get("acoustic") and max_delay is None:
        problems.append(
            "comm.acoustic needs comm.max_delay_steps (the static buffer capacity; longer delays are clipped)"
        )
    bound = max_delay  # None: the delays set the buffer
    shapes = {"comm.period_steps": [(), (n,)], "comm.delay_steps": [(), (n, n)], "comm.loss.p": [(), (n, n)]}
    for key, table_key in (("comm.period_steps", "period_steps"), ("comm.delay_steps", "delay_steps")):
        if table_key in comm:
            problems += _shape_and_values(key, comm[table_key], shapes[key], bound)
    for table_key, allowed in (
        ("trigger", {"c0", "c1", "c2"}),
        ("loss", {"model", "p", "p_gb", "p_bg", "loss_good", "loss_bad"}),
        ("acoustic", {"sound_speed", "base_delay_s"}),
    ):
        sub = comm.get(table_key)
        if sub is None:
            continue
        if not isinstance(sub, dict):
            problems.append(f"comm.{table_key} must be a table with keys {sorted(allowed)} or null (got {sub!r})")
            continue
        if set(sub) - allowed:
            problems.append(f"comm.{table_key} has unknown keys {sorted(set(sub) - allowed)}; valid: {sorted(allowed)}")
        for key, value in sub.items():
            if key != "model" and key in allowed:
                name = f"comm.{table_key}.{key}"
                problems += _shape_and_values(name, value, shapes.get(name, [()]), bound)
    loss = comm.get("loss")
    if isinstance(loss, dict) and loss.get("model", "bernoulli") not in LOSS_MODELS[1:]:
        problems.append(f"comm.loss.model must be one of {list(LOSS_MODELS[1:])} (got {loss.get('model')!r})")
    if isinstance(loss, dict) and "model" not in loss:
        problems.append(
            'comm.loss needs a model: "bernoulli" (with p) or "gilbert_elliott" (p_gb, p_bg, loss_good, loss_bad)'
        )
    elif isinstance(loss, dict) and loss["model"] in LOSS_MODELS[1:]:  # every parameter of the model, no other's
        need = {"bernoulli": ("p",), "gilbert_elliott": ("p_gb", "p_bg", "loss_good", "loss_bad")}[loss["model"]]
        missing = [k for k in need if k not in loss]
        foreign = sorted(set(loss) - {"model", *need})
        if missing:
            problems.append(
                f"comm.loss.model = {loss['model']!r} needs {', '.join(need)} (missing {', '.join(missing)}): "
                "give every one (no silent defaults)"
            )
        if foreign:
            problems.append(f"comm.loss: {foreign} are not parameters of the {loss['model']!r} model; drop them")
    if isinstance(comm.get("acoustic"), dict) and "sound_speed" not in comm["acoustic"]:
        problems.append("comm.acoustic needs sound_speed (m/s, about 1500 in sea water)")
    if "switching" in data:
        problems += _switching_problems(data["switching"], m, n, graph_problems)
    return problems


def _shape_and_values(name: str, value, shapes: list, bound: int) -> list[str]:
    arr = _numbers(value)
    if arr is None:
        return [f"{name} must be a number or a list of numbers (got {value!r})"]
    if arr.shape not in shapes:
        return [f"{name} has shape {arr.shape}; expected one of {shapes}"]
    return value_problems(name, arr, bound)


def _switching_problems(switching, m: int, n: int, graph_problems) -> list[str]:
    if not isinstance(switching, dict):
        return [f"switching must be a table {{modes, dwell_s, kind}} (got {switching!r})"]
    problems = []
    unknown = set(switching) - {"modes", "dwell_s", "kind"}
    if unknown:
        problems.append(f"switching has unknown keys {sorted(unknown)}; valid: ['dwell_s', 'kind', 'modes']")
    if switching.get("kind", "periodic") not in SWITCHING[1:]:
        problems.append(f"switching.kind must be 'periodic' or 'markov' (got {switching.get('kind')!r})")
    modes = switching.get("modes")
    if not isinstance(modes, list) or not modes:
        return problems + ["switching.modes must be a non-empty list of adjacency matrices"]
    for c, mode in enumerate(modes):
        arr = _numbers(mode)
        if arr is None or arr.shape != (n, n):
            problems.append(f"switching mode {c + 1} must be a ({n}, {n}) adjacency of finite numbers")
            continue
        problems += graph_problems(arr, f"switching mode {c + 1}")
    dwell = switching.get("dwell_s", _MISSING)
    arr = _numbers(dwell) if dwell is not _MISSING else None
    if arr is None or arr.shape not in ((), (len(modes),)):
        problems.append(f"switching.dwell_s must be a number or {len(modes)} numbers (seconds), one per mode")
    else:
        problems += value_problems("switching.dwell_s", arr, 0)
    return problems


_MISSING = object()
