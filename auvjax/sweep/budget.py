"""The memory and time budget of a sweep: what one run, one chunk and the merged results need,
and the refusals (one line each) of what cannot fit, before anything is allocated.

Contract::

    bytes_per_run(sweep, controller, td_capacity, save_every) -> int   # one run in a batch
    check_ring(sweep, parts, max_memory, platform)                      # SweepError: a ring buffer too big
    check_memory(sweep, plan, per_run, max_memory, n_devices, platform) # SweepError: a run or a chunk too big
    estimate(sweep, plan, n_devices, platform, rate=None) -> dict       # --dry-run's memory and time
    records_bytes(sweep) / results_bytes(sweep) -> int                  # the merged records / results
    check_results_size(sweep, memory=None) -> int                       # or SweepError when too big

The estimate of one run is calibrated on XLA's memory analysis: about 3x the scan carry
(its shapes from :func:`jax.eval_shape`, nothing compiled) plus 2.5x the saved records.
The planner (:mod:`auvjax.sweep.plan`) sizes its chunks with it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..sizes import format_bytes, machine_memory, td_buffer_bytes
from ..sizes import records_bytes as sample_bytes
from .spec import Controller, Sweep
from .toml import SweepError

DEFAULT_MEMORY = 2 * 1024**3
#: Nominal throughput per device for --dry-run estimates (float32 paper scenario: about
#: 3.7e6 run-steps/s per core of the 2-core development machine, docs/performance.md;
#: a rough, lower figure).
NOMINAL_RATE = {"cpu": 3e6}
NOMINAL_COMPILE_S = 3.0
#: Arrays of ``M x 3`` per saved sample in the sweep's estimates (an upper figure: the
#: records' arrays and the channel's and actuator's).
RECORD_ARRAYS = 11


def ring_capacity(sweep: Sweep) -> int:
    """Slots of the weight ring buffer every group runs with: the sweep's largest ``td_steps``
    (or its ``buffer_capacity``, when that is set and larger)."""
    td_axis = next((a for a in sweep.axes if "td_steps" in a.fields), None)
    if td_axis is None:
        largest = int(sweep.scenario["gains"]["td_steps"])
    else:
        largest = int(np.max(np.asarray(td_axis.fields["td_steps"], np.int64)))
    return max(largest, sweep.buffer_capacity or 1)


def bytes_per_run(sweep: Sweep, controller: Controller, td_capacity: int, save_every: int) -> int:
    """Estimated memory of one run in a batch (module docstring)."""
    import jax

    from ..core import MetricsReducer, init_state
    from ..disturbance import run_key
    from ..params import params_from_scenario
    from ..simulation import make_config

    cfg = make_config(
        sweep.scenario,
        law=controller.law,
        feedback=controller.feedback,
        dt=sweep.dt,
        duration=sweep.duration,
        buffer_capacity=td_capacity,
        law_options=dict(controller.options),
        min_period=sweep.min_period,
    )
    itemsize = 8 if sweep.x64 else 4

    def state():
        import jax.numpy as jnp

        params = params_from_scenario(sweep.scenario, jnp.float64 if sweep.x64 else jnp.float32)
        state = init_state(cfg, params, run_key(0, 0))
        return state, MetricsReducer().init(cfg, params, state)  # the scan carry: state and running metrics

    carry = sum(math.prod(leaf.shape) * leaf.dtype.itemsize for leaf in jax.tree.leaves(jax.eval_shape(state)))
    m, n_leaders = int(sweep.scenario["n_followers"]), int(sweep.scenario["n_leaders"])
    n_saved = sweep.n_steps // save_every if save_every else 0
    records = sample_bytes(m, n_leaders, n_saved, itemsize, RECORD_ARRAYS)
    return int(3 * carry + 2.5 * records)


def _where(sweep: Sweep) -> str:
    return f"{sweep.path}: " if sweep.path else ""


def _dims(sweep: Sweep) -> str:
    return " x ".join(f"{d} {s}" for d, s in zip(sweep.dims, sweep.shape))


def check_memory(sweep: Sweep, plan: Any, per_run: list[int], max_memory: int, n_devices: int, platform: str) -> None:
    """Refuse (:class:`SweepError`, one line) a run or a chunk that cannot fit before anything is allocated."""
    machine = machine_memory(platform)
    where = "this machine's" if platform == "cpu" else f"one {platform} device's"
    for group, need in zip(plan.groups, per_run):
        what = f"one run of {group.label} needs ~{format_bytes(need)}"
        fixes = []
        capacity = ring_capacity(sweep)
        if capacity > 1:
            ring = need - bytes_per_run(sweep, group.controller, 1, group.save_every)
            what += f" (~{format_bytes(ring)} of it the ring buffer of td_steps = {capacity} past weights)"
            fixes.append("lower td_steps")
        if group.save_every:
            fixes.append("save fewer samples (a larger [save] every)")
        fix = " or ".join(fixes or ["shorten the run"])
        if need > max_memory:
            raise SweepError(
                f"{_where(sweep)}{what}, more than the memory budget {format_bytes(max_memory)} "
                f"(--max-memory): {fix} or raise --max-memory"
            )
        if machine is not None and need > machine:
            raise SweepError(f"{_where(sweep)}{what}, more than {where} {format_bytes(machine)} of memory: {fix}")
        calls = math.ceil(group.chunk_size / n_devices) * n_devices
        share = need * calls // (1 if platform == "cpu" else n_devices)  # accelerators: each holds its shard
        if machine is not None and share > machine:
            raise SweepError(
                f"{_where(sweep)}a chunk of {calls} runs of {group.label} needs ~{format_bytes(share)}"
                f"{'' if platform == 'cpu' else ' per device'}, more than {where} {format_bytes(machine)} of memory: "
                "lower --chunk-size or --max-memory"
            )


def check_ring(sweep: Sweep, parts: list, max_memory: int, platform: str) -> None:
    """Refuse a td_steps whose ring buffer alone cannot fit, before tracing anything to size a run."""
    m, hidden = int(sweep.scenario["n_followers"]), int(sweep.scenario["nn"]["n_hidden"])
    machine = machine_memory(platform)
    where = "this machine's" if platform == "cpu" else f"one {platform} device's"
    for c, td, _, _ in parts:
        ring = 3 * td_buffer_bytes(m, hidden, td, 8 if sweep.x64 else 4)  # as bytes_per_run: ~3x the carry
        what = (
            f"{_where(sweep)}one run of {sweep.controllers[c].label} td_steps={td} needs "
            f"~{format_bytes(ring)} or more (~{format_bytes(ring)} of it the ring buffer of td_steps = {td} past weights)"
        )  # fmt: skip (one message)
        if ring > max_memory:
            raise SweepError(
                f"{what}, more than the memory budget {format_bytes(max_memory)} (--max-memory): "
                "lower td_steps or raise --max-memory"
            )  # fmt: skip (one message)
        if machine is not None and ring > machine:
            raise SweepError(f"{what}, more than {where} {format_bytes(machine)} of memory: lower td_steps")


def estimate(sweep: Sweep, plan: Any, n_devices: int, platform: str, rate: float | None = None) -> dict[str, Any]:
    """Memory per chunk and a rough time for ``--dry-run`` (``rate``: run-steps/s per device)."""
    memory = max(
        bytes_per_run(sweep, g.controller, ring_capacity(sweep), g.save_every)
        * math.ceil(g.chunk_size / n_devices)
        * n_devices
        for g in plan.groups
    )
    rate = rate or NOMINAL_RATE.get(platform)
    run_steps = sweep.n_runs * sweep.n_steps
    compiles = len({(g.controller.label, g.save_every) for g in plan.groups})  # td_steps shares a compile
    seconds = run_steps / (rate * n_devices) + NOMINAL_COMPILE_S * compiles if rate else None
    return {"chunk_bytes": memory, "run_steps": run_steps, "seconds": seconds, "rate_per_device": rate}


def records_bytes(sweep: Sweep) -> int:
    """Estimated size of the merged records (``records.nc``): saved runs x samples x values."""
    if not sweep.save_every:
        return 0
    itemsize = 8 if sweep.x64 else 4
    m, n_leaders = int(sweep.scenario["n_followers"]), int(sweep.scenario["n_leaders"])
    n_saved = -(-sweep.n_runs // sweep.save_stride)
    return n_saved * sample_bytes(m, n_leaders, sweep.n_steps // sweep.save_every, itemsize, RECORD_ARRAYS)


def results_bytes(sweep: Sweep) -> int:
    """Estimated size of the merged results in memory (``results.nc`` plus ``records.nc``): every
    run's metrics, its coordinates (run id and one label per dimension), its graph when a
    ``topology`` axis is swept, and the saved records (:func:`records_bytes`). The merge holds
    all of it at once, so it is what a sweep's size is checked against."""

    itemsize = 8 if sweep.x64 else 4
    m, n_leaders = int(sweep.scenario["n_followers"]), int(sweep.scenario["n_leaders"])
    # one value per metric, plus hull distance per follower and tau_peak per dof; diverged is a bool
    metrics = (max(len(c.metrics) for c in sweep.controllers) - 1 + m + 2) * itemsize + 1
    labels = 8 + 4 * max(len(c.label) for c in sweep.controllers) + sum(a.labels.dtype.itemsize for a in sweep.axes)
    graph = 4 * (m + n_leaders) ** 2 if any("adjacency" in a.fields for a in sweep.axes) else 0
    return sweep.n_runs * (metrics + labels + graph) + records_bytes(sweep)


def check_results_size(sweep: Sweep, memory: int | None = None) -> int:
    """:func:`results_bytes`, or :class:`SweepError` (one line) when more than ``memory``
    (default: :func:`machine_memory`)."""
    need = results_bytes(sweep)
    memory = machine_memory() if memory is None else memory
    if memory is not None and need > memory:
        saved = records_bytes(sweep)
        part = f" (~{format_bytes(saved)} of it saved records)" if saved else ""
        fix = "reduce axes, or split the sweep into several files"
        if saved:
            fix += ", or save fewer records ([save] runs, every)"
        raise SweepError(
            f"{_where(sweep)}sweep has {sweep.n_runs:.3g} runs ({_dims(sweep)}): the merged results need "
            f"~{format_bytes(need)}{part}, more than {format_bytes(memory)} of memory; {fix}"
        )
    return need
