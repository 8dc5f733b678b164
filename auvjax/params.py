"""The parameters pytree: every traced value of one run (gains, graph, model, ...).

``Params`` holds what a sweep may vary. Per-follower quantities are stored ``(M, 3)`` or
``(M,)`` so heterogeneous fleets and per-follower gains need no special case; a batch of
runs is the same pytree with a leading batch axis on the leaves that vary
(see :func:`batch_params`). Components add their own parameters: ``model`` is the vehicle's
coefficients (:class:`~auvjax.vehicle.Vehicle`, chosen by the scenario key ``"vehicle"``), and
``extra`` holds the gains that registered laws declare (:func:`auvjax.registry.param_fields`),
each batched and swept by its name like the built-in ones (:func:`sweepable`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .comm import CommParams
from .comm_scenario import FIELDS as COMM_FIELDS
from .comm_scenario import comm_params, uses_comm
from .graph import EdgeLists
from .initial import FIELDS as INITIAL_FIELDS
from .initial import InitialParams, initial_params, uses_initial
from .thrusters import FIELDS as THRUSTER_FIELDS
from .thrusters import ThrusterParams, thruster_params, uses_thrusters
from .vehicle import Model


@jax.tree_util.register_pytree_node_class
class Extra(Mapping):
    """``{name: array}`` of the registered laws' gains: a pytree (keys sorted) that hashes like
    a tuple, so a ``Params`` of ``in_axes`` (``None``/``0`` leaves) stays a static argument."""

    def __init__(self, items: Mapping[str, Any] = ()) -> None:
        self._items = dict(sorted(dict(items).items()))

    def __getitem__(self, name: str) -> Any:
        return self._items[name]

    def __iter__(self):
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __hash__(self) -> int:
        return hash(tuple(self._items.items()))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Extra) or tuple(self._items) != tuple(other._items):
            return False
        return all(a is b or (a is None) == (b is None) and a == b for a, b in zip(self.values(), other.values()))

    def __repr__(self) -> str:
        return f"Extra({self._items!r})"

    def tree_flatten(self):
        return tuple(self._items.values()), tuple(self._items)

    @classmethod
    def tree_unflatten(cls, keys, values):
        return cls(dict(zip(keys, values)))


class Gains(NamedTuple):
    """The containment laws' gains (the law component's parameters).

    Attributes (``M`` followers):
      k1, k2, xi_gain: ``(M, 3)`` surface, control and predictor gains (docs/model.md §7).
      Gamma, kappa, gamma_filter: ``(M,)`` update-law gain, forgetting factor, filter
        time constant.
      K1_observer, K2_observer: ``(M, 3)`` observer gains (docs/model.md §9).
      td_steps: ``()`` int, delay ``t_d = td_steps dt`` of the update law (18).
      extra: ``{name: array}``, the gains declared by registered laws (``(M, 3)`` or ``(M,)``).
    """

    k1: Array
    k2: Array
    xi_gain: Array
    Gamma: Array
    kappa: Array
    gamma_filter: Array
    K1_observer: Array
    K2_observer: Array
    td_steps: Array
    extra: Extra


class Disturbance(NamedTuple):
    """The Gauss-Markov disturbance's parameters (docs/model.md §4): rate ``c`` and stationary std ``sigma``, ``(M, 3)``."""

    rate: Array
    std: Array


