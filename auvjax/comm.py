"""Acoustic communication: delays, low rates, lost packets, event triggers, switching topologies (docs/model.md §15).

The channel component (:mod:`auvjax.channel`) that holds, for every follower ``i`` and
every other node ``j``, a copy ``m~_ij`` of ``j``'s message (a row of numbers: a follower's
is its law's message flattened, ``(eta_j, eta_j')`` for the state-feedback laws; a leader's
is ``(phi_l, phi_l')``), and answers the law with the neighbour sums over those copies.
Per step ``k``, in this order:

1. **mode** (switching topologies): the mode in force over step ``k`` (periodic cycling with
   dwell times rounded to whole steps, or Markov with exponential dwell times and a jump to
   a uniformly chosen other mode); its graph (``d_i``, ``a_ij``, ``H``) is what the law and
   ``e_i`` use;
2. **transmit**: node ``j`` sends at steps that are multiples of its period ``P_j``; with a
   trigger a follower sends at such a step only if
   ``||m_j(k) - m_j(s_last)|| >= c0 + c1 exp(-c2 t_k)`` (over the whole row) (step 0 always sends);
3. **delay** of each (edge, transmission): the constant ``d_ij``, or acoustic
   ``ceil((||p_i - p_j||_xy / c + base) / dt)`` from the true positions at sending, clipped to
   ``max_delay_steps`` (counted); **loss**: Bernoulli ``p_ij`` or a per-edge Gilbert-Elliott
   chain (the transmission is lost with the loss probability of the chain's state, then the
   chain moves: good -> bad with ``p_gb``, bad -> good with ``p_bg``; it starts good);
4. **arrive and hold**: a message sent at ``s`` reaches ``i`` at ``s + d_ij`` and replaces
   the held copy if it was sent later than that copy (so with no delay it is used the step
   it is sent); before the first arrival ``i`` holds ``m_j(0)``.

Randomness is :func:`auvjax.disturbance.stream_uniforms` of the run's key (stream
:data:`STREAM`), independent of the disturbance's. Transmitted messages wait in a ring of
``capacity`` slots per sender (slot ``(s // P_j) mod capacity``), which holds every message
still in flight when ``capacity >= max_delay_steps // min(P) + 1`` (:func:`capacity_for`):
a sender with period ``P`` has at most that many transmissions in any ``max_delay + 1``
consecutive steps. Every numeric parameter is traced (:class:`CommParams`); only the ring
size and the options (trigger, loss model, acoustic delays, switching kind) are static.

Shapes are per run (``M`` followers, ``N = M + L`` nodes, ``K`` modes), with optional
trailing batch axes (:mod:`auvjax.layout`); the step index ``k`` is shared. The scenario's
``comm`` and ``switching`` tables (their keys, checks and the parameters read from them) are
:mod:`auvjax.comm_scenario`.
"""

from __future__ import annotations

import dataclasses
import itertools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from .channel import Messages, Neighbours
from .declarations import Diagnostic
from .disturbance import stream_uniforms
from .graph import Graph, make_graph
from .layout import on_cpu, reduce_leading

#: The channel's random stream (:func:`auvjax.disturbance.stream_uniforms`).
STREAM = 0x636F6D6D  # "comm"
#: Stream of the initial Markov dwell (drawn before step 0).
STREAM_INIT = STREAM + 1
LOSS_MODELS = ("none", "bernoulli", "gilbert_elliott")
SWITCHING = ("none", "periodic", "markov")
#: ``next_arrival`` of a link with nothing in flight.
_NEVER = int(np.iinfo(np.int32).max)


class CommParams(NamedTuple):
    """The channel's traced parameters (scenario keys of docs/model.md §15 in brackets).

    Attributes:
      period: ``(N,)`` int32 transmission period in steps [``comm.period_steps``].
      delay: ``(M, N)`` int32 delay in steps, receiver row [``comm.delay_steps``].
      loss_p: ``(M, N)`` Bernoulli loss probability [``comm.loss.p``].
      p_gb, p_bg, loss_good, loss_bad: ``()`` Gilbert-Elliott chain [``comm.loss.*``].
      c0, c1, c2: ``()`` trigger threshold ``c0 + c1 exp(-c2 t)`` [``comm.trigger.*``].
      sound_speed, base_delay: ``()`` m/s and s [``comm.acoustic.*``].
      modes: ``(K, N, N)`` adjacency of each mode [``switching.modes``] (the fixed adjacency: K = 1).
      dwell: ``(K,)`` seconds [``switching.dwell_s``].
    """

    period: Array
    delay: Array
    loss_p: Array
    p_gb: Array
    p_bg: Array
    loss_good: Array
    loss_bad: Array
    c0: Array
    c1: Array
    c2: Array
    sound_speed: Array
    base_delay: Array
    modes: Array
    dwell: Array


