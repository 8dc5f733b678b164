"""Cost of the engine against the fleet size M, all in one process.

    python -m benchmarks.scaling --json benchmarks/results/scaling.json   # M = 5 ... 100, a few minutes on 2 cores
    python -m benchmarks.scaling --full                                   # M = 5 ... 1000 (long: the compile grows with M)
    python -m benchmarks.scaling --fleet 5,50,200 --topology geometric

What is measured, for each fleet size M (``--fleet``; M = 5 is measured first, and added if
not listed, as the reference of the ratios): the generated fleet
:func:`auvjax.fleet.fleet_scenario` (M followers on a grid inside the triangle of 3 leaders,
a k-nearest-neighbour graph with k = 3 by default, ``--topology``/``--k``), state-feedback
PNDSC in float32 with RK4, dt = 1 ms, disturbance on, the metrics of docs/model.md §11 with a tail
window of 20 % of the ``--steps`` steps (500 by default), on a batch of B runs that differ in
their disturbance seed only (``simulate_batch(scenario, seeds=range(B))``; B = 512 up to
M = 100, then ``51200 // M`` rounded down to a multiple of 16, so that a call does about the
same work; ``--batch`` fixes it), sharing one graph, or with ``--topologies T`` over T graphs
(the generator's seeds 0..T-1; run i has graph i mod T, as a sweep's topology axis gives each
run its own). The inputs are built by the functions
:func:`auvjax.simulation.simulate_batch` uses, and its one compiled call
(:data:`auvjax.engine.run_batch`) is timed:

- host: seconds to generate the scenario, and to check it (``auvjax.validate``, which
  every ``simulate_batch`` call repeats);
- compile time apart from run time (``run_batch.lower(...).compile()``);
- follower-steps/s (B x steps x M / wall time) and run-steps/s, each the median of
  ``--repeats`` timed calls after one warm-up call, every call ended by
  ``block_until_ready``; the ratio of follower-steps/s to M = 5's;
- memory: XLA's buffer assignment of the compiled call (arguments + outputs + temporaries +
  code), also divided by B (which counts the shared graph and a chunk's temporaries B times
  over: the runs step a chunk at a time); one run's loop state and one graph's arrays, from
  their shapes (:func:`state_and_graph_bytes`); the process's resident set after the calls and its peak so far
  (the peak only grows: M ascends);
- with ``--flops``, XLA's cost analysis of one batch-minor step (``auvjax.core.step`` on a
  chunk of 64 runs, outside any loop, as ``benchmarks.throughput`` counts it) per
  follower-step: flat in M where the work per follower is, growing where it is not;
- the device kind and count (on CPU, ``--devices N`` host devices, by default one per core,
  are set up before JAX starts; the engine splits a batch evenly over them).

The JSON (``--json``) is rewritten after every fleet size, with ``"complete": false`` until
the last one is done, so an interrupted run keeps what it measured.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

from .throughput import _machine, _median_time, write_results

DEFAULT_FLEET = (5, 10, 20, 50, 100)
FULL_FLEET = (5, 10, 20, 50, 100, 200, 500, 1000)
#: Follower-runs per call beyond M = 100: B = WORK // M (B = 512 up to M = 100).
WORK = 512 * 100


def default_batch(m: int) -> int:
    """B for fleet size ``m`` (module docstring): 512 up to M = 100, then about 51200 / M."""
    return 512 if m <= 100 else max(16, WORK // m // 16 * 16)


def _ints(text: str) -> tuple[int, ...]:
    return tuple(int(x) for x in text.split(",") if x.strip())


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m benchmarks.scaling", description=__doc__.split("\n\n")[0])
    p.add_argument("--json", metavar="FILE", help="write the results as JSON here")
    p.add_argument(
        "--fleet", type=_ints, help=f"comma-separated fleet sizes M (default {','.join(map(str, DEFAULT_FLEET))})"
    )
    p.add_argument("--full", action="store_true", help=f"M = {','.join(map(str, FULL_FLEET))}")
    p.add_argument("--batch", type=int, default=None, help="runs per call for every M (default: default_batch(M))")
    p.add_argument("--steps", type=int, default=500, help="steps per run (dt = 1 ms; default 500)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls per figure (median; default 3)")
    p.add_argument("--topology", choices=("knn", "geometric"), default="knn", help="the fleet's graph (default knn)")
    p.add_argument("--k", type=int, default=3, help="neighbours per follower with --topology knn (default 3)")
    p.add_argument("--leaders", type=int, default=3, help="leaders, at the vertices of a regular polygon (default 3)")
    p.add_argument(
        "--sums",
        choices=("auto", "dense", "edges"),
        default="auto",
        help="neighbour sums: as simulate_batch chooses (auvjax.graph.edge_capacity; default), dense, or edge lists",
    )
    p.add_argument(
        "--topologies",
        type=int,
        default=1,
        help="distinct graphs in a call (seeds 0..T-1 of the generator, run i has graph i mod T; default 1: shared)",
    )
    p.add_argument("--devices", type=int, default=None, help="CPU host devices (default: one per core); ignored on GPU")
    p.add_argument(
        "--flops", action="store_true", help="also XLA's op count of one step per follower (one more compile)"
    )
    args = p.parse_args(argv)
    if args.fleet and args.full:
        p.error("give --fleet or --full, not both")
    fleet = args.fleet or (FULL_FLEET if args.full else DEFAULT_FLEET)
    if any(m < 1 for m in fleet) or (args.batch is not None and args.batch < 1) or min(args.steps, args.repeats) < 1:
        p.error("fleet sizes, --batch, --steps and --repeats must be >= 1")
    if args.topologies < 1:
        p.error("--topologies must be >= 1")
    args.fleet = (5,) + tuple(sorted(set(fleet) - {5}))  # the reference first, then ascending
    return args


def _rss_bytes() -> int | None:
    try:
        return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def _xla_bytes(compiled) -> int | None:
    mem = compiled.memory_analysis()
    if mem is None:
        return None
    fields = ("argument_size_in_bytes", "output_size_in_bytes", "temp_size_in_bytes", "generated_code_size_in_bytes")
    return sum(getattr(mem, f, 0) or 0 for f in fields)


def measure(m: int, args) -> dict:
    """One fleet size: host checks, compile, timed calls, memory (module docstring)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import auvjax
    from auvjax.comm_scenario import uses_comm
    from auvjax.core import METRICS
    from auvjax.disturbance import run_key
    from auvjax.engine import run_batch
    from auvjax.fleet import fleet_scenario
    from auvjax.graph import edge_capacity, edge_lists
    from auvjax.params import batch_params, params_from_scenario
    from auvjax.sharding import shard_batch

    batch = args.batch or default_batch(m)
    duration = args.steps * 1e-3
    t0 = time.perf_counter()
    options = {"k": args.k} if args.topology == "knn" else {}
    scenario = fleet_scenario(m, args.leaders, topology=args.topology, **options)
    graphs = [scenario["adjacency"]] + [
        fleet_scenario(m, args.leaders, topology=args.topology, seed=i, **options)["adjacency"]
        for i in range(1, args.topologies)
    ]
    scenario = auvjax.apply_overrides(scenario, [f"time.tail_window={0.2 * duration}"])
    generate_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    auvjax.validate(scenario)  # what simulate_batch checks on every call
    validate_s = time.perf_counter() - t0
    assert not uses_comm(scenario)
    a = np.asarray(scenario["adjacency"])
    edges = int(np.count_nonzero(a))

    # simulate_batch(scenario, seeds=np.arange(batch), duration=duration), its compiled call apart
    per_run = np.asarray(graphs, float)[np.arange(batch) % args.topologies] if args.topologies > 1 else None
    every = np.asarray(graphs)
    capacity = edge_capacity(every, m) if args.sums == "auto" else 0 if args.sums == "dense" else dense_free(every, m)
    cfg = auvjax.make_config(scenario, duration=duration, edges=capacity)
    base = params_from_scenario(scenario, jnp.float32)
    fields = {} if per_run is None else {"adjacency": per_run}
    if capacity:  # the graphs as edge lists, O(M K) per run
        base = base._replace(adjacency=edge_lists(a, m, capacity, jnp.float32))
        fields = {k: edge_lists(v, m, capacity, jnp.float32) for k, v in fields.items()}
    params, in_axes, _ = batch_params(base, fields)
    keys = jax.vmap(run_key)(jnp.zeros(batch, jnp.uint32), jnp.arange(batch, dtype=jnp.uint32))
    params, keys = shard_batch(params, in_axes, keys)
    t0 = time.perf_counter()
    compiled = run_batch.lower(cfg, params, in_axes, keys, reducers=METRICS).compile()
    compile_s = time.perf_counter() - t0

    out = {}

    def call():
        out["metrics"] = jax.block_until_ready(compiled(params, keys))[0]

    call()  # warm-up
    wall, walls, cpus = _median_time(call, args.repeats)
    metrics = {k: np.asarray(v) for k, v in out["metrics"].items()}
    xla = _xla_bytes(compiled)
    state_b, graph_b = state_and_graph_bytes(cfg, base)
    rs = batch * args.steps
    cost = step_cost(cfg, scenario) if args.flops else {}
    return cost | {
        "followers": m,
        "leaders": args.leaders,
        "edges": edges,
        "neighbour_sums": f"edge lists (K = {capacity})" if capacity else "dense",
        "batch": batch,
        "topologies": args.topologies,
        "steps": args.steps,
        "generate_s": generate_s,
        "validate_s": validate_s,
        "compile_s": compile_s,
        "run_s": wall,
        "run_s_repeats": walls,
        "cpu_s_repeats": cpus,
        "run_steps_per_s": rs / wall,
        "follower_steps_per_s": rs * m / wall,
        "xla_memory_bytes": xla,
        "xla_memory_per_run_bytes": None if xla is None else xla / batch,
        "state_bytes_per_run": state_b,
        "graph_bytes": graph_b,
        "rss_bytes": _rss_bytes(),
        "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
        "diverged": int(np.sum(metrics["diverged"])),
        "e_peak_median": float(np.nanmedian(metrics["e_peak"])),
    }