class Params(NamedTuple):
    """Traced parameters of one run: the pytree of the components' parameters.

    Attributes (``M`` followers, ``N`` nodes, ``L`` leaders):
      gains: :class:`Gains`, the law's (the built-in laws share them; a registered law's
        own are in ``gains.extra``).
      adjacency: ``(N, N)`` the graph, or its :class:`~auvjax.graph.EdgeLists` (as :func:`auvjax.simulate_batch`
        passes large sparse fleets' graphs).
      model: :class:`~auvjax.vehicle.Model`, the vehicle's coefficients, each field ``(M, 3)``.
      input_weights: ``(n_hidden, 7)`` fixed NN input weights V.
      leader_offsets: ``(L, 3)`` the leaders.
      disturbance: :class:`Disturbance`.
      eta_init, nu_init: ``(M, 3)`` initial state.
      actuator, channel: the actuator's and the channel's parameters (``()`` for the ideal
        actuator and the perfect channel; :mod:`auvjax.actuator`, :mod:`auvjax.channel`).
      initial: the random initial state's and the predictor start's parameters
        (:class:`~auvjax.initial.InitialParams`; ``()``: the scenario's state, as given).

    The gains also read by their short names (``params.k1`` is ``params.gains.k1``), as sweep
    files, tune and :func:`get_field` name them.
    """

    gains: Gains
    adjacency: Array
    model: Model
    input_weights: Array
    leader_offsets: Array
    disturbance: Disturbance
    eta_init: Array
    nu_init: Array
    actuator: Any = ()
    channel: Any = ()
    initial: Any = ()

    k1 = property(lambda self: self.gains.k1)
    k2 = property(lambda self: self.gains.k2)
    xi_gain = property(lambda self: self.gains.xi_gain)
    Gamma = property(lambda self: self.gains.Gamma)
    kappa = property(lambda self: self.gains.kappa)
    gamma_filter = property(lambda self: self.gains.gamma_filter)
    K1_observer = property(lambda self: self.gains.K1_observer)
    K2_observer = property(lambda self: self.gains.K2_observer)
    td_steps = property(lambda self: self.gains.td_steps)
    extra = property(lambda self: self.gains.extra)


#: Where each short name lives in ``Params`` (the names sweep files, tune and the store use).
_PATHS: dict[str, tuple[str, ...]] = {
    **{name: ("gains", name) for name in Gains._fields if name != "extra"},
    "dist_rate": ("disturbance", "rate"),
    "dist_std": ("disturbance", "std"),
    "adjacency": ("adjacency",),
    "leader_offsets": ("leader_offsets",),
    "eta_init": ("eta_init",),
    "nu_init": ("nu_init",),
    **{name: ("channel", field) for name, field in COMM_FIELDS.items()},
    **{name: ("actuator", field) for name, field in THRUSTER_FIELDS.items()},
    **{name: ("initial", field) for name, field in INITIAL_FIELDS.items()},
}
#: Per-run shape of each field relative to the fleet size, for batching.
_VECTOR3 = ("k1", "k2", "xi_gain", "K1_observer", "K2_observer", "dist_rate", "dist_std", "eta_init", "nu_init")
_SCALAR_PER_FOLLOWER = ("Gamma", "kappa", "gamma_filter")
#: Fields of ``Params`` (and of the built-in vehicle's model) a batch may vary; with the
#: gains of registered laws and another vehicle's coefficients, see :func:`sweepable`.
SWEEPABLE = (
    _VECTOR3
    + _SCALAR_PER_FOLLOWER
    + ("td_steps", "adjacency", "leader_offsets")
    + tuple(f"model.{f}" for f in Model._fields)
)


def _get_key(data: Mapping[str, Any], key: str, default: Any) -> Any:
    node: Any = data
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return default
        node = node[part]
    return node


def _default_if_null(value: Any, default: Any) -> Any:
    """A law's gain from the scenario: ``null`` means its default (e.g. no rate limit)."""
    return default if value is None else value


