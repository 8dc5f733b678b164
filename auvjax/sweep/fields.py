"""Per-run values of the batchable ``Params`` fields, read from a scenario dict in NumPy.

The sweep builds its batch before JAX is initialised (``--devices`` must come first), so it
cannot call :func:`auvjax.params.params_from_scenario`; :func:`base_value` mirrors it field
by field, with the same per-run shapes (a test checks the two agree for every name in
:data:`auvjax.params.SWEEPABLE`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..comm_scenario import FIELDS as COMM_FIELDS
from ..comm_scenario import comm_params, uses_comm
from ..initial import FIELDS as INITIAL_FIELDS
from ..initial import initial_params, uses_initial
from ..quantities import table
from ..thrusters import FIELDS as THRUSTER_FIELDS
from ..thrusters import thruster_params, uses_thrusters

#: Field -> (scenario key path, shape rule): "per3" ``(M, 3)``, "per1" ``(M,)``, "raw" as stored
#: (the built-in parameters of :mod:`auvjax.quantities`).
SOURCES: dict[str, tuple[tuple[str, ...], str]] = {
    name: (tuple(entry["key"].split(".")), entry["shape"])
    for name, entry in table("parameters").items()
    if "key" in entry
}


def sources(scenario: Mapping[str, Any] | None = None) -> dict[str, tuple[tuple[str, ...], str, Any]]:
    """Field -> (scenario key path, shape rule, default): the built-in :data:`SOURCES`, the
    gains of registered laws (:func:`auvjax.registry.param_fields`) and, for a scenario whose
    ``"vehicle"`` is not the built-in one, its model fields (read by the field name)."""
    from ..registry import param_fields, vehicle

    out: dict[str, tuple[tuple[str, ...], str, Any]] = {k: (path, rule, None) for k, (path, rule) in SOURCES.items()}
    for name, f in param_fields().items():
        out.setdefault(name, (tuple(f.key.split(".")), f.shape, f.default))
    if scenario is not None and uses_comm(scenario):  # the channel's parameters, by their scenario keys
        out.update({key: (tuple(key.split(".")), "comm", None) for key in COMM_FIELDS})
    if scenario is not None and uses_thrusters(scenario):  # the thruster limits', likewise
        out.update({key: (tuple(key.split(".")), "thrusters", None) for key in THRUSTER_FIELDS})
    if scenario is not None and uses_initial(scenario):  # the random initial state's (auvjax.initial)
        out.update({key: (tuple(key.split(".")), "initial", None) for key in INITIAL_FIELDS})
    name = (scenario or {}).get("vehicle", "infante")
    if name != "infante":
        model = vehicle(name)
        out = {k: v for k, v in out.items() if not k.startswith("model.")}
        for field in model._fields:
            key = getattr(model, "SCENARIO_KEYS", {}).get(field, field)
            out[f"model.{field}"] = (("model", key), "per3", getattr(model, "DEFAULTS", {}).get(field))
    return out


def scenario_key(field: str, scenario: Mapping[str, Any] | None = None) -> str:
    """Dotted scenario key of a field (``xi_gain`` -> ``gains.xi``)."""
    return ".".join(sources(scenario)[field][0])


def base_value(scenario: Mapping[str, Any], field: str) -> np.ndarray:
    """The per-run value of ``field`` for ``scenario`` (float64; ``td_steps`` int; the graph
    ``adjacency`` as stored, ``(N, N)`` over the N followers and leaders)."""
    if field == "adjacency":
        return np.asarray(scenario["adjacency"], float)
    path, rule, default = sources(scenario)[field]
    if rule in ("comm", "thrusters", "initial"):  # as the engine reads them: comm.delay_steps (M, N), ...
        import jax

        build, names = {
            "comm": (comm_params, COMM_FIELDS),
            "thrusters": (thruster_params, THRUSTER_FIELDS),
            "initial": (initial_params, INITIAL_FIELDS),
        }[rule]
        with jax.enable_x64(True):  # host values in float64 whatever the process's x64 setting
            return np.asarray(getattr(build(scenario, np.float64), names[field]))
    node: Any = scenario
    for part in path:
        if part == "restoring":
            node = node.get(part, [0.0, 0.0, 0.0])
        elif default is not None and (not isinstance(node, Mapping) or part not in node):
            node = default
            break
        else:
            node = node[part]
    if field == "td_steps":
        return np.asarray(int(node))
    arr = np.asarray(node, float)
    m = int(scenario["n_followers"])
    if rule == "per3":
        return np.broadcast_to(arr, (m, 3)).copy()
    if rule == "per1":
        return np.broadcast_to(arr, (m,)).copy()
    return arr
