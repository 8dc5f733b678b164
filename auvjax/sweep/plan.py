"""The run plan of a sweep: groups (one static configuration, one compile each) and chunks.

Contract::

    make_plan(sweep, *, chunk_size=None, max_memory=DEFAULT_MEMORY, n_devices=1, platform="cpu") -> Plan
    plan_from_record(sweep, record) -> Plan          # the plan a manifest recorded (resume)
    chunk_inputs(sweep, group, runs, n_devices) -> (batch, keys, padded_size)
    sweep_edges(sweep) -> int                        # the in-edge capacity every call sums with

The sizes the plan is cut by (one run's memory, the merged results, the refusals of what
cannot fit) are :mod:`auvjax.sweep.budget`'s, re-exported here (``results_bytes``,
``check_results_size``, ``bytes_per_run``, ...).

A group is the runs that share a controller, a ``td_steps`` value (shared by the group's
runs, so the ring buffer is read at one slot per step) and a save stride (the saved subset
of runs records samples, the others do not). Every group runs with the same ring buffer of
:func:`ring_capacity` slots, the sweep's largest ``td_steps``: groups that differ only in
``td_steps`` share one compile, and a run's results do not depend on the buffer size, so
each runs exactly as :func:`auvjax.simulate` would run it alone. Each group is cut into chunks of equal size (the last one padded with copies of its
last run, dropped afterwards), so every chunk of a group is one call of the same compiled
function. The chunk size is the most runs that fit ``max_memory`` (the estimate of
:func:`auvjax.sweep.budget.bytes_per_run`),
capped at ``RUNS_PER_DEVICE`` per device so a kill loses little work, then balanced over
the group. A call is padded to a multiple of the device count so it shards evenly.

Nothing here is of size ``n_runs``: a group's runs (:class:`Runs`) are index arithmetic on
the Cartesian product, and ``plan.chunks`` (:class:`Chunks`) makes each chunk, and its run
ids, when asked for, so a plan of 1e9 runs costs what one of 1e3 does. :func:`make_plan`
refuses, in one line, a run or a chunk that cannot fit ``max_memory`` or the machine.

Run ``r``'s disturbance key is ``run_key(seed, r)`` (docs/model.md §4), or ``run_key(seed, replicate)``
with ``common_disturbance``: it depends on the run alone, never on its chunk.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from numpy.lib.mixins import NDArrayOperatorsMixin

from ..sizes import format_duration as duration_text
from .budget import (
    DEFAULT_MEMORY,
    NOMINAL_COMPILE_S,
    NOMINAL_RATE,
    bytes_per_run,
    check_memory,
    check_results_size,
    check_ring,
    estimate,
    records_bytes,
    results_bytes,
    ring_capacity,
)
from .fields import base_value
from .spec import MAX_KEY, Controller, Sweep

#: Chunk cap per device: on CPU two of the engine's cache-sized blocks (``rollout.CHUNK``),
#: where throughput has saturated (a 100 s paper run: ~15 s per chunk per core, the most a
#: kill loses); accelerators want big batches.
RUNS_PER_DEVICE = {"cpu": 512}
RUNS_PER_ACCELERATOR = 4096


class Runs(NDArrayOperatorsMixin):
    """The ascending global run ids of one group, computed on demand by index arithmetic.

    A group's runs are a sub-product of the sweep's runs: the controller fixed (run ids
    ``offset .. offset + P``) and, when an axis sets ``td_steps``, that axis restricted to its
    entries ``keep`` holding the group's value, so position ``j`` is a mixed-radix number
    ``(outer, kept entry, inner)``; with ``[save] runs = S`` it is further cut to the positions
    ``saved`` of its runs with ``r % S == 0`` (or, ``complement``, to the others). ``len``,
    slices (``runs[a:b]``, an array), integer items and NumPy conversion (``np.asarray(runs)``,
    arithmetic such as ``runs % 5``: all the runs at once) work as on an array.
    """

    def __init__(
        self,
        offset: int,
        outer: int,
        axis_size: int,
        keep: np.ndarray,
        inner: int,
        saved: np.ndarray | None = None,
        complement: bool = False,
    ) -> None:
        self._offset, self._outer, self._n, self._inner = int(offset), int(outer), int(axis_size), int(inner)
        self._keep = np.asarray(keep, np.int64)
        part = self._outer * len(self._keep) * self._inner
        self._mode = None if saved is None else "complement" if complement else "saved"
        if self._mode is None:
            self._len = part
        elif self._mode == "saved":
            self._saved = np.asarray(saved, np.int64)
            self._len = len(self._saved)
        else:  # the k-th position not saved is k + #{i: saved[i] - i <= k}
            self._gaps = np.asarray(saved, np.int64) - np.arange(len(saved), dtype=np.int64)
            self._len = part - len(saved)

    def __len__(self) -> int:
        return self._len

    @property
    def shape(self) -> tuple[int]:
        return (self._len,)

    @property
    def ndim(self) -> int:
        return 1

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(np.int64)

    def take(self, positions: Any) -> np.ndarray:
        """Run ids at ``positions`` (``0 <= position < len``) of this group."""
        j = np.asarray(positions, np.int64)
        if self._mode == "saved":
            j = self._saved[j]
        elif self._mode == "complement":
            j = j + np.searchsorted(self._gaps, j, side="right")
        outer, rest = np.divmod(j, len(self._keep) * self._inner)
        entry, inner = np.divmod(rest, self._inner)
        return self._offset + (outer * self._n + self._keep[entry]) * self._inner + inner

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, slice):
            return self.take(np.arange(*key.indices(self._len), dtype=np.int64))
        if isinstance(key, (int, np.integer)):
            k = int(key) + (self._len if key < 0 else 0)
            if not 0 <= k < self._len:
                raise IndexError(f"run position {int(key)} out of range for {self._len} runs")
            return int(self.take(np.array([k]))[0])
        key = np.asarray(key)
        if key.dtype == bool:
            return np.asarray(self)[key]
        k = np.where(key < 0, key + self._len, key)
        if np.any((k < 0) | (k >= self._len)):
            raise IndexError(f"run positions out of range for {self._len} runs")
        return self.take(k)

    def __iter__(self) -> Iterator[int]:
        block = 1 << 16
        for start in range(0, self._len, block):
            yield from self[start : start + block].tolist()

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        out = self.take(np.arange(self._len, dtype=np.int64))
        return out if dtype is None else out.astype(dtype)

    def __array_ufunc__(self, ufunc: Any, method: str, *inputs: Any, **kwargs: Any) -> Any:
        inputs = tuple(np.asarray(x) if isinstance(x, Runs) else x for x in inputs)
        return getattr(ufunc, method)(*inputs, **kwargs)

    def __repr__(self) -> str:
        head = ", ".join(str(r) for r in self[:3].tolist())
        return f"Runs([{head}{', ...' if self._len > 3 else ''}], n={self._len})"


@dataclasses.dataclass(frozen=True, eq=False)
class Group:
    """Runs with one static configuration (module docstring)."""

    index: int
    controller: Controller
    td_capacity: int
    save_every: int
    runs: Runs
    chunk_size: int

    @property
    def label(self) -> str:
        save = f", saving every {self.save_every} steps" if self.save_every else ""
        return f"{self.controller.label} td_steps={self.td_capacity}{save}"

    @property
    def n_runs(self) -> int:
        return len(self.runs)

    @property
    def n_chunks(self) -> int:
        return math.ceil(len(self.runs) / self.chunk_size)


@dataclasses.dataclass(frozen=True, eq=False)
class Chunk:
    """Consecutive runs of one group (its positions ``start .. stop``); ``index`` numbers chunks
    over the whole plan. ``runs`` (ascending global run ids) is computed on each access."""

    index: int
    group: int
    source: Runs = dataclasses.field(repr=False)
    start: int
    stop: int

    @property
    def runs(self) -> np.ndarray:
        return self.source[self.start : self.stop]

    @property
    def size(self) -> int:
        """Number of runs (``len(chunk.runs)`` without computing them)."""
        return self.stop - self.start

    @property
    def name(self) -> str:
        return f"g{self.group:02d}-c{self.index:05d}"

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Chunk):
            return NotImplemented
        return (self.index, self.group, self.start, self.stop) == (other.index, other.group, other.start, other.stop)

    def __hash__(self) -> int:
        return hash((self.index, self.group, self.start, self.stop))


class Chunks(Sequence):
    """The chunks of a plan, group after group; each :class:`Chunk` is made when asked for."""

    def __init__(self, groups: tuple[Group, ...]) -> None:
        self._groups = groups
        self._first = [0]
        for g in groups:
            self._first.append(self._first[-1] + g.n_chunks)

    def __len__(self) -> int:
        return self._first[-1]

    def _make(self, g: int, k: int) -> Chunk:
        group = self._groups[g]
        start = k * group.chunk_size
        return Chunk(self._first[g] + k, g, group.runs, start, min(start + group.chunk_size, len(group.runs)))

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, slice):
            return [self[i] for i in range(*key.indices(len(self)))]
        i = int(key) + (len(self) if key < 0 else 0)
        if not 0 <= i < len(self):
            raise IndexError(f"chunk {int(key)} out of range for {len(self)} chunks")
        g = bisect.bisect_right(self._first, i) - 1
        return self._make(g, i - self._first[g])

    def __iter__(self) -> Iterator[Chunk]:
        for g, group in enumerate(self._groups):
            for k in range(group.n_chunks):
                yield self._make(g, k)

    def __repr__(self) -> str:
        return f"Chunks(n={len(self)})"


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    groups: tuple[Group, ...]
    chunks: Chunks

    def record(self) -> dict[str, Any]:
        """JSON form kept in the manifest (enough to rebuild the plan on resume)."""
        return {
            "groups": [
                {
                    "label": g.label,
                    "controller": g.controller.label,
                    "td_capacity": g.td_capacity,
                    "save_every": g.save_every,
                    "n_runs": len(g.runs),
                    "chunk_size": g.chunk_size,
                    "n_chunks": g.n_chunks,
                }
                for g in self.groups
            ],
            "n_chunks": len(self.chunks),
        }


def group_runs(sweep: Sweep) -> list[tuple[int, int, int, Runs]]:
    """``(controller, td_capacity, save_every, runs)`` of each group, in a fixed order: controllers
    in turn, ``td_steps`` values ascending, the runs that save nothing before those that save.

    Nothing of size ``n_runs`` is built: the only array is, with ``[save] runs = S > 1``, the
    positions of the saved runs (``n_runs / S`` of them, bounded by the sweep's checks).
    """
    shape = sweep.shape[1:]
    per_controller = math.prod(shape)
    td_axis = next((k for k, a in enumerate(sweep.axes) if "td_steps" in a.fields), None)
    if td_axis is None:
        values = np.asarray([int(sweep.scenario["gains"]["td_steps"])], np.int64)
        outer, size, inner = 1, 1, per_controller
    else:
        values = np.asarray(sweep.axes[td_axis].fields["td_steps"], np.int64)
        outer, size, inner = math.prod(shape[:td_axis]), shape[td_axis], math.prod(shape[td_axis + 1 :])
    stride = sweep.save_stride if sweep.save_every else 0
    out: list[tuple[int, int, int, Runs]] = []
    for c in range(len(sweep.controllers)):
        offset = c * per_controller
        if stride > 1:  # this controller's saved runs, as (outer, entry, inner) digits
            first = -(-offset // stride) * stride
            local = np.arange(first, offset + per_controller, stride, dtype=np.int64) - offset
            s_outer, rest = np.divmod(local, size * inner)
            s_entry, s_inner = np.divmod(rest, inner)
        for t in np.unique(values):
            keep = np.flatnonzero(values == t)
            if not stride:
                out.append((c, int(t), 0, Runs(offset, outer, size, keep, inner)))
                continue
            if stride == 1:
                out.append((c, int(t), sweep.save_every, Runs(offset, outer, size, keep, inner)))
                continue
            rank = np.full(size, -1, np.int64)
            rank[keep] = np.arange(len(keep))
            sel = rank[s_entry] >= 0
            saved = (s_outer[sel] * len(keep) + rank[s_entry[sel]]) * inner + s_inner[sel]
            if len(saved) < outer * len(keep) * inner:
                out.append((c, int(t), 0, Runs(offset, outer, size, keep, inner, saved, complement=True)))
            if len(saved):
                out.append((c, int(t), sweep.save_every, Runs(offset, outer, size, keep, inner, saved)))
    return out


def _balanced(n: int, target: int) -> int:
    return math.ceil(n / math.ceil(n / max(1, target)))


def _assemble(parts: list[tuple[int, int, int, Runs]], sweep: Sweep, sizes: list[int]) -> Plan:
    groups = tuple(
        Group(g, sweep.controllers[c], td, save, runs, int(size))
        for g, ((c, td, save, runs), size) in enumerate(zip(parts, sizes))
    )
    return Plan(groups, Chunks(groups))


def make_plan(
    sweep: Sweep,
    *,
    chunk_size: int | None = None,
    max_memory: int = DEFAULT_MEMORY,
    n_devices: int = 1,
    platform: str = "cpu",
) -> Plan:
    """Groups and chunks of ``sweep`` (module docstring); ``chunk_size`` overrides the sizing.

    Raises :class:`SweepError` when one run (or one chunk) cannot fit ``max_memory`` or the
    machine's memory (:func:`machine_memory`)."""
    if chunk_size is not None and chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1 (got {chunk_size})")
    cap = RUNS_PER_DEVICE.get(platform, RUNS_PER_ACCELERATOR) * max(1, n_devices)
    parts = group_runs(sweep)
    check_ring(sweep, parts, int(max_memory), platform)
    capacity = ring_capacity(sweep)
    per_run = [bytes_per_run(sweep, sweep.controllers[c], capacity, save) for c, _, save, _ in parts]
    sizes = [
        min(chunk_size, len(runs))
        if chunk_size is not None
        else _balanced(len(runs), min(max(1, int(max_memory) // b), cap))
        for (_, _, _, runs), b in zip(parts, per_run)
    ]
    plan = _assemble(parts, sweep, sizes)
    check_memory(sweep, plan, per_run, int(max_memory), max(1, n_devices), platform)
    return plan


def plan_from_record(sweep: Sweep, record: dict[str, Any]) -> Plan:
    """Rebuild the plan recorded in a manifest (same groups, the recorded chunk sizes); raises
    ``ValueError`` when the record does not fit ``sweep``."""
    sizes = [int(g["chunk_size"]) for g in record["groups"]]
    parts = group_runs(sweep)
    if len(sizes) != len(parts) or min(sizes, default=1) < 1:
        raise ValueError("the recorded plan does not match this sweep")
    plan = _assemble(parts, sweep, sizes)
    if plan.record() != record:
        raise ValueError("the recorded plan does not match this sweep")
    return plan


def chunk_inputs(sweep: Sweep, group: Group, runs: np.ndarray, n_devices: int = 1):
    """``(batch, keys, size)`` of one call: field arrays and ``(size, 2)`` keys for ``runs``
    padded (with the last run) to the group's chunk size rounded up to a multiple of ``n_devices``.
    Where the sweep sums over in-edge lists (:func:`sweep_edges` > 0), ``batch["adjacency"]`` is
    the runs' :class:`~auvjax.graph.EdgeLists`, not ``(size, N, N)`` matrices."""
    import jax
    import jax.numpy as jnp

    from ..disturbance import run_key

    runs = np.asarray(runs, np.int64)
    size = math.ceil(group.chunk_size / n_devices) * n_devices
    padded = np.concatenate([runs, np.repeat(runs[-1:], size - len(runs))])
    multi = np.unravel_index(padded, sweep.shape)
    batch: dict[str, Any] = {}
    ids = padded
    lists = sweep_edges(sweep) > 0
    for axis, idx in zip(sweep.axes, multi[1:]):
        for field, values in axis.fields.items():
            if field == "adjacency" and lists:  # each topology's edge lists, then one per run
                batch[field] = jax.tree.map(lambda x, i=idx: x[i], _edge_lists(sweep, axis.name, values))
            else:
                batch[field] = np.asarray(values)[idx]
    for field in sweep.batch_fields:  # the shared layout: batched at the scenario's value
        if field not in batch:
            value = base_value(sweep.scenario, field)
            if field == "adjacency" and lists:
                one = _edge_lists(sweep, "", value)
                batch[field] = jax.tree.map(lambda x: jnp.broadcast_to(x, (size, *x.shape)), one)
            else:
                batch[field] = np.broadcast_to(value, (size, *value.shape)).copy()
    if sweep.common_disturbance:
        seed_axes = [i for i, a in enumerate(sweep.axes) if a.name == "seed"]
        ids = sweep.axes[seed_axes[0]].labels[multi[1 + seed_axes[0]]] if seed_axes else np.zeros_like(padded)
    ids = np.asarray(ids, np.int64)
    if not 0 <= sweep.seed <= MAX_KEY or len(ids) and not 0 <= int(ids.min()) <= int(ids.max()) <= MAX_KEY:
        raise ValueError(
            f"disturbance keys take a seed and an index in 0..{MAX_KEY} (uint32); the sweep checks refuse others"
        )
    seeds = jnp.full(size, sweep.seed, jnp.uint32)
    keys = jax.vmap(run_key)(seeds, jnp.asarray(ids, jnp.uint32))
    return batch, keys, size


#: The latest sweep's in-edge capacity and edge lists (by topology axis), computed once per sweep.
_EDGES: dict[tuple, tuple[int, dict]] = {}


def sweep_edges(sweep: Sweep) -> int:
    """The in-edge capacity of every call of ``sweep`` (``RunConfig.edges``): simulate_batch's
    choice (:func:`auvjax.simulation.edge_choice`) from every topology of the sweep and the
    scenario's graph at once, so that every call sums the same way and shares one compile."""
    from ..simulation import edge_choice

    key = (sweep.identity, sweep.x64)
    if key not in _EDGES:
        graphs = [np.asarray(a.fields["adjacency"]) for a in sweep.axes if "adjacency" in a.fields]
        _EDGES.clear()
        _EDGES[key] = (edge_choice(sweep.scenario, graphs, {}), {})
    return _EDGES[key][0]


def _edge_lists(sweep: Sweep, name: str, values) -> Any:
    """The :class:`~auvjax.graph.EdgeLists` of a topology axis's ``values`` (or the scenario's
    graph, ``name`` ``""``), made once per sweep: a call then carries O(M K) numbers per run's
    graph, not an (N, N) adjacency."""
    import jax.numpy as jnp

    from ..graph import edge_lists

    edges = sweep_edges(sweep)
    made = _EDGES[(sweep.identity, sweep.x64)][1]
    if name not in made:
        m = int(sweep.scenario["n_followers"])
        made[name] = edge_lists(values, m, edges, jnp.float64 if sweep.x64 else jnp.float32)
    return made[name]


__all__ = [
    "DEFAULT_MEMORY",
    "NOMINAL_COMPILE_S",
    "NOMINAL_RATE",
    "RUNS_PER_ACCELERATOR",
    "RUNS_PER_DEVICE",
    "Chunk",
    "Chunks",
    "Group",
    "Plan",
    "Runs",
    "bytes_per_run",
    "check_results_size",
    "chunk_inputs",
    "duration_text",
    "estimate",
    "group_runs",
    "make_plan",
    "plan_from_record",
    "records_bytes",
    "results_bytes",
    "ring_capacity",
    "sweep_edges",
]