def params_from_scenario(data: Mapping[str, Any], dtype: Any = jnp.float32) -> Params:
    """Build one run's ``Params`` from a validated scenario dict (``paper.json`` keys)."""
    from .registry import param_fields, vehicle

    m = int(data["n_followers"])
    g = data["gains"]
    dist = data["disturbance"]

    def per3(x: Any) -> Array:
        return jnp.asarray(np.broadcast_to(np.asarray(x, float), (m, 3)), dtype)

    def per1(x: Any) -> Array:
        return jnp.asarray(np.broadcast_to(np.asarray(x, float), (m,)), dtype)

    extra = Extra(
        {
            name: (per3 if f.shape == "per3" else per1)(_default_if_null(_get_key(data, f.key, f.default), f.default))
            for name, f in param_fields().items()
        }
    )
    gains = Gains(
        k1=per3(g["k1"]),
        k2=per3(g["k2"]),
        xi_gain=per3(g["xi"]),
        Gamma=per1(g["Gamma"]),
        kappa=per1(g["kappa"]),
        gamma_filter=per1(g["gamma_filter"]),
        K1_observer=per3(g["K1_observer"]),
        K2_observer=per3(g["K2_observer"]),
        td_steps=jnp.asarray(int(g["td_steps"]), jnp.int32),
        extra=extra,
    )
    return Params(
        gains=gains,
        adjacency=jnp.asarray(data["adjacency"], dtype),
        model=vehicle(data.get("vehicle", "infante")).from_scenario(data, m, dtype),
        input_weights=jnp.asarray(data["nn"]["input_weights"], dtype),
        leader_offsets=jnp.asarray(data["leaders"]["offsets"], dtype),
        disturbance=Disturbance(per3(dist["rate_c"]), per3(dist["stationary_std"])),
        eta_init=per3(data["initial"]["eta"]),
        nu_init=per3(data["initial"]["nu"]),
        actuator=thruster_params(data, dtype) if uses_thrusters(data) else (),
        channel=comm_params(data, dtype) if uses_comm(data) else (),
        initial=initial_params(data, dtype) if uses_initial(data) else (),
    )


def sweepable(params: Params | None = None) -> tuple[str, ...]:
    """Names a batch may vary: the built-in fields, the model's (``model.<field>`` of the
    vehicle in ``params``), the registered laws' gains and, with the channel of docs/model.md §15 and the
    thruster limits of docs/model.md §16 and the random initial state (:mod:`auvjax.initial`), their
    parameters (by their scenario keys, ``comm.delay_steps``, ``actuators.tau_max``,
    ``initial.offset_scale``)."""
    from .registry import param_fields

    model = ("model." + f for f in params.model._fields) if params is not None else ()
    names = [n for n in SWEEPABLE if not n.startswith("model.") or params is None]
    comm = list(COMM_FIELDS) if params is not None and isinstance(params.channel, CommParams) else []
    limits = list(THRUSTER_FIELDS) if params is not None and isinstance(params.actuator, ThrusterParams) else []
    initial = list(INITIAL_FIELDS) if params is not None and isinstance(params.initial, InitialParams) else []
    return tuple(dict.fromkeys([*names, *model, *sorted(param_fields()), *comm, *limits, *initial]))


def _path(params: Params, name: str) -> tuple[str, ...]:
    if name.startswith("model."):
        return ("model", name[len("model.") :])
    if name in params.gains.extra:
        return ("gains", "extra", name)
    if name not in _PATHS:
        raise ValueError(f"unknown parameter {name!r}: choose one of {list(sweepable(params))}")
    return _PATHS[name]


def _node_get(node: Any, part: str) -> Any:
    return node[part] if isinstance(node, Extra) else getattr(node, part)


def _node_set(node: Any, part: str, value: Any) -> Any:
    return Extra({**node, part: value}) if isinstance(node, Extra) else node._replace(**{part: value})


def get_field(params: Params, name: str) -> Array:
    """The field ``name`` of :func:`sweepable` (``k1``, ``model.mass``, a registered law's gain)."""
    node: Any = params
    for part in _path(params, name):
        node = _node_get(node, part)
    return node


def replace_fields(params: Params, **values: Array) -> Params:
    """``params`` with the named fields of :func:`sweepable` replaced."""

    def put(node: Any, path: tuple[str, ...], value: Any) -> Any:
        if not path:
            return value
        return _node_set(node, path[0], put(_node_get(node, path[0]), path[1:], value))

    for name, value in values.items():
        params = put(params, _path(params, name), value)
    return params


_get = get_field


def _replace(params: Params, name: str, value: Array) -> Params:
    return replace_fields(params, **{name: value})