def state_and_graph_bytes(cfg, base) -> tuple[int, int]:
    """Bytes of one run's loop state (what a chunk holds per run while it steps: vehicles,
    controllers, predictors, ring buffers, key, accumulators), and of one graph as the run's
    parameters carry it: with edge lists their :class:`~auvjax.graph.EdgeLists` (``O(M (K + L))``);
    dense, the ``(N, N)`` adjacency and what :func:`auvjax.core.run_graph` derives from it
    (the ``M x M`` follower block, ``H``)."""
    import jax
    import jax.numpy as jnp

    from auvjax.core import init_state, run_graph
    from auvjax.disturbance import run_key
    from auvjax.graph import EdgeLists

    def nbytes(tree) -> int:
        return sum(x.size * jnp.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree))

    state = jax.eval_shape(lambda p: init_state(cfg, p, run_key(0, 0)), base)  # as auvjax.sweep.plan sizes a run
    if isinstance(base.adjacency, EdgeLists):
        return nbytes(state), nbytes(base.adjacency)
    graph = jax.eval_shape(lambda p: run_graph(p, cfg.edges), base)
    return nbytes(state), nbytes(graph) + nbytes(base.adjacency)


def dense_free(a, m: int) -> int:
    """In-edge capacity for ``--sums edges``: the most followers any follower hears (at least 1)."""
    import numpy as np

    return max(1, int((np.asarray(a)[:m, :m] != 0).sum(axis=1).max()))


