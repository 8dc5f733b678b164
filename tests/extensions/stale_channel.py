"""A test-only channel, defined outside auvjax as a user would: every follower keeps the
messages of t = 0 for ever (a fleet whose links all fail after the first exchange).

Its state is the neighbour sums over the initial messages; it has no parameters.
"""

from __future__ import annotations

import dataclasses

from auvjax.channel import neighbour_sums
from auvjax.registry import register_channel


@dataclasses.dataclass(frozen=True)
class StaleChannel:
    name = "stale"

    def init(self, params, graph, messages, key, dt):
        return neighbour_sums(graph, messages)

    def step(self, params, state, graph, messages, k, dt, key):
        return state, state, graph, {}


def register() -> None:
    register_channel("stale", StaleChannel)