class CommState(NamedTuple):
    """What the channel keeps between steps.

    Attributes:
      held, held_s: ``(M, N, 6)`` follower i's copy of node j's message and ``(M, N)`` its send step.
      ring, ring_s: ``(Q, N, 6)`` transmitted messages in flight and ``(Q, N)`` their send steps.
      arrive: ``(Q, M, N)`` the step each reaches each receiver (``-1``: lost) with acoustic
        delays; with constant delays whether it was lost on each link (``(0, M, N)`` without loss).
      next_arrival: acoustic ``(M, N)``: a step no later than the next arrival on each link (the
        least ``arrive`` after the last step that sent or received; ``int32`` max: none), so that
        on CPU the steps where nothing is sent or arrives leave the ring alone (``(0, M, N)`` otherwise).
      last_msg, last_tx: ``(N, 6)`` each node's last transmitted message, ``(N,)`` its step (``-1``: none).
      tx_count: ``(N,)`` transmissions so far (recorded, for the messages-over-time figure).
      ge_bad: ``(M, N)`` Gilbert-Elliott chain in its bad state.
      mode, next_switch: the mode in force and the step it ends (per run).
      graphs: :class:`~auvjax.graph.Graph` of every mode, stacked on a leading axis.
    """

    held: Array
    held_s: Array
    ring: Array
    ring_s: Array
    arrive: Array
    next_arrival: Array
    last_msg: Array
    last_tx: Array
    tx_count: Array
    ge_bad: Array
    mode: Array
    next_switch: Array
    graphs: Graph


def capacity_for(max_delay_steps: int, min_period_steps: int) -> int:
    """Ring slots that hold every message in flight: ``max_delay // min_period + 1``."""
    return int(max_delay_steps) // max(1, int(min_period_steps)) + 1


def _message_matrix(messages: Messages) -> tuple[Array, tuple[int, ...]]:
    """Every node's message as one row per node, followers then leaders: ``(N, W, *b)``, and the
    widths of the followers' leaves (flattened in :func:`jax.tree.leaves` order). The leaders'
    rows are ``(phi_l, phi_l')``; rows of two widths are padded with zeros to the wider."""
    leaves = jax.tree.leaves(messages.follower)
    parts = (*leaves, messages.leader_pos, messages.leader_vel)
    batch = jnp.broadcast_shapes(*(x.shape[2:] for x in parts))  # shared leaders carry a size-1 batch axis
    widths = tuple(x.shape[1] for x in leaves)
    fr = [jnp.broadcast_to(x, x.shape[:2] + batch) for x in leaves]
    lr = [jnp.broadcast_to(x, x.shape[:2] + batch) for x in (messages.leader_pos, messages.leader_vel)]
    f, l = jnp.concatenate(fr, axis=1), jnp.concatenate(lr, axis=1)
    width = max(f.shape[1], l.shape[1])
    return jnp.concatenate([_pad(f, width), _pad(l, width)], axis=0), widths


def _pad(rows: Array, width: int) -> Array:
    """``rows`` ``(K, d, *b)`` with zero columns up to ``width``."""
    if rows.shape[1] == width:
        return rows
    zeros = jnp.zeros((rows.shape[0], width - rows.shape[1]) + rows.shape[2:], rows.dtype)
    return jnp.concatenate([rows, zeros], axis=1)


def _positions(messages: Messages, batch: tuple[int, ...]) -> Array:
    """Every node's true ``(x, y)`` at sending, ``(N, 2, *b)`` (the acoustic delays' distances)."""
    parts = (messages.follower_pos[:, :2], messages.leader_pos[:, :2])
    return jnp.concatenate([jnp.broadcast_to(x, x.shape[:2] + batch) for x in parts], axis=0)