def _edge_lists_size(lists: EdgeLists, params: Params) -> int:
    """The batch size of per-run :class:`~auvjax.graph.EdgeLists`, checked against ``params``' fleet."""
    m, n_leaders = params.eta_init.shape[0], params.leader_offsets.shape[0]
    b = int(np.shape(lists.degree)[0]) if np.ndim(lists.degree) == 2 else None
    k = np.shape(lists.ff_index)[-1]
    want = {"a_fl": (b, m, n_leaders), "degree": (b, m), "hull_weights": (b, m, n_leaders)}
    want |= {"ff_index": (b, m, k), "ff_weight": (b, m, k)}
    bad = [f"{name} {np.shape(x)}" for name, x in lists._asdict().items() if np.shape(x) != want[name]]
    if b is None or bad:
        got = f"no batch axis (degree {np.shape(lists.degree)})" if b is None else ", ".join(bad)
        raise ValueError(
            f"batch override 'adjacency' as edge lists needs a leading batch axis and {m} followers, "
            f"{n_leaders} leaders: got {got}"
        )
    return b


def batch_params(params: Params, overrides: Mapping[str, Any]) -> tuple[Params, Params, int]:
    """Give the fields named in ``overrides`` a leading batch axis.

    Each override is an array whose first axis is the batch; the rest broadcasts to the
    field's per-run shape (a gain may be given ``(B,)``, ``(B, 3)`` or ``(B, M, 3)``).
    Returns ``(batched_params, in_axes, batch_size)`` where ``in_axes`` is the matching
    ``vmap`` spec (0 where batched, ``None`` elsewhere).
    """
    names = sweepable(params)
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise ValueError(f"cannot batch over {unknown}: batchable fields are {list(names)}")
    from .initial import value_problems as initial_problems

    bounds = [p for name in set(overrides) & set(INITIAL_FIELDS) for p in initial_problems(name, overrides[name])]
    if bounds:  # the random initial state's bounds (auvjax.initial)
        raise ValueError("; ".join(bounds))
    lists = overrides.get("adjacency")
    if isinstance(lists, EdgeLists):  # a batch's graphs as edge lists (auvjax.graph.edge_lists)
        overrides = {k: v for k, v in overrides.items() if k != "adjacency"}
    sizes = {name: np.shape(v)[0] if np.ndim(v) else None for name, v in overrides.items()}
    if isinstance(lists, EdgeLists):
        sizes["adjacency"] = _edge_lists_size(lists, params)
    if any(s is None for s in sizes.values()):
        bad = [n for n, s in sizes.items() if s is None]
        raise ValueError(f"batch overrides {bad} need a leading batch axis (got scalars)")
    distinct = set(sizes.values())
    if len(distinct) > 1:
        raise ValueError(f"batch overrides disagree on the batch size: {sizes}")
    batch = distinct.pop() if distinct else 1
    in_axes = jax.tree.map(lambda _: None, params)
    out = params
    if isinstance(lists, EdgeLists):
        dtype = params.eta_init.dtype
        cast = [jnp.asarray(x, jnp.int32 if name == "ff_index" else dtype) for name, x in lists._asdict().items()]
        out = out._replace(adjacency=EdgeLists(*cast))
        in_axes = in_axes._replace(adjacency=EdgeLists(*(0,) * len(lists)))
    for name, value in overrides.items():
        base = _get(params, name)
        value = np.asarray(value)
        if value.ndim == 2 and base.ndim == 2 and value.shape[1] == base.shape[0] != base.shape[1]:
            value = value[:, :, None]  # (B, M) given for an (M, 3) field: one value per follower
        rest = value.shape[1:]
        try:
            if len(rest) > base.ndim:
                raise ValueError
            aligned = value.reshape((batch,) + (1,) * (base.ndim - len(rest)) + rest)
            arr = np.broadcast_to(aligned, (batch,) + base.shape)
        except ValueError as exc:
            raise ValueError(
                f"batch override {name!r} of shape {value.shape} does not broadcast to (B,) + {base.shape}"
            ) from exc
        out = _replace(out, name, jnp.asarray(arr, base.dtype))
        in_axes = _replace(in_axes, name, 0)
    return out, in_axes, batch
