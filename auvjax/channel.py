"""Communication channels: what a follower receives of its neighbours (a component; docs/model.md §7, §9, §15).

A channel is a frozen (static, hashable) dataclass, registered by name
(:func:`auvjax.registry.register_channel`) and chosen by ``RunConfig.channel``, with its own
state NamedTuple and parameters (``Params.channel``) and pure methods::

    init(params, graph, messages, key, dt) -> state          # messages m_j(0): every node's
    step(params, state, graph, messages, k, dt, key) -> (state, Neighbours, graph, diagnostics)

``messages`` (:class:`Messages`) are every node's message at ``t_k``: the followers' (the
pytree the law's ``message`` returns, every leaf ``(M, d)``: the state-feedback laws send
:class:`StateMessage` ``(eta_j, R(psi_j) nu_j)``, or ``R(psi_j) nu_hat_j`` with output
feedback) and the leaders' ``(phi_l, phi_l')``. The channel answers with
:class:`Neighbours`, the weighted neighbour sums of each leaf over follower i's held copies
of those messages (docs/model.md §7 (z_i1, (11)) and §9 ((55)) for a state message), the held
copies themselves (for a law that needs more than sums), the graph
in force over step ``k`` (what the law's ``d_i`` and the containment error's ``H`` use: the
run's graph, or a switching topology's mode) and its per-step ``diagnostics`` for the
``DIAGNOSTICS`` it declares (:class:`auvjax.registry.Diagnostic`). The perfect channel here
holds every message the step it is sent, which is docs/model.md §7-10 exactly; acoustic
communication (docs/model.md §15) is :class:`auvjax.comm.CommChannel`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax import Array

from .graph import Graph, follower_sum
from .layout import mix


class StateMessage(NamedTuple):
    """What a state-feedback follower sends (docs/model.md §15): ``(eta_j, R(psi_j) nu_j)``, each ``(M, 3)``
    (``R(psi_j) nu_hat_j`` with output feedback)."""

    pos: Array
    vel: Array


class Messages(NamedTuple):
    """Every node's message at ``t_k`` (docs/model.md §15), earth frame.

    Attributes:
      follower: the followers' messages, the pytree the law's ``message`` returns: every leaf
        is ``(M, d)`` per run (``d >= 1`` numbers per follower, trailing batch axes allowed),
        e.g. :class:`StateMessage`.
      leader_pos, leader_vel: ``(L, 3)`` ``phi_l`` and ``phi_l'``.
      follower_pos: ``(M, 3)`` the followers' true ``eta_j`` at sending (what acoustic delays
        are computed from, whatever the message holds).
    """

    follower: Any
    leader_pos: Array
    leader_vel: Array
    follower_pos: Array


class Neighbours(NamedTuple):
    """Follower i's weighted neighbour sums over its held messages.

    Attributes:
      ff: ``sum_j a_ij m~_ij`` over the follower neighbours, leaf by leaf: the pytree of the
        law's message, each leaf ``(M, d)`` (for :class:`StateMessage`, ``sum_j a_ij eta_j``
        and ``sum_j a_ij R(psi_j) nu_j``).
      pos_fl, vel_fl: ``(M, 3)`` ``sum_l a_il phi_l`` and ``sum_l a_il phi_l'`` (leaders).
      held: the held copies ``m~_ij`` themselves, leaf by leaf ``(M, M, d)`` (follower i's copy
        of follower j's message; weight them with ``graph.a_ff``), for a law that needs more
        than the sums. Unused, it costs nothing: XLA drops it.
    """

    ff: Any
    pos_fl: Array
    vel_fl: Array
    held: Any = None

    @property
    def pos_ff(self) -> Array:
        """``sum_j a_ij eta_j`` of a :class:`StateMessage`."""
        return self.ff.pos

    @property
    def vel_ff(self) -> Array:
        """``sum_j a_ij R(psi_j) nu_j`` (or ``R(psi_j) nu_hat_j``) of a :class:`StateMessage`."""
        return self.ff.vel


def neighbour_sums(graph: Graph, messages: Messages) -> Neighbours:
    """The sums of :class:`Neighbours` when every follower holds every current message."""
    m = messages.follower_pos.shape[0]
    return Neighbours(
        jax.tree.map(lambda x: follower_sum(graph, x), messages.follower),
        mix(graph.a_fl, messages.leader_pos),
        mix(graph.a_fl, messages.leader_vel),
        jax.tree.map(lambda x: jnp.broadcast_to(x[None], (m,) + x.shape), messages.follower),
    )


class NoState(NamedTuple):
    """The state of a channel that keeps none."""


@dataclasses.dataclass(frozen=True)
class PerfectChannel:
    """Every message arrives the step it is sent, every step (docs/model.md §7-10; §15's defaults)."""

    name = "perfect"

    def init(self, params: Any, graph: Graph, messages: Messages, key: Array, dt: float) -> NoState:
        return NoState()

    def step(
        self, params: Any, state: NoState, graph: Graph, messages: Messages, k: Array, dt: float, key: Array
    ) -> tuple[NoState, Neighbours, Graph, dict]:
        return state, neighbour_sums(graph, messages), graph, {}
