"""Communication channels: what a follower receives of its neighbours (a component; docs/model.md §7, §9, §15).

A channel is a frozen (static, hashable) dataclass, registered by name
(:func:`auvjax.registry.register_channel`) and chosen by ``RunConfig.channel``, with its own
state NamedTuple and parameters (``Params.channel``) and pure methods::

    init(params, graph, messages, key, dt) -> state          # messages m_j(0): every node's
    step(params, state, graph, messages, k, dt, key) -> (state, Neighbours, graph, diagnostics)

``messages`` (:class:`Messages`) are every node's message at ``t_k``: the followers'
``(eta_j, R(psi_j) nu_j)`` (or ``R(psi_j) nu_hat_j`` with output feedback: the law's
:meth:`message`) and the leaders' ``(phi_l, phi_l')``. The channel answers with
:class:`Neighbours`, the neighbour sums of docs/model.md §7 (z_i1, (11)) and §9 ((55)) over follower
i's held copies of those messages (a law uses its neighbours only through them), the graph
in force over step ``k`` (what the law's ``d_i`` and the containment error's ``H`` use: the
run's graph, or a switching topology's mode) and its per-step ``diagnostics`` for the
``DIAGNOSTICS`` it declares (:class:`auvjax.registry.Diagnostic`). The perfect channel here
holds every message the step it is sent, which is docs/model.md §7-10 exactly; acoustic
communication (docs/model.md §15) is :class:`auvjax.comm.CommChannel`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

from jax import Array

from .graph import Graph, follower_sum
from .layout import mix


class Messages(NamedTuple):
    """Every node's message at ``t_k`` (docs/model.md §15), earth frame.

    Attributes:
      follower_pos, follower_vel: ``(M, 3)`` ``eta_j`` and ``R(psi_j) nu_j`` (or ``R(psi_j) nu_hat_j``).
      leader_pos, leader_vel: ``(L, 3)`` ``phi_l`` and ``phi_l'``.
    """

    follower_pos: Array
    follower_vel: Array
    leader_pos: Array
    leader_vel: Array


class Neighbours(NamedTuple):
    """Follower i's weighted neighbour sums over its held messages, each ``(M, 3)``.

    Attributes:
      pos_ff, pos_fl: ``sum_j a_ij eta_j`` (followers) and ``sum_l a_il phi_l`` (leaders).
      vel_ff, vel_fl: ``sum_j a_ij R(psi_j) nu_j`` and ``sum_l a_il phi_l'``.
    """

    pos_ff: Array
    pos_fl: Array
    vel_ff: Array
    vel_fl: Array


def neighbour_sums(graph: Graph, messages: Messages) -> Neighbours:
    """The sums of :class:`Neighbours` when every follower holds every current message."""
    return Neighbours(
        follower_sum(graph, messages.follower_pos),
        mix(graph.a_fl, messages.leader_pos),
        follower_sum(graph, messages.follower_vel),
        mix(graph.a_fl, messages.leader_vel),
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
