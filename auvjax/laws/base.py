"""The one interface every containment law implements.

A law is a frozen (hashable, static) dataclass with the attributes ``name``, ``feedback``,
``observes`` (it sees positions only and estimates velocities: output feedback) and
``buffer_capacity``, optionally ``PARAMS`` (its own gains) and ``DIAGNOSTICS`` (what it
reports), see :mod:`auvjax.registry`; and three pure methods::

    message(ctrl_state, eta, nu) -> (M, 3)        # the velocity each follower sends, earth frame
    init(params, graph, eta, nu, view) -> ctrl_state
    step(params, graph, ctrl_state, eta, nu, neighbours, k, dt) -> (tau, ctrl_state, LawOutput)

``eta``/``nu`` are the plant state at ``t_k`` (a law with output feedback reads only
``eta``). A law sees its neighbours only through the communication channel
(:mod:`auvjax.channel`): ``neighbours`` (:class:`~auvjax.channel.Neighbours`) are the
weighted sums over each follower's held copies of the others' messages (positions and the
velocities ``message`` sends: ``R(psi) nu``, or ``R(psi) nu_hat`` for a law that observes);
at ``t = 0`` ``view(velocities)`` gives the same sums over the initial messages. ``step``
performs steps 2-8 and 10 of docs/model.md §10: it returns the control ``tau`` held over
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

#: ``view(follower_velocities) -> Neighbours`` at ``t = 0`` (:meth:`Law.init`).
View = Callable[[Array], Neighbours]


class LawOutput(NamedTuple):
    """What a law reports at ``t_k`` for metrics and saving (each ``(M, 3)`` unless noted).

    Attributes:
      f_hat: NN estimate ``W(t_k)^T phi``.
      nu_hat: predictor (state feedback) or observer (output feedback) velocity at ``t_k``.
      eta_hat: observer position, or ``None`` for state feedback.
      z1: surface error ``z_i1``.
      w_step_sq: ``()`` ``sum_i ||W_i(t_k) - W_i(t_{k-1})||_F^2`` for ``w_dot_l2``.
      diagnostics: ``{name: value}`` at ``t_k`` for the law's declared ``DIAGNOSTICS``
        (:class:`auvjax.registry.Diagnostic`; ``(M,)`` per follower or ``()``), or ``None``.
    """

    f_hat: Array
    nu_hat: Array
    eta_hat: Array | None
    z1: Array
    w_step_sq: Array
    diagnostics: dict[str, Array] | None = None


class Law(Protocol):
    name: str
    feedback: str
    observes: bool
    buffer_capacity: int

    def message(self, ctrl: Any, eta: Array, nu: Array) -> Array: ...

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
    ) -> tuple[Array, Any, LawOutput]: ...
