"""The one interface every containment law implements.

A law is a frozen (hashable, static) dataclass with the attributes ``name``, ``feedback``,
``observes`` (it sees positions only and estimates velocities: output feedback) and
``buffer_capacity``, optionally ``PARAMS`` (its own gains), ``DIAGNOSTICS`` (what it
reports), see :mod:`auvjax.registry`, and ``NN_OUTPUTS`` (which of the optional outputs it
reports: :func:`nn_outputs`); and three pure methods::

    message(ctrl_state, eta, nu) -> pytree of (M, d) arrays   # what each follower sends
    init(params, graph, eta, nu, view) -> ctrl_state
    step(params, graph, ctrl_state, eta, nu, neighbours, k, dt, thrust=None)
        -> (tau, ctrl_state, LawOutput)

``eta``/``nu`` are the plant state at ``t_k`` (a law with output feedback reads only
``eta``). A law sees its neighbours only through the communication channel
(:mod:`auvjax.channel`). Its ``message`` is any pytree whose leaves are ``(M, d)``
(``d >= 1`` numbers per follower): the state-feedback laws send
:class:`~auvjax.channel.StateMessage` ``(eta, R(psi) nu)`` (``R(psi) nu_hat`` for a law that
observes); a law whose followers exchange estimates sends those (docs/extending.md).
``neighbours`` (:class:`~auvjax.channel.Neighbours`) are, leaf by leaf, the weighted sums
``sum_j a_ij m~_ij`` over each follower's held copies of the others' messages (and the
copies themselves, ``neighbours.held``), with the leaders' ``sum_l a_il phi_l`` and
``sum_l a_il phi_l'``; at ``t = 0`` ``view(message)`` gives the same over the initial
messages. ``thrust`` is what the actuator hands the law (:mod:`auvjax.thrusters`: the
applied force and the anti-windup state), ``None`` with ideal thrusters. ``step`` performs
steps 2-8 and 10 of docs/model.md §10: it returns the control ``tau`` held over
``[t_k, t_k + dt]`` and its own state at ``t_{k+1}`` (forward Euler); the rollout
integrates the plant. ``ctrl_state`` is any pytree; the static structure (buffer size,
options) lives on the dataclass.

Shapes are per run, followers first (``(M, 3)``); a law must also accept the same arrays
with trailing batch axes (``(M, 3, B)``, shared parameters ``(..., 1)``), which is how
:func:`~auvjax.engine.run_batch` calls it: index per-run axes from the left and name the
axes of every reduction (:mod:`auvjax.layout`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

from jax import Array

from ..channel import Neighbours
from ..graph import Graph
from ..params import Params

#: ``view(message) -> Neighbours`` at ``t = 0`` (:meth:`Law.init`).
View = Callable[[Any], Neighbours]

#: The optional :class:`LawOutput` fields, in order.
OPTIONAL_OUTPUTS = ("f_hat", "w_step_sq")


class LawOutput(NamedTuple):
    """What a law reports at ``t_k`` for metrics and saving (each ``(M, 3)`` unless noted).

    Attributes:
      f_hat: the estimate of the unknown dynamics ``f`` (``W(t_k)^T phi`` for a neural law), or
        ``None`` for a law that has none (then the NN-error metrics and the ``f_hat`` record
        are absent).
      nu_hat: predictor (state feedback) or observer (output feedback) velocity at ``t_k``;
        a law with neither reports ``nu``.
      eta_hat: observer position, or ``None`` for state feedback.
      z1: surface error ``z_i1``.
      w_step_sq: ``()`` ``sum_i ||W_i(t_k) - W_i(t_{k-1})||_F^2`` for ``w_dot_l2``, or ``None``
        for a law without weights (then ``w_dot_l2`` is absent).
      diagnostics: ``{name: value}`` at ``t_k`` for the law's declared ``DIAGNOSTICS``
        (:class:`auvjax.registry.Diagnostic`; ``(M,)`` per follower or ``()``), or ``None``.

    Which of ``f_hat`` and ``w_step_sq`` a law reports is static: it says so in ``NN_OUTPUTS``
    (:func:`nn_outputs`), and the rollout refuses a step that returns others.
    """

    f_hat: Array | None = None
    nu_hat: Array | None = None
    eta_hat: Array | None = None
    z1: Array | None = None
    w_step_sq: Array | None = None
    diagnostics: dict[str, Array] | None = None


def nn_outputs(law: Any) -> tuple[str, ...]:
    """The optional outputs ``law`` reports (its ``NN_OUTPUTS``; both when it does not say:
    a neural law), in the order of :data:`OPTIONAL_OUTPUTS`."""
    declared = tuple(getattr(law, "NN_OUTPUTS", OPTIONAL_OUTPUTS))
    unknown = [name for name in declared if name not in OPTIONAL_OUTPUTS]
    if unknown:
        raise ValueError(f"law {getattr(law, 'name', law)!r}: NN_OUTPUTS may hold {OPTIONAL_OUTPUTS}, not {unknown}")
    return tuple(name for name in OPTIONAL_OUTPUTS if name in declared)


class Law(Protocol):
    name: str
    feedback: str
    observes: bool
    buffer_capacity: int

    def message(self, ctrl: Any, eta: Array, nu: Array) -> Any: ...

    def init(self, params: Params, graph: Graph, eta: Array, nu: Array, view: View) -> Any: ...

    def step(
        self,
        params: Params,
        graph: Graph,
        ctrl: Any,
        eta: Array,
        nu: Array,
        neighbours: Neighbours,
        k: Array,
        dt: float,
        thrust: Any = None,
    ) -> tuple[Array, Any, LawOutput]: ...