def _select(index: Array, options: list) -> object:
    """``options[index]`` per run for a list of pytrees (index per run, small list)."""
    out = options[0]
    for c in range(1, len(options)):
        out = jax.tree.map(lambda a, b, pick=index == c: jnp.where(pick, b, a), out, options[c])
    return out


def _dwell_steps(seconds: Array, dt: float) -> Array:
    return jnp.maximum(1, jnp.round(seconds / dt)).astype(jnp.int32)


def _hold(held: Array, held_s: Array, ring: Array, slot: Array, newest_s: Array) -> tuple[Array, Array]:
    """Held copies after this step's arrivals: ring slot ``slot`` of each link whose send step
    ``newest_s`` is later than the held copy's (``-1``: nothing arrived)."""
    take = newest_s > held_s
    arrived_msg = jnp.take_along_axis(ring[:, None], slot[None, :, :, None], axis=0)[0]
    return jnp.where(take, newest_s, held_s), jnp.where(take[:, :, None], arrived_msg, held)


def _sums(graph: Graph, held: Array, m: int, like: Any, widths: tuple[int, ...]) -> Neighbours:
    """``sum_j a_ij m~_ij`` split into followers (leaf by leaf of the message ``like``) and leaders
    (positions and velocities), and the followers' held copies."""

    def weighted(a: Array, part: Array) -> Array:  # a (M, J, *b), part (M, J, d, *b)
        out = a[:, 0, None] * part[:, 0]
        for j in range(1, part.shape[1]):
            out = out + a[:, j, None] * part[:, j]
        return out

    ff, fl = held[:, :m], held[:, m:]
    starts = itertools.accumulate(widths, initial=0)
    leaves = [ff[:, :, a:b] for a, b in itertools.pairwise(starts)]
    copies = jax.tree.unflatten(jax.tree.structure(like), leaves)
    return Neighbours(
        jax.tree.map(lambda x: weighted(graph.a_ff, x), copies),
        weighted(graph.a_fl, fl[:, :, :3]),
        weighted(graph.a_fl, fl[:, :, 3:6]),
        copies,
    )


