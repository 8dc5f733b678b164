"""The CI benchmark: a few seconds, and a failure only on a gross regression of a ratio.

    python -m benchmarks.ci [--json benchmarks/results/ci.json] [--min-ratio 50]

Times the engine (paper scenario, state-feedback PNDSC, float32, RK4, ``--batch`` runs of
``--steps`` steps, on the default device) and baseline (a), the per-run NumPy loop of
:mod:`benchmarks.numpy_loop`, in the same process, and fails (exit 1) when the engine is
less than ``--min-ratio`` times faster per run-step. A ratio measured in one process is
robust to a slow or busy machine, which an absolute time is not; the threshold sits far
below the ratio the engine reaches (several hundred on 2 CPU cores), so only a real
regression (a lost vectorisation, a per-step host round trip) trips it. The JSON artifact
goes to ``benchmarks/results/`` (git-ignored); one summary line goes to stdout.
"""

from __future__ import annotations

import argparse
import os
import sys


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.ci", description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--json", default="benchmarks/results/ci.json", metavar="FILE", help="artifact (default %(default)s)"
    )
    p.add_argument("--batch", type=int, default=1024)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--numpy-steps", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--min-ratio", type=float, default=50.0, help="fail below this engine / NumPy ratio (default 50)")
    args = p.parse_args(argv)

    import jax

    from .numpy_loop import simulate_numpy
    from .throughput import Bench, _machine, _median_time, write_results

    machine = _machine(jax)
    bench = Bench("state", False, (), args.steps, 0.2)
    engine = bench.measure(args.batch, args.repeats)
    simulate_numpy(bench.scenario, 20)  # warm-up
    wall, walls, _ = _median_time(lambda: simulate_numpy(bench.scenario, args.numpy_steps, seed=1), args.repeats)
    numpy_rate = args.numpy_steps / wall
    ratio = engine["run_steps_per_s"] / numpy_rate
    ok = ratio >= args.min_ratio
    machine["loadavg_end"] = os.getloadavg()
    result = {
        "machine": machine,
        "engine": engine,
        "numpy_loop": {"run_steps_per_s": numpy_rate, "steps": args.numpy_steps, "run_s_repeats": walls},
        "ratio": ratio,
        "min_ratio": args.min_ratio,
        "passed": ok,
    }
    path = write_results(args.json, result)
    print(
        f"ci-benchmark {'OK' if ok else 'FAILED'}: engine {engine['run_steps_per_s']:.3g} run-steps/s "
        f"(B={args.batch}, {args.steps} steps, {machine['device_count']} {machine['platform']} device(s), compile "
        f"{engine['compile_s']:.1f} s) vs NumPy loop {numpy_rate:.3g}: {ratio:.0f}x (must be >= {args.min_ratio:.0f}x); "
        f"load {machine['loadavg_start'][0]:.1f}; wrote {path}"
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