def step_cost(cfg, scenario, chunk: int = 64) -> dict:
    """XLA's cost analysis of one batch-minor step on ``chunk`` runs, per follower-step."""
    from functools import partial

    import jax
    import jax.numpy as jnp

    from auvjax.core import _init, run_graph, step
    from auvjax.disturbance import run_key
    from auvjax.layout import to_batch_minor
    from auvjax.params import batch_params, params_from_scenario

    m = int(scenario["n_followers"])
    params, in_axes, _ = batch_params(params_from_scenario(scenario, jnp.float32), {})
    bm = to_batch_minor(params, in_axes)
    keys = jax.vmap(run_key)(jnp.zeros(chunk, jnp.uint32), jnp.arange(chunk, dtype=jnp.uint32))
    state = jax.jit(partial(_init, cfg), static_argnums=2)(bm, jnp.moveaxis(keys, 0, -1), (chunk,))
    graph = jax.jit(run_graph, static_argnums=1)(bm, cfg.edges)
    compiled = jax.jit(lambda s: step(cfg, bm, graph, s)[0]).lower(state).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    return {
        "flops_per_follower_step": float(cost.get("flops", float("nan"))) / chunk / m,
        "bytes_accessed_per_follower_step": float(cost.get("bytes accessed", float("nan"))) / chunk / m,
        "chunk": chunk,
    }