@dataclasses.dataclass(frozen=True)
class CommChannel:
    """The channel of docs/model.md §15 (module docstring).

    Attributes:
      capacity: ring slots per sender (static; :func:`capacity_for`).
      max_delay: ``comm.max_delay_steps``: acoustic delays are clipped to it.
      trigger: event-triggered transmission of the followers.
      loss: ``"none"``, ``"bernoulli"`` or ``"gilbert_elliott"``.
      acoustic: delays from the distance over the sound speed instead of ``delay``.
      switching: ``"none"``, ``"periodic"`` or ``"markov"``.
    """

    capacity: int = 1
    max_delay: int = 0
    trigger: bool = False
    loss: str = "none"
    acoustic: bool = False
    switching: str = "none"
    name = "comm"
    DIAGNOSTICS = (
        Diagnostic("msg_rate", "rate", units="s-1", long_name="transmissions per follower per second"),
        Diagnostic("delivered_frac", "ratio", long_name="messages arrived / sent over the graph's edges"),
        Diagnostic("info_age_max", "max", units="s", long_name="max age of a held message over edges and time"),
        Diagnostic("min_inter_event", "min", units="s", long_name="least time between two transmissions of a follower"),
        Diagnostic("mode_switches", "sum", long_name="number of topology switches"),
        Diagnostic("delay_clipped", "sum", long_name="acoustic delays clipped to comm.max_delay_steps"),
    )

    #: Per-step values saved with the records: the age of each held message (``(M, N)`` s), each
    #: node's transmissions so far (``(N,)``, counting step k) and the mode in force.
    RECORDS = ("msg_age", "msg_count", "mode")

    def __post_init__(self) -> None:
        if self.capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {self.capacity}")
        if self.loss not in LOSS_MODELS:
            raise ValueError(f"loss must be one of {LOSS_MODELS}, got {self.loss!r}")
        if self.switching not in SWITCHING:
            raise ValueError(f"switching must be one of {SWITCHING}, got {self.switching!r}")

    # -- state ------------------------------------------------------------------------------

    def init(self, params: CommParams, graph: Graph, messages: Messages, key: Array, dt: float) -> CommState:
        msg, _ = _message_matrix(messages)  # (N, W, *b)
        n, m = msg.shape[0], messages.follower_pos.shape[0]
        batch = msg.shape[2:]
        q = self.capacity
        held = jnp.broadcast_to(msg[None], (m,) + msg.shape)
        zeros_mn = jnp.zeros((m, n) + batch, jnp.int32)
        graphs = self._graphs(params, m) if self.switching != "none" else ()
        mode = jnp.zeros(batch, jnp.int32)
        if self.switching == "markov":
            u = stream_uniforms(key, STREAM_INIT, jnp.zeros((), jnp.int32), 1, msg.dtype)[0]
            first = _dwell_steps(-jnp.log1p(-u) * params.dwell[0], dt)
        else:
            first = _dwell_steps(params.dwell[0], dt) if self.switching == "periodic" else jnp.zeros(batch, jnp.int32)
        return CommState(
            held=held,
            held_s=zeros_mn,
            ring=jnp.zeros((q,) + msg.shape, msg.dtype),
            ring_s=jnp.full((q, n) + batch, -1, jnp.int32),
            arrive=self._arrive_init(q, m, n, batch),
            next_arrival=jnp.full((m, n) + batch if self.acoustic else (0, m, n) + batch, _NEVER, jnp.int32),
            last_msg=msg,
            last_tx=jnp.full((n,) + batch, -1, jnp.int32),
            tx_count=jnp.zeros((n,) + batch, jnp.int32),
            ge_bad=jnp.zeros((m, n) + batch, bool),
            mode=mode,
            next_switch=jnp.broadcast_to(first, batch).astype(jnp.int32),
            graphs=graphs,
        )

    def _arrive_init(self, q: int, m: int, n: int, batch: tuple) -> Array:
        """Acoustic: each slot's arrival step per link (``-1``: lost); constant delays: each slot's
        loss per link, or nothing without loss (the arrival is the send step plus the delay)."""
        if self.acoustic:
            return jnp.full((q, m, n) + batch, -1, jnp.int32)
        return jnp.zeros((q if self.loss != "none" else 0, m, n) + batch, bool)

    def _graphs(self, params: CommParams, m: int) -> Graph:
        """Every mode's graph, stacked (``make_graph`` per mode and per run)."""
        modes = params.modes
        per_run = lambda a: make_graph(a, m)
        for _ in range(modes.ndim - 3):
            per_run = jax.vmap(per_run, in_axes=-1, out_axes=-1)
        return jax.vmap(per_run)(modes)

    # -- one step ---------------------------------------------------------------------------

    def step(self, params: CommParams, state: CommState, graph: Graph, messages: Messages, k, dt, key):
        msg, widths = _message_matrix(messages)
        n, m = msg.shape[0], messages.follower_pos.shape[0]
        dtype = msg.dtype
        t = k.astype(dtype) * dt
        n_uniform = 2 + 2 * m * n
        u = stream_uniforms(key, STREAM, k, n_uniform, dtype) if self._random else None

        # 1. the mode in force over step k
        mode, next_switch, switched = state.mode, state.next_switch, jnp.zeros(state.mode.shape, bool)
        n_modes = params.modes.shape[0]
        if self.switching != "none":
            switched = k >= state.next_switch
            if self.switching == "periodic":
                new_mode = (state.mode + 1) % n_modes
                dwell = _dwell_steps(_select(new_mode, [params.dwell[c] for c in range(n_modes)]), dt)
            else:
                hop = jnp.minimum(jnp.floor(u[0] * (n_modes - 1)).astype(jnp.int32), n_modes - 2)
                new_mode = (state.mode + 1 + hop) % n_modes
                mean = _select(new_mode, [params.dwell[c] for c in range(n_modes)])
                dwell = _dwell_steps(-jnp.log1p(-u[1]) * mean, dt)
            mode = jnp.where(switched, new_mode, state.mode)
            next_switch = jnp.where(switched, k + dwell, state.next_switch)
            graph = _select(mode, [jax.tree.map(lambda x, c=c: x[c], state.graphs) for c in range(n_modes)])
            on_graph = (params.modes > 0).any(axis=0)[:m]  # (M, N, *b): an edge in some mode
        else:
            on_graph = jnp.concatenate([graph.a_ff, graph.a_fl], axis=1) > 0

        # 2. who transmits
        tx = (k % params.period) == 0  # (N, *b)
        if self.trigger:
            change = msg - state.last_msg
            norm = jnp.sqrt(reduce_leading(jnp.moveaxis(change * change, 1, 0), 1))  # (N, *b)
            fires = (k == 0) | (norm >= params.c0 + params.c1 * jnp.exp(-params.c2 * t))
            is_follower = (jnp.arange(n) < m).reshape((n,) + (1,) * (tx.ndim - 1))
            tx = tx & (fires | ~is_follower)
        last_msg = jnp.where(tx[:, None], msg, state.last_msg)
        never = jnp.iinfo(jnp.int32).max
        gap = jnp.where(tx & (state.last_tx >= 0), k - state.last_tx, never)
        last_tx = jnp.where(tx, k, state.last_tx)
        tx_count = state.tx_count + tx.astype(jnp.int32)

        # 3. delay and loss of each (edge, transmission)
        clipped = jnp.zeros((m, n) + tx.shape[1:], bool)
        if not self.acoustic:  # acoustic delays: computed with the ring's writes (self._acoustic)
            delay = jnp.broadcast_to(params.delay, jnp.broadcast_shapes((m, n) + tx.shape[1:], params.delay.shape))
        lost = jnp.zeros((m, n) + tx.shape[1:], bool)
        ge_bad = state.ge_bad
        if self.loss != "none":
            draw = u[2 : 2 + m * n].reshape((m, n) + u.shape[1:])
            if self.loss == "bernoulli":
                lost = draw < params.loss_p
            else:
                lost = draw < jnp.where(ge_bad, params.loss_bad, params.loss_good)
                move = u[2 + m * n :].reshape((m, n) + u.shape[1:])
                moved = jnp.where(ge_bad, move >= params.p_bg, move < params.p_gb)
                ge_bad = jnp.where(tx[None], moved, ge_bad)
        sent = (
            tx[None]
            & on_graph
            & (jnp.arange(m)[:, None] != jnp.arange(n)[None, :]).reshape((m, n) + (1,) * (tx.ndim - 1))
        )
        # 4. into the ring (slot (k // P_j) mod Q of each sender that transmits), then arrivals and hold
        q_axis = jnp.arange(self.capacity).reshape((self.capacity,) + (1,) * tx.ndim)
        write = tx[None] & ((k // params.period)[None] % self.capacity == q_axis)  # (Q, N, *b)
        next_arrival = state.next_arrival
        if self.acoustic:  # a delay per transmission (self._acoustic)
            operands = (state.held, state.held_s, state.ring, state.ring_s, state.arrive)
            pos = _positions(messages, msg.shape[2:])
            event = lambda *ops: self._acoustic(params, msg, pos, m, k, dt, write, lost, *ops)
            if on_cpu():
                # Only on steps where a node sends or a message may arrive (a period of 100 steps and
                # delays of about 500: about one step in seven); on the others nothing changes.
                quiet = lambda *ops: (
                    *ops,
                    jnp.zeros_like(state.held_s),
                    jnp.zeros(state.held_s.shape, bool),
                    next_arrival,
                )
                busy = jnp.any(write) | jnp.any(next_arrival <= k)
                out = jax.lax.cond(busy, event, quiet, *operands)
            else:  # on a GPU a cond costs a device-to-host round trip: every step (next_arrival unused)
                out = (*event(*operands)[:7], next_arrival)
            best_msg, best_s, ring, ring_s, arrive, delivered, clipped, next_arrival = out
        else:  # a constant delay: what arrives now on link (i, j) was sent at k - d_ij, in one known slot
            ring = jnp.where(write[:, :, None], msg[None], state.ring)
            ring_s = jnp.where(write, k, state.ring_s)
            arrive = jnp.where(write[:, None], lost[None], state.arrive) if self.loss != "none" else state.arrive
            sent_at = k - delay  # (M, N, *b)
            slot = (sent_at // params.period[None]) % self.capacity
            stored_s = jnp.take_along_axis(ring_s[:, None], slot[None], axis=0)[0]
            here = (sent_at >= 0) & (stored_s == sent_at)  # j sent then (and the slot still holds it)
            if self.loss != "none":
                here = here & ~jnp.take_along_axis(arrive, slot[None], axis=0)[0]
            delivered = here.astype(jnp.int32)
            newest_s = jnp.where(here, sent_at, -1)
            best_s, best_msg = _hold(state.held, state.held_s, ring, slot, newest_s)
        state = CommState(
            best_msg,
            best_s,
            ring,
            ring_s,
            arrive,
            next_arrival,
            last_msg,
            last_tx,
            tx_count,
            ge_bad,
            mode,
            next_switch,
            state.graphs,
        )

        # metrics of step k (folded by the metrics reducer: DIAGNOSTICS)
        follows = (jnp.arange(n) < m).reshape((n,) + (1,) * (tx.ndim - 1))
        fdt = jnp.asarray(dt, dtype)
        age = jnp.where(on_graph, (k - best_s).astype(dtype) * fdt, 0.0)
        big = jnp.asarray(jnp.inf, dtype)
        edge_count = lambda x: reduce_leading(x.astype(dtype), 2)
        diagnostics = {
            "msg_rate": reduce_leading((tx & follows).astype(dtype), 1) * (1.0 / m),
            "delivered_frac": (edge_count(delivered * on_graph), edge_count(sent)),
            "info_age_max": reduce_leading(age, 2, "max"),
            "min_inter_event": reduce_leading(
                jnp.where(follows & (gap < never), gap.astype(dtype) * fdt, big), 1, "min"
            ),
            "mode_switches": (switched & (k > 0)).astype(dtype),
            "delay_clipped": edge_count(clipped & sent),
            "msg_age": age,  # records (RECORDS), not folded
            "msg_count": tx_count.astype(dtype),
            "mode": mode.astype(dtype),
        }
        return state, _sums(graph, best_msg, m, messages.follower, widths), graph, diagnostics

    def _acoustic(self, params: CommParams, msg, pos, m: int, k, dt, write, lost, held, held_s, ring, ring_s, arrive):
        """Step 4 with acoustic delays: the delay of each (edge, transmission) from the true
        positions at sending, the ring's writes, this step's arrivals and the hold. Returns
        ``(held, held_s, ring, ring_s, arrive, delivered, clipped, next_arrival)``, where
        ``next_arrival`` is the least ``arrive`` after ``k`` per link (``int32`` max: none)."""
        # pos: the true (x, y) of every node at sending (whatever the messages hold)
        dx = pos[None, :, 0] - pos[:m, None, 0]
        dy = pos[None, :, 1] - pos[:m, None, 1]
        raw = jnp.ceil((jnp.sqrt(dx * dx + dy * dy) / params.sound_speed + params.base_delay) / dt)
        clipped = ~(raw <= self.max_delay)  # NaN (a diverged run) counts as clipped
        delay = jnp.where(clipped, self.max_delay, raw).astype(jnp.int32)
        ring = jnp.where(write[:, :, None], msg[None], ring)
        ring_s = jnp.where(write, k, ring_s)
        arrive = jnp.where(write[:, None], jnp.where(lost, -1, k + delay)[None], arrive)
        here = arrive == k  # (Q, M, N, *b): find, per link, the newest of this step's arrivals
        delivered = reduce_leading(here.astype(jnp.int32), 1)
        candidate = jnp.where(here, ring_s[:, None], -1)
        slot = jnp.argmax(candidate, axis=0)
        newest_s = jnp.take_along_axis(candidate, slot[None], axis=0)[0]
        best_s, best_msg = _hold(held, held_s, ring, slot, newest_s)
        next_arrival = reduce_leading(jnp.where(arrive > k, arrive, _NEVER), 1, "min")
        shape = held_s.shape
        return (
            best_msg,
            best_s,
            ring,
            ring_s,
            arrive,
            jnp.broadcast_to(delivered, shape),
            jnp.broadcast_to(clipped, shape),
            jnp.broadcast_to(next_arrival, shape),
        )

    @property
    def _random(self) -> bool:
        return self.loss != "none" or self.switching == "markov"
