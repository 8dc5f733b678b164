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

#: Field -> (scenario key path, shape rule): "per3" ``(M, 3)``, "per1" ``(M,)``, "raw" as stored.
SOURCES: dict[str, tuple[tuple[str, ...], str]] = {
    "k1": (("gains", "k1"), "per3"),
    "k2": (("gains", "k2"), "per3"),
    "xi_gain": (("gains", "xi"), "per3"),
    "K1_observer": (("gains", "K1_observer"), "per3"),
    "K2_observer": (("gains", "K2_observer"), "per3"),
    "Gamma": (("gains", "Gamma"), "per1"),
    "kappa": (("gains", "kappa"), "per1"),
    "gamma_filter": (("gains", "gamma_filter"), "per1"),
    "td_steps": (("gains", "td_steps"), "raw"),
    "adjacency": (("adjacency",), "raw"),
    "leader_offsets": (("leaders", "offsets"), "raw"),
    "dist_rate": (("disturbance", "rate_c"), "per3"),
    "dist_std": (("disturbance", "stationary_std"), "per3"),
    "eta_init": (("initial", "eta"), "per3"),
    "nu_init": (("initial", "nu"), "per3"),
    "model.mass": (("model", "m"), "per3"),
    "model.damping_linear": (("model", "damping_linear"), "per3"),
    "model.damping_quadratic": (("model", "damping_quadratic"), "per3"),
    "model.restoring": (("model", "restoring"), "per3"),
}


def sources(scenario: Mapping[str, Any] | None = None) -> dict[str, tuple[tuple[str, ...], str, Any]]:
    """Field -> (scenario key path, shape rule, default): the built-in :data:`SOURCES`, the
    gains of registered laws (:func:`auvjax.registry.param_fields`) and, for a scenario whose
    ``"vehicle"`` is not the built-in one, its model fields (read by the field name)."""
    from ..registry import param_fields, vehicle

    out: dict[str, tuple[tuple[str, ...], str, Any]] = {k: (path, rule, None) for k, (path, rule) in SOURCES.items()}
    for name, f in param_fields().items():
        out.setdefault(name, (tuple(f.key.split(".")), f.shape, f.default))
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
    """The per-run value of ``field`` for ``scenario`` (float64; ``td_steps`` int)."""
    path, rule, default = sources(scenario)[field]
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