def _table(rows: list[dict]) -> str:
    head = f"{'M':>5} {'edges':>6} {'B':>5} {'compile s':>9} {'run s':>7} {'follower-steps/s':>16} {'vs M=5':>7} "
    lines = [head + f"{'XLA MiB':>8} {'KiB/run':>8} {'state KiB':>9} {'graph MiB':>9} {'RSS MiB':>8} {'check s':>7}"]
    if rows and "flops_per_follower_step" in rows[0]:
        lines[0] += f" {'op/f-step':>9}"
    for r in rows:
        xla = r["xla_memory_bytes"]
        lines.append(
            f"{r['followers']:>5} {r['edges']:>6} {r['batch']:>5} {r['compile_s']:9.1f} {r['run_s']:7.2f} "
            f"{r['follower_steps_per_s']:16.3g} {r['ratio_vs_m5']:7.3f} "
            + (f"{xla / 2**20:8.1f} {xla / r['batch'] / 2**10:8.1f}" if xla is not None else f"{'-':>8} {'-':>8}")
            + f" {r['state_bytes_per_run'] / 2**10:9.1f} {r['graph_bytes'] / 2**20:9.2f}"
            + f" {(r['rss_bytes'] or 0) / 2**20:8.0f} {r['validate_s']:7.2f}"
            + (f" {r['flops_per_follower_step']:9.0f}" if "flops_per_follower_step" in r else "")
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    args = _parse(argv)
    from auvjax.sharding import usable_cores, use_host_devices

    if args.devices is None:
        args.devices = usable_cores()
    use_host_devices(args.devices)  # before JAX starts; a GPU run ignores host devices
    import jax

    jax.config.update("jax_enable_x64", False)
    machine = _machine(jax)
    settings = {k: v for k, v in vars(args).items() if k != "json"}
    results = {"machine": machine, "settings": settings, "complete": False, "rows": []}
    print(
        f"# {machine['device_count']} x {machine['device_kind']} ({machine['platform']}), jax {machine['jax']}, "
        f"load average {machine['loadavg_start'][0]:.2f}",
        flush=True,
    )
    for m in args.fleet:
        row = measure(m, args)
        row["ratio_vs_m5"] = row["follower_steps_per_s"] / (results["rows"] or [row])[0]["follower_steps_per_s"]
        results["rows"].append(row)
        print(
            f"M={m} B={row['batch']}: {row['follower_steps_per_s']:.3g} follower-steps/s "
            f"({row['ratio_vs_m5']:.3f} x M=5), compile {row['compile_s']:.1f} s, {row['diverged']} diverged",
            flush=True,
        )
        if args.json:  # after every fleet size: an interrupted run keeps what it measured
            write_results(args.json, results)
    machine["loadavg_end"] = os.getloadavg()
    results["complete"] = True
    print(_table(results["rows"]))
    print(f"# load average at the end {machine['loadavg_end'][0]:.2f}")
    if args.json:
        print(f"wrote {write_results(args.json, results)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
