"""The reverse-mode gradient with each step's intermediates stored or rematerialised, A/B in one process.

    python -m benchmarks.remat [--batches 64,128,256,1024] [--steps 2000] [--f32] [--repeats 3] [--json FILE]

For each batch size, the jitted ``value_and_grad`` of the tuning cost
(:mod:`auvjax.tune.objective`: the six fleet gains of the paper scenario, state-feedback
PNDSC, nested ``jax.checkpoint`` with chunks of ``round(sqrt(steps))`` steps, the held loop)
is compiled twice: with :data:`auvjax.core.REMAT_WIDTH` out of reach (every step's
intermediates stored in the recomputed chunk) and at 1 (every step rematerialised in the
backward pass, whatever the width). The two programs and the forward engine on the same batch
are then called alternately, ``--repeats`` rounds, so that a change of the machine's load
shifts them alike; reported are the median seconds per call, their ratio, each one's speed
over the forward engine's, XLA's temporary memory, and how far the values and gradients of
the two forms are apart. The engine itself picks the rematerialised form on CPU chunks of
``REMAT_WIDTH`` runs or more (a chunk is at most :data:`auvjax.engine.CHUNK` runs).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.remat", description=__doc__.split("\n\n")[0])
    p.add_argument("--batches", default="64,128,256,1024", help="comma-separated batch sizes")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--f32", action="store_true", help="float32 (default float64)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--devices", type=int, default=None, help="CPU host devices (default: one per core)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON here")
    args = p.parse_args(argv)

    from .throughput import GradBench, _machine, host_devices, write_results

    host_devices(args.devices)
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", not args.f32)
    from auvjax import core
    from auvjax.tune import objective
    from auvjax.tune.diffrollout import default_chunk

    machine = _machine(jax)
    bench = GradBench("state", not args.f32, (), "reverse", args.steps, 0.2)
    width = core.REMAT_WIDTH
    rows = []
    print(
        f"# {machine['device_count']} x {machine['device_kind']}, jax {machine['jax']}, {args.steps} steps, "
        f"{'float32' if args.f32 else 'float64'}, checkpoint chunk {default_chunk(args.steps)}"
    )
    print(
        f"{'B':>6} {'stored s':>9} {'remat s':>8} {'speed-up':>8} {'stored/fwd':>10} {'remat/fwd':>9} "
        f"{'MiB stored':>10} {'MiB remat':>9} {'grad rel diff':>13}"
    )
    try:
        for batch in (int(b) for b in args.batches.split(",")):
            cfg, spec, chunk, call_args = bench.grad_inputs(batch)
            programs = {}
            for form, w in (("stored", 10**9), ("remat", 1)):
                core.REMAT_WIDTH = w  # read when the loop is traced
                jax.clear_caches()
                programs[form] = objective.value_and_grad.lower(*call_args, cfg=cfg, spec=spec, chunk=chunk).compile(
                    objective.compiler_options()
                )
            core.REMAT_WIDTH = width
            forward = bench._forward_call(batch)
            out = {form: jax.block_until_ready(prog(*call_args)) for form, prog in programs.items()}
            walls = {"stored": [], "remat": [], "forward": []}
            for _ in range(args.repeats):
                for form, prog in programs.items():
                    t0 = time.perf_counter()
                    jax.block_until_ready(prog(*call_args))
                    walls[form].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                forward()
                walls["forward"].append(time.perf_counter() - t0)
            med = {k: statistics.median(v) for k, v in walls.items()}
            (v_s, _), g_s = out["stored"]
            (v_r, _), g_r = out["remat"]
            grad_diff = max(
                float(jnp.max(jnp.abs(a - b) / jnp.maximum(jnp.abs(a), jnp.finfo(a.dtype).tiny)))
                for a, b in zip(jax.tree.leaves(g_s), jax.tree.leaves(g_r), strict=True)
            )
            mib = {k: prog.memory_analysis().temp_size_in_bytes / 2**20 for k, prog in programs.items()}
            row = {
                "batch": batch,
                "stored_s": med["stored"],
                "remat_s": med["remat"],
                "forward_s": med["forward"],
                "speedup": med["stored"] / med["remat"],
                "stored_over_forward": med["forward"] / med["stored"],
                "remat_over_forward": med["forward"] / med["remat"],
                "temp_mib": mib,
                "value_rel_diff": float(abs(v_s - v_r) / abs(v_s)),
                "grad_max_rel_diff": grad_diff,
                "repeats": walls,
                "loadavg": os.getloadavg(),
            }
            rows.append(row)
            print(
                f"{batch:>6} {med['stored']:9.3f} {med['remat']:8.3f} {row['speedup']:8.2f} "
                f"{row['stored_over_forward']:10.3f} {row['remat_over_forward']:9.3f} "
                f"{mib['stored']:10.0f} {mib['remat']:9.0f} {grad_diff:13.1e}"
            )
    finally:
        core.REMAT_WIDTH = width
        if args.json:
            settings = {k: v for k, v in vars(args).items() if k != "json"}
            write_results(args.json, {"machine": machine, "settings": settings, "rows": rows})
    print(f"# load average at the end {os.getloadavg()[0]:.2f}; the engine rematerialises on chunks of >= {width} runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
