"""Where a step's time goes: parts of the step removed in turn, timed against the whole step.

    python -m benchmarks.profile [--batch 4096] [--steps 1000] [--repeats 7] [--json FILE]

The paper scenario (state-feedback PNDSC, float32, RK4) is compiled once whole and once per
variant with one part taken out, and the compiled calls are timed alternately in this
process (median of ``--repeats`` each), so that a change of the machine's load shifts them
alike. A part's share is ``1 - t(without) / t(whole)``. The variants:

- ``noise``: no disturbance (``RunConfig.disturbance=False``: no threefry, no ``erfinv``);
- ``rk4_stages``: the Euler plant (``integrator="euler"``), i.e. RK4's three extra stages;
- ``nn_update``: the update law's weights, NN output and weight-step norm replaced by a
  cheap stand-in of the same shapes (the basis is still computed and used).

Shares overlap a little (removing one part changes how XLA fuses the rest), so they need
not add up; they are a guide to where to look, not an exact decomposition.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time


def _stand_in_update(buffer, k, td_steps, kappa, Gamma, phi, signal):
    """Same outputs as ``iterative_update`` without touching the weights (``nn_update`` variant)."""
    return buffer, phi[:, :3] * signal, signal[0, 0] * 0.0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.profile", description=__doc__.split("\n\n")[0])
    p.add_argument("--batch", type=int, default=4096)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--devices", type=int, default=None, help="CPU host devices (default: one per core)")
    p.add_argument("--json", metavar="FILE", help="write the results as JSON here")
    args = p.parse_args(argv)

    from .throughput import host_devices

    devices = host_devices(args.devices)
    import jax

    from auvjax import engine
    from auvjax.laws import pndsc as pndsc_mod

    from .throughput import Bench, _machine, write_results

    bench = Bench("state", False, (), args.steps, 0.2)
    params, in_axes, keys = bench.inputs(args.batch)

    def compiled(cfg):
        jax.clear_caches()
        return engine.run_batch.lower(cfg, params, in_axes, keys).compile()

    calls = {
        "whole": compiled(bench.cfg),
        "noise": compiled(dataclasses.replace(bench.cfg, disturbance=False)),
        "rk4_stages": compiled(dataclasses.replace(bench.cfg, integrator="euler")),
    }
    real_update = pndsc_mod.iterative_update
    pndsc_mod.iterative_update = _stand_in_update
    try:
        calls["nn_update"] = compiled(bench.cfg)
    finally:
        pndsc_mod.iterative_update = real_update
    times = {name: [] for name in calls}
    for call in calls.values():
        jax.block_until_ready(call(params, keys))  # warm-up
    for _ in range(args.repeats):
        for name, call in calls.items():
            t0 = time.perf_counter()
            jax.block_until_ready(call(params, keys))
            times[name].append(time.perf_counter() - t0)
    median = {name: statistics.median(t) for name, t in times.items()}
    whole = median["whole"]
    result = {
        "machine": _machine(jax),
        "settings": vars(args) | {"devices": devices},
        "run_steps_per_s": args.batch * args.steps / whole,
        "share": {name: 1.0 - median[name] / whole for name in calls if name != "whole"},
        "seconds": times,
    }
    print(f"whole step: {result['run_steps_per_s']:.3g} run-steps/s (B={args.batch}, {args.steps} steps)")
    for name, share in result["share"].items():
        print(f"  {name:11s} {100 * share:5.1f} % of the step")
    if args.json:
        print(f"wrote {write_results(args.json, result)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
