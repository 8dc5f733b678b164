"""Topologies for a sweep's ``topology`` axis: named graphs and random families (docs/model.md §2).

Nodes are numbered as in docs/model.md §1: followers ``F1..FM``, leaders ``L(M+1)..LN``. A named
topology is an adjacency matrix or an edge list ``"F1<-L6,F2; F2<-L7"`` (receiver <-
senders). A random family draws, for topology ``k``, every possible edge ``j -> i`` into a
follower ``i`` independently (probability ``p`` from a follower, ``p_leader`` from a leader)
from ``numpy.random.default_rng([seed, k])`` and redraws until Assumption 1 holds (every
follower has a directed path from some leader, hence in-degree > 0), so topology ``k`` is
the same whatever ``count`` is and the whole family is reproducible from ``seed``.

The families of large fleets are built from the scenario's start positions
(:func:`auvjax.graph_build.node_positions`) with the same generator per topology,
``numpy.random.default_rng([seed, k])``: :func:`knn_topologies` (every follower hears its
``k`` nearest nodes; the generator breaks distance ties) and :func:`geometric_topologies`
(every node within a communication range, each link kept with probability ``p``). They
enforce Assumption 1 by repair, not by redrawing (:mod:`auvjax.graph_build`), so a family of a
thousand vehicles costs one graph per topology.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..graph import unreachable_followers
from ..graph_build import geometric_adjacency, knn_adjacency, node_positions

#: Redraws allowed per topology before the edge probability is declared too small.
MAX_TRIES = 10_000


_NODE = re.compile(r"^([FL])(\d+)$")


def parse_edges(text: str, n_followers: int, n_nodes: int) -> np.ndarray:
    """Adjacency of an edge list ``"F1<-L6,F2; F2<-L7"``; raises ``ValueError`` naming the bad part."""
    a = np.zeros((n_nodes, n_nodes))

    def node(name: str) -> int:
        match = _NODE.match(name.strip().upper())
        if not match:
            raise ValueError(
                f"{name.strip()!r} is not a node name (F1..F{n_followers}, L{n_followers + 1}..L{n_nodes})"
            )
        kind, number = match.group(1), int(match.group(2))
        ok = 1 <= number <= n_followers if kind == "F" else n_followers < number <= n_nodes
        if not ok:
            raise ValueError(
                f"no node {name.strip()}: followers are F1..F{n_followers}, leaders L{n_followers + 1}..L{n_nodes}"
            )
        return number - 1

    for part in filter(str.strip, text.split(";")):
        receiver, sep, senders = part.replace("←", "<-").partition("<-")
        if not sep:
            raise ValueError(f"{part.strip()!r} is not 'RECEIVER<-SENDER,SENDER'")
        i = node(receiver)
        if i >= n_followers:
            raise ValueError(f"{receiver.strip()} is a leader; leaders hear nobody")
        for s in filter(str.strip, senders.split(",")):
            a[i, node(s)] = 1.0
    return a


def random_topologies(
    n_followers: int, n_leaders: int, count: int, seed: int, p: float, p_leader: float | None = None
) -> np.ndarray:
    """``(count, N, N)`` 0/1 adjacencies satisfying Assumption 1, reject-and-redraw (module doc)."""
    p_leader = p if p_leader is None else p_leader
    m, n = n_followers, n_followers + n_leaders
    prob = np.zeros((n, n))
    prob[:m, :m] = p
    prob[:m, m:] = p_leader
    np.fill_diagonal(prob, 0.0)
    out = np.zeros((count, n, n))
    for k in range(count):
        rng = np.random.default_rng([seed, k])
        for _ in range(MAX_TRIES):
            a = (rng.random((n, n)) < prob).astype(float)
            if not unreachable_followers(a, m):
                out[k] = a
                break
        else:
            raise ValueError(
                f"no topology satisfying Assumption 1 in {MAX_TRIES} draws with p={p}, p_leader={p_leader}: raise them"
            )
    return out


def knn_topologies(scenario: Mapping[str, Any], count: int, seed: int, k: int) -> tuple[np.ndarray, list[int]]:
    """``(count, N, N)`` k-nearest-neighbour adjacencies over the scenario's start positions
    (:func:`auvjax.graph_build.knn_adjacency`), topology ``i`` from ``default_rng([seed, i])``; and the
    links each placed by the leader and Assumption 1 rules."""
    positions, m = node_positions(scenario), int(scenario["n_followers"])
    out = [knn_adjacency(positions, m, k, np.random.default_rng([seed, i])) for i in range(count)]
    return np.stack([a for a, _ in out]), [r for _, r in out]


def geometric_topologies(
    scenario: Mapping[str, Any], count: int, seed: int, comm_range: float, p: float = 1.0
) -> tuple[np.ndarray, list[int]]:
    """``(count, N, N)`` communication-range adjacencies over the scenario's start positions
    (:func:`auvjax.graph_build.geometric_adjacency`), topology ``i`` from ``default_rng([seed, i])``;
    and the links each restored for Assumption 1. ``ValueError`` when the range is too short."""
    positions, m = node_positions(scenario), int(scenario["n_followers"])
    out = [geometric_adjacency(positions, m, comm_range, p, np.random.default_rng([seed, i])) for i in range(count)]
    return np.stack([a for a, _ in out]), [r for _, r in out]
