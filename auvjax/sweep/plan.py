"""The run plan of a sweep: groups (one static configuration, one compile each) and chunks.

Contract::

    make_plan(sweep, *, chunk_size=None, max_memory=DEFAULT_MEMORY, n_devices=1, platform="cpu") -> Plan
    plan_from_record(sweep, record) -> Plan          # the plan a manifest recorded (resume)
    chunk_inputs(sweep, group, runs, n_devices) -> (batch, keys, padded_size)

A group is the runs that share a controller, a ``td_steps`` ring-buffer capacity (runs are
grouped by their own ``td_steps``, so each runs exactly as :func:`auvjax.simulate` would
run it alone) and a save stride (the saved subset of runs records samples, the others do
not). Each group is cut into chunks of equal size (the last one padded with copies of its
last run, dropped afterwards), so every chunk of a group is one call of the same compiled
function. The chunk size is the most runs that fit ``max_memory`` (an estimate calibrated
on XLA's memory analysis: about 3x the scan carry plus 2.5x the saved records per run),
capped at ``RUNS_PER_DEVICE`` per device so a kill loses little work, then balanced over
the group. A call is padded to a multiple of the device count so it shards evenly.

Run ``r``'s disturbance key is ``run_key(seed, r)`` (SPEC §4), or ``run_key(seed, replicate)``
with ``common_disturbance``: it depends on the run alone, never on its chunk.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .spec import Controller, Sweep

DEFAULT_MEMORY = 2 * 1024**3
#: Chunk cap per device: on CPU two of the engine's cache-sized blocks (``rollout.CHUNK``),
#: where throughput has saturated (a 100 s paper run: ~15 s per chunk per core, the most a
#: kill loses); accelerators want big batches.
RUNS_PER_DEVICE = {"cpu": 512}
RUNS_PER_ACCELERATOR = 4096
#: Nominal throughput per device for --dry-run estimates (float32 paper scenario: about
#: 3.7e6 run-steps/s per core of the 2-core development machine, README "Performance";
#: a rough, lower figure).
NOMINAL_RATE = {"cpu": 3e6}
NOMINAL_COMPILE_S = 3.0


@dataclasses.dataclass(frozen=True, eq=False)
class Group:
    """Runs with one static configuration (module docstring)."""

    index: int
    controller: Controller
    td_capacity: int
    save_every: int
    runs: np.ndarray
    chunk_size: int

    @property
    def label(self) -> str:
        save = f", saving every {self.save_every} steps" if self.save_every else ""
        return f"{self.controller.label} td_steps={self.td_capacity}{save}"

    @property
    def n_chunks(self) -> int:
        return math.ceil(len(self.runs) / self.chunk_size)


@dataclasses.dataclass(frozen=True, eq=False)
class Chunk:
    """Consecutive runs of one group; ``index`` numbers chunks over the whole plan."""

    index: int
    group: int
    runs: np.ndarray

    @property
    def name(self) -> str:
        return f"g{self.group:02d}-c{self.index:05d}"


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    groups: tuple[Group, ...]
    chunks: tuple[Chunk, ...]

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


def _group_runs(sweep: Sweep) -> list[tuple[int, int, int, np.ndarray]]:
    """``(controller, td_capacity, save_every, runs)`` of each group, in a fixed order."""
    runs = np.arange(sweep.n_runs)
    multi = np.unravel_index(runs, sweep.shape)
    ctrl = multi[0]
    td = np.full(sweep.n_runs, int(sweep.scenario["gains"]["td_steps"]))
    for axis, idx in zip(sweep.axes, multi[1:]):
        if "td_steps" in axis.fields:
            td = np.asarray(axis.fields["td_steps"])[idx]
    save = np.zeros(sweep.n_runs, int)
    if sweep.save_every:
        save[runs % sweep.save_stride == 0] = sweep.save_every
    out = []
    for c in range(len(sweep.controllers)):
        for t in np.unique(td[ctrl == c]):
            for s in np.unique(save[(ctrl == c) & (td == t)]):
                sel = (ctrl == c) & (td == t) & (save == s)
                out.append((c, int(t), int(s), runs[sel]))
    return out


def bytes_per_run(sweep: Sweep, controller: Controller, td_capacity: int, save_every: int) -> int:
    """Estimated memory of one run in a batch (module docstring)."""
    import jax

    from ..disturbance import run_key
    from ..params import params_from_scenario
    from ..rollout import init_state
    from ..simulate import make_config

    cfg = make_config(sweep.scenario, law=controller.law, feedback=controller.feedback, dt=sweep.dt,
                      duration=sweep.duration, buffer_capacity=td_capacity, law_options=dict(controller.options))  # fmt: skip
    itemsize = 8 if sweep.x64 else 4

    def state():
        import jax.numpy as jnp

        params = params_from_scenario(sweep.scenario, jnp.float64 if sweep.x64 else jnp.float32)
        return init_state(cfg, params, run_key(0, 0))

    carry = sum(math.prod(leaf.shape) * leaf.dtype.itemsize for leaf in jax.tree.leaves(jax.eval_shape(state)))
    m, n_leaders = int(sweep.scenario["n_followers"]), int(sweep.scenario["n_leaders"])
    n_saved = sweep.n_steps // save_every if save_every else 0
    records = n_saved * (11 * m * 3 + n_leaders * 3 + 1) * itemsize
    return int(3 * carry + 2.5 * records)


def _balanced(n: int, target: int) -> int:
    return math.ceil(n / math.ceil(n / max(1, target)))


def _build(sweep: Sweep, sizes: list[int] | None, chunk_size: int | None, max_memory: int, cap: int) -> Plan:
    groups: list[Group] = []
    chunks: list[Chunk] = []
    for g, (c, td, save, runs) in enumerate(_group_runs(sweep)):
        controller = sweep.controllers[c]
        if sizes is not None:
            size = sizes[g]
        elif chunk_size is not None:
            size = min(chunk_size, len(runs))
        else:
            fit = max(1, max_memory // bytes_per_run(sweep, controller, td, save))
            size = _balanced(len(runs), min(fit, cap))
        group = Group(g, controller, td, save, runs, int(size))
        groups.append(group)
        for start in range(0, len(runs), group.chunk_size):
            chunks.append(Chunk(len(chunks), g, runs[start : start + group.chunk_size]))
    return Plan(tuple(groups), tuple(chunks))


def make_plan(
    sweep: Sweep,
    *,
    chunk_size: int | None = None,
    max_memory: int = DEFAULT_MEMORY,
    n_devices: int = 1,
    platform: str = "cpu",
) -> Plan:
    """Groups and chunks of ``sweep`` (module docstring); ``chunk_size`` overrides the sizing."""
    if chunk_size is not None and chunk_size < 1:
        raise ValueError(f"chunk_size must be >= 1 (got {chunk_size})")
    cap = RUNS_PER_DEVICE.get(platform, RUNS_PER_ACCELERATOR) * max(1, n_devices)
    return _build(sweep, None, chunk_size, int(max_memory), cap)


def plan_from_record(sweep: Sweep, record: dict[str, Any]) -> Plan:
    """Rebuild the plan recorded in a manifest (same groups, the recorded chunk sizes)."""
    sizes = [int(g["chunk_size"]) for g in record["groups"]]
    plan = _build(sweep, sizes, None, 0, 0)
    if plan.record() != record:
        raise ValueError("the recorded plan does not match this sweep")
    return plan


def chunk_inputs(sweep: Sweep, group: Group, runs: np.ndarray, n_devices: int = 1):
    """``(batch, keys, size)`` of one call: field arrays and ``(size, 2)`` keys for ``runs``
    padded (with the last run) to the group's chunk size rounded up to a multiple of ``n_devices``."""
    import jax
    import jax.numpy as jnp

    from ..disturbance import run_key

    size = math.ceil(group.chunk_size / n_devices) * n_devices
    padded = np.concatenate([runs, np.repeat(runs[-1:], size - len(runs))])
    multi = np.unravel_index(padded, sweep.shape)
    batch: dict[str, np.ndarray] = {}
    ids = padded
    for axis, idx in zip(sweep.axes, multi[1:]):
        for field, values in axis.fields.items():
            batch[field] = np.asarray(values)[idx]
    if sweep.common_disturbance:
        seed_axes = [i for i, a in enumerate(sweep.axes) if a.name == "seed"]
        ids = sweep.axes[seed_axes[0]].labels[multi[1 + seed_axes[0]]] if seed_axes else np.zeros_like(padded)
    seeds = jnp.full(size, sweep.seed, jnp.uint32)
    keys = jax.vmap(run_key)(seeds, jnp.asarray(np.asarray(ids, np.int64), jnp.uint32))
    return batch, keys, size


def estimate(sweep: Sweep, plan: Plan, n_devices: int, platform: str, rate: float | None = None) -> dict[str, Any]:
    """Memory per chunk and a rough time for ``--dry-run`` (``rate``: run-steps/s per device)."""
    memory = max(
        bytes_per_run(sweep, g.controller, g.td_capacity, g.save_every)
        * math.ceil(g.chunk_size / n_devices)
        * n_devices
        for g in plan.groups
    )
    rate = rate or NOMINAL_RATE.get(platform)
    run_steps = sweep.n_runs * sweep.n_steps
    seconds = run_steps / (rate * n_devices) + NOMINAL_COMPILE_S * len(plan.groups) if rate else None
    return {"chunk_bytes": memory, "run_steps": run_steps, "seconds": seconds, "rate_per_device": rate}
