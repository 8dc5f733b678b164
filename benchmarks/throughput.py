"""Throughput of the engine on the paper scenario, with baselines measured in the same process.

    python -m benchmarks.throughput --json benchmarks/results/throughput.json
    python -m benchmarks.throughput --quick            # a smaller grid, for a first look

What is measured (``--steps`` steps of the paper scenario, dt = 1 ms, disturbance on, the
metrics of docs/model.md §11 with a tail window of ``--tail-fraction`` of the horizon, 20 % as in the
paper's 20 s of 100 s): for state-feedback PNDSC in float32 with RK4 (the headline), output
feedback in float32, and state feedback in float64 (and further rows: thruster limits, the
channel, and docs/model.md §17's DSC, MBDSC and DOPNDSC, whose run-steps/s over PNDSC's at
each batch size are ``law_over_pndsc``), at batch sizes 1 ... 16384 (``--batches``),

- run-steps/s (runs x steps / wall time) and follower-steps/s (x M = 5), each the median of
  ``--repeats`` timed calls after one warm-up call, every call ended by ``block_until_ready``;
- compile time apart from run time (``lower().compile()``);
- memory: XLA's buffer assignment of the compiled call (arguments + outputs + temporaries)
  and the process's peak resident set;
- the device kind and count (on CPU, ``--devices N`` host devices, by default one per core,
  are set up before JAX starts; the engine splits a batch evenly over them).

Baselines, in the same process, as ratios of run-steps/s: (a) the per-run NumPy loop of
:mod:`benchmarks.numpy_loop`; (b) the engine's own per-run ``rollout`` under ``jax.jit``,
called from a Python loop over runs; (c) the NumPy loop with ``scipy.integrate.solve_ivp``
as the plant integrator (one call per step; see ``simulate_numpy(plant="solve_ivp")``).

Gradient rows (``--configs grad-state-f64,grad-fwd-state-f64,...``, not in the default set):
the gradient of the tuning cost (``auvjax tune``) through the same engine, reverse or forward
mode, against the forward engine on the same batch, dtype and horizon, in the same process
(:class:`GradBench`)::

    python -m benchmarks.throughput --configs grad-state-f64,grad-fwd-state-f64 --steps 10000 --batches 64,256 --no-baselines

FLOPs: XLA's cost analysis of one batch-minor step (``auvjax.core.step`` on a chunk of
runs, outside any loop, since XLA counts a loop body once), divided by the runs; times the
measured run-steps/s it gives the achieved FLOP rate, compared with the FP32 peak
``cores x clock x 2 FMA units x 16 lanes x 2`` (AVX-512; the clock is /proc/cpuinfo's).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

DEFAULT_BATCHES = (1, 4, 16, 64, 256, 1024, 4096, 16384)
QUICK_BATCHES = (1, 64, 1024, 4096)
#: label -> (feedback, x64, scenario --set overrides[, law]); the law is PNDSC unless named
CONFIGS = {
    "state-f32": ("state", False, ()),
    "output-f32": ("output", False, ()),
    "state-f64": ("state", True, ()),
    # docs/model.md §16: the thrust_limited scenario's saturation, rate limit and lag
    "thrusters-f32": (
        "state",
        False,
        ("actuators.tau_max=[540, 300, 150]", "actuators.rate_max=[1080, 600, 300]", "actuators.time_constant=0.1"),
    ),
    # docs/model.md §15: every link 64 steps late, every step sent (a ring of 65 slots per sender)
    "comm-delay64-f32": ("state", False, ("comm.delay_steps=64", "comm.max_delay_steps=64")),
    # acoustic delays (1500 m/s, 0.5 s modem latency: about 500 steps), up to 1000, a message each 100 steps
    "comm-acoustic-f32": (
        "state",
        False,
        (
            'comm.acoustic={"sound_speed": 1500.0, "base_delay_s": 0.5}',
            "comm.max_delay_steps=1000",
            "comm.period_steps=100",
        ),
    ),
    # docs/model.md §17's laws, against state-f32 (``law_over_pndsc``)
    "dsc-f32": ("state", False, (), "dsc"),
    "mbdsc-f32": ("state", False, (), "mbdsc"),
    "dopndsc-f32": ("state", False, (), "dopndsc"),
}


#: Gradient rows: label -> (feedback, x64, --set overrides, mode). Each row times the gradient
#: of the tuning cost (:mod:`auvjax.tune.objective`: the six fleet gains of
#: ``sweeps/tune/paper.toml``, 12 numbers) and the forward engine (``run_batch``, the metrics of
#: docs/model.md §11) on the same batch, dtype and horizon, in the same process, and reports gradient
#: run-steps/s over forward run-steps/s. ``reverse``: ``jax.value_and_grad`` with nested
#: checkpointing (chunk ``round(sqrt(steps))``); ``forward``: one vectorised ``jvp`` per entry of
#: ``theta`` (``[train] gradient = "forward"``). Not in the default set.
GRAD_CONFIGS = {
    "grad-state-f64": ("state", True, (), "reverse"),
    "grad-fwd-state-f64": ("state", True, (), "forward"),
    "grad-state-f32": ("state", False, (), "reverse"),
    "grad-fwd-state-f32": ("state", False, (), "forward"),
}
ALL_CONFIGS = {**CONFIGS, **{k: v[:3] for k, v in GRAD_CONFIGS.items()}}


def _parse(argv):
    p = argparse.ArgumentParser(prog="python -m benchmarks.throughput", description=__doc__.split("\n\n")[0])
    p.add_argument("--json", metavar="FILE", help="write the results as JSON here")
    p.add_argument("--steps", type=int, default=1000, help="steps per run (dt = 1 ms; default 1000)")
    p.add_argument("--batches", type=lambda s: tuple(int(x) for x in s.split(",")), help="comma-separated batch sizes")
    p.add_argument(
        "--configs",
        type=lambda s: tuple(s.split(",")),
        default=tuple(CONFIGS),
        help=f"subset of {','.join(ALL_CONFIGS)} (default: all but the grad-* rows)",
    )
    p.add_argument("--repeats", type=int, default=3, help="timed calls per figure (median; default 3)")
    p.add_argument("--tail-fraction", type=float, default=0.2, help="tail window as a fraction of the horizon")
    p.add_argument("--devices", type=int, default=None, help="CPU host devices (default: one per core); ignored on GPU")
    p.add_argument("--quick", action="store_true", help=f"batches {QUICK_BATCHES}, fewer baseline steps")
    p.add_argument("--no-baselines", action="store_true", help="engine figures only")
    p.add_argument("--numpy-steps", type=int, default=None, help="steps of the NumPy baseline runs")
    args = p.parse_args(argv)
    unknown = set(args.configs) - set(ALL_CONFIGS)
    if unknown:
        p.error(f"unknown configs {sorted(unknown)}: choose from {list(ALL_CONFIGS)}")
    if args.batches is None:
        args.batches = QUICK_BATCHES if args.quick else DEFAULT_BATCHES
    return args


def _median_time(fn, repeats: int) -> tuple[float, list[float], list[float]]:
    """Median wall seconds of ``fn()`` over ``repeats`` calls (after the caller's warm-up), with CPU seconds."""
    walls, cpus = [], []
    for _ in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), walls, cpus


def _machine(jax) -> dict:
    devices = jax.devices()
    info = {
        "platform": devices[0].platform,
        "device_kind": devices[0].device_kind,
        "device_count": len(devices),
        "cpu_cores": os.cpu_count(),
        "cpu_model": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "loadavg_start": os.getloadavg(),
    }
    try:
        text = Path("/proc/cpuinfo").read_text()
        info["cpu_model"] = next(
            line.split(":", 1)[1].strip() for line in text.splitlines() if line.startswith("model name")
        )
        info["cpu_mhz"] = float(next(line.split(":", 1)[1] for line in text.splitlines() if line.startswith("cpu MHz")))
        flags = next(line for line in text.splitlines() if line.startswith("flags"))
        info["avx512f"] = " avx512f " in flags + " "
    except (OSError, StopIteration, ValueError):
        pass
    return info


#: Vendor FP32 peaks (dense, no sparsity) of GPUs the harness may meet, GFLOP/s.
GPU_FP32_PEAK = {"H100": 67_000.0, "H200": 67_000.0, "A100": 19_500.0}


def _fp32_peak(machine: dict) -> dict | None:
    """FP32 peak: on CPU cores x clock x FMA units (2) x lanes (16 with AVX-512, 8 with AVX2) x 2."""
    if machine["platform"] == "gpu":
        for name, gflops in GPU_FP32_PEAK.items():
            if name in machine["device_kind"]:
                return {
                    "gflops": gflops * machine["device_count"],
                    "how": f"NVIDIA's datasheet FP32 peak of the {name} (SXM)",
                }
        return None
    if machine["platform"] != "cpu" or "cpu_mhz" not in machine:
        return None
    lanes = 16 if machine.get("avx512f") else 8
    per_cycle = 2 * lanes * 2
    gflops = machine["cpu_cores"] * machine["cpu_mhz"] / 1e3 * per_cycle
    return {
        "gflops": gflops,
        "how": f"{machine['cpu_cores']} cores x {machine['cpu_mhz'] / 1e3:.2f} GHz (/proc/cpuinfo) x 2 FMA units x "
        f"{lanes} fp32 lanes x 2 flop/FMA = {per_cycle} flop/cycle/core",
    }


class Bench:
    """The engine on the paper scenario for one (feedback, dtype) and varying batch sizes."""

    def __init__(self, feedback: str, x64: bool, sets: tuple, steps: int, tail_fraction: float, law: str = "pndsc"):
        import jax
        import jax.numpy as jnp

        import auvjax

        self.x64 = x64
        jax.config.update("jax_enable_x64", x64)
        self.jax, self.jnp = jax, jnp
        self.dtype = jnp.float64 if x64 else jnp.float32
        self.steps = steps
        duration = steps * 1e-3
        self.scenario = auvjax.apply_overrides(
            auvjax.paper_scenario(), [f"time.tail_window={tail_fraction * duration}", *sets]
        )
        self.cfg = auvjax.make_config(self.scenario, law=law, feedback=feedback, duration=duration)
        self.m = int(self.scenario["n_followers"])

    def inputs(self, batch: int):
        """A sweep of ``batch`` runs: k1 over [4, 6] and one seed per run, laid out over the devices."""
        import numpy as np

        from auvjax.disturbance import run_key
        from auvjax.params import batch_params, params_from_scenario
        from auvjax.sharding import shard_batch

        jax, jnp = self.jax, self.jnp
        base = params_from_scenario(self.scenario, self.dtype)
        params, in_axes, _ = batch_params(base, {"k1": np.linspace(4.0, 6.0, batch)})
        keys = jax.vmap(run_key)(jnp.arange(batch, dtype=jnp.uint32), jnp.zeros(batch, jnp.uint32))
        params, keys = shard_batch(params, in_axes, keys)
        return params, in_axes, keys

    def measure(self, batch: int, repeats: int) -> dict:
        from auvjax.engine import run_batch

        jax = self.jax
        jax.config.update("jax_enable_x64", self.x64)  # the configurations are interleaved
        params, in_axes, keys = self.inputs(batch)
        t0 = time.perf_counter()
        compiled = run_batch.lower(self.cfg, params, in_axes, keys).compile()
        compile_s = time.perf_counter() - t0

        def call():
            jax.block_until_ready(compiled(params, keys))

        call()  # warm-up
        wall, walls, cpus = _median_time(call, repeats)
        mem = compiled.memory_analysis()
        xla_bytes = None
        if mem is not None:
            xla_bytes = sum(
                getattr(mem, f, 0) or 0
                for f in (
                    "argument_size_in_bytes",
                    "output_size_in_bytes",
                    "temp_size_in_bytes",
                    "generated_code_size_in_bytes",
                )
            )
        rs = batch * self.steps
        stats = getattr(jax.devices()[0], "memory_stats", lambda: None)() or {}
        return {
            "batch": batch,
            "steps": self.steps,
            "compile_s": compile_s,
            "run_s": wall,
            "run_s_repeats": walls,
            "cpu_s_repeats": cpus,
            "run_steps_per_s": rs / wall,
            "follower_steps_per_s": rs * self.m / wall,
            "xla_memory_bytes": xla_bytes,
            "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
            "device_peak_bytes": stats.get("peak_bytes_in_use"),
        }

    def step_cost(self, chunk: int = 128) -> dict:
        """XLA's cost analysis of one batch-minor step on ``chunk`` runs, per run-step."""
        from functools import partial

        from auvjax.core import _init, run_graph, step
        from auvjax.layout import to_batch_minor

        jax, jnp = self.jax, self.jnp
        params, in_axes, keys = self.inputs(chunk)
        params = jax.device_get(params)
        bm = to_batch_minor(params, in_axes)
        key_bm = jnp.moveaxis(jnp.asarray(jax.device_get(keys)), 0, -1)

        state_fn = jax.jit(partial(_init, self.cfg), static_argnums=2)
        state = state_fn(bm, key_bm, (chunk,))
        graph = jax.jit(run_graph)(bm)
        compiled = jax.jit(lambda s: step(self.cfg, bm, graph, s)[0]).lower(state).compile()
        cost = compiled.cost_analysis()
        cost = cost[0] if isinstance(cost, list) else cost
        return {
            "flops_per_run_step": float(cost.get("flops", float("nan"))) / chunk,
            "transcendentals_per_run_step": float(cost.get("transcendentals", float("nan"))) / chunk,
            "bytes_accessed_per_run_step": float(cost.get("bytes accessed", float("nan"))) / chunk,
            "chunk": chunk,
            "note": "XLA HLO cost analysis of auvjax.core.step on batch-minor arrays (no loop); "
            "elementwise ops count 1 flop per element, transcendentals apart",
        }


class GradBench(Bench):
    """``value_and_grad`` of the tuning cost against the forward engine, same batch, dtype, horizon."""

    GAINS = ("k1", "k2", "xi_gain", "Gamma", "kappa", "gamma_filter")

    def __init__(self, feedback: str, x64: bool, sets: tuple, mode: str, steps: int, tail_fraction: float):
        super().__init__(feedback, x64, sets, steps, tail_fraction)
        self.mode = mode

    def _forward_call(self, batch: int):
        """A timed call of the forward engine on this batch (compiled once more: cheap next to the gradient)."""
        from auvjax.engine import run_batch

        params, in_axes, keys = self.inputs(batch)
        compiled = run_batch.lower(self.cfg, params, in_axes, keys).compile()
        self.jax.block_until_ready(compiled(params, keys))
        return lambda: self.jax.block_until_ready(compiled(params, keys))

    def grad_inputs(self, batch: int) -> tuple:
        """``(cfg, spec, chunk, args)`` of the tuning cost's ``value_and_grad`` on ``batch`` runs
        (``args``: the dynamic arguments of :func:`auvjax.tune.objective.batch_cost`)."""
        import dataclasses

        from auvjax.params import params_from_scenario
        from auvjax.tune.cost import CostSpec, coefficients
        from auvjax.tune.diffrollout import default_chunk
        from auvjax.tune.gains import initial_theta

        jnp = self.jnp
        base = params_from_scenario(self.scenario, self.dtype)
        tail = float(self.scenario["time"]["tail_window"])
        cfg = dataclasses.replace(self.cfg, tail_window=tail)
        spec = CostSpec(tail_window=tail, transient_power=2.0)
        theta = {k: jnp.asarray(v) for k, v in initial_theta(base, self.GAINS, "fleet").items()}
        _, _, keys = self.inputs(batch)
        adjacency = jnp.broadcast_to(base.adjacency, (batch,) + base.adjacency.shape)
        coef = coefficients((1.0, 0.5, 0.1), (0.01, 1e11, 1.0))
        return cfg, spec, default_chunk(self.steps), (theta, base, keys, adjacency, {}, coef)

    def measure(self, batch: int, repeats: int) -> dict:
        from auvjax.tune.objective import compile_value_and_grad

        jax = self.jax
        jax.config.update("jax_enable_x64", self.x64)
        forward = super().measure(batch, repeats)  # the forward engine on this batch
        cfg, spec, chunk, args = self.grad_inputs(batch)
        t0 = time.perf_counter()
        compiled = compile_value_and_grad(*args, cfg=cfg, spec=spec, chunk=chunk, mode=self.mode)
        compile_s = time.perf_counter() - t0

        def call():
            jax.block_until_ready(compiled(*args))

        call()  # warm-up
        # Interleaved with the forward engine's calls, so that a change of the machine's load
        # shifts both alike: forward, gradient, forward, gradient, ..., forward.
        fwd = self._forward_call(batch)
        fwd_walls, walls, cpus = list(forward["run_s_repeats"]), [], []
        for _ in range(repeats):
            _w, ws, cs = _median_time(call, 1)
            walls += ws
            cpus += cs
            fwd_walls += _median_time(fwd, 1)[1]
        wall, fwd_wall = statistics.median(walls), statistics.median(fwd_walls)
        mem = compiled.memory_analysis()
        rs = batch * self.steps
        return {
            "batch": batch,
            "steps": self.steps,
            "mode": self.mode,
            "checkpoint_chunk": chunk if self.mode == "reverse" else None,
            "compile_s": compile_s,
            "run_s": wall,
            "run_s_repeats": walls,
            "cpu_s_repeats": cpus,
            "run_steps_per_s": rs / wall,
            "follower_steps_per_s": rs * self.m / wall,
            "forward_run_steps_per_s": rs / fwd_wall,
            "forward_run_s_repeats": fwd_walls,
            "forward_compile_s": forward["compile_s"],
            "grad_over_forward": fwd_wall / wall,
            "loadavg": os.getloadavg(),
            "xla_memory_bytes": None
            if mem is None
            else sum(
                getattr(mem, f, 0) or 0
                for f in ("argument_size_in_bytes", "output_size_in_bytes", "temp_size_in_bytes")
            ),
            "xla_temp_bytes": None if mem is None else mem.temp_size_in_bytes,
            "peak_rss_bytes": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024,
            "what": f"{self.mode}-mode gradient of the tuning cost (6 fleet gains, 12 numbers) vs run_batch forward",
        }


def _baselines(steps: int, quick: bool, numpy_steps: int | None, repeats: int) -> dict:
    """(a) NumPy loop, (b) jit(rollout) per run in a Python loop, (c) NumPy loop + solve_ivp."""
    import jax
    import jax.numpy as jnp

    import auvjax
    from auvjax.core import rollout
    from auvjax.disturbance import run_key
    from auvjax.params import params_from_scenario

    from .numpy_loop import simulate_numpy

    jax.config.update("jax_enable_x64", False)
    out = {}
    sc = auvjax.apply_overrides(auvjax.paper_scenario(), [f"time.tail_window={0.2 * steps * 1e-3}"])
    n_np = numpy_steps or (300 if quick else min(steps, 1000))
    simulate_numpy(sc, 20)  # warm-up (imports, caches)
    wall, walls, _ = _median_time(lambda: simulate_numpy(sc, n_np, seed=1), repeats)
    out["numpy_loop"] = {
        "run_steps_per_s": n_np / wall,
        "steps": n_np,
        "runs": 1,
        "run_s_repeats": walls,
        "what": "(a) per-run NumPy loop over steps, vectorised over followers, float64, RK4 (benchmarks/numpy_loop.py)",
    }

    cfg = auvjax.make_config(sc, duration=steps * 1e-3)
    params = params_from_scenario(sc, jnp.float32)
    n_runs = 2 if quick else 4
    keys = [run_key(i, 0) for i in range(n_runs)]
    t0 = time.perf_counter()
    per_run = jax.jit(rollout, static_argnums=0).lower(cfg, params, keys[0]).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(per_run(params, keys[0]))

    def loop():
        for key in keys:
            jax.block_until_ready(per_run(params, key))

    wall, walls, _ = _median_time(loop, repeats)
    out["jax_per_run"] = {
        "run_steps_per_s": n_runs * steps / wall,
        "steps": steps,
        "runs": n_runs,
        "compile_s": compile_s,
        "run_s_repeats": walls,
        "what": "(b) auvjax.core.rollout (per-run arrays) under jax.jit, float32, called from a Python loop over runs",
    }

    try:
        import scipy  # noqa: F401
    except ImportError:
        out["solve_ivp"] = {"skipped": "scipy is not installed"}
    else:
        n_ivp = 50 if quick else 200
        wall, walls, _ = _median_time(lambda: simulate_numpy(sc, n_ivp, seed=1, plant="solve_ivp"), repeats)
        out["solve_ivp"] = {
            "run_steps_per_s": n_ivp / wall,
            "steps": n_ivp,
            "runs": 1,
            "run_s_repeats": walls,
            "what": "(c) NumPy loop with scipy.integrate.solve_ivp (RK45, rtol=atol=1e-9) for the plant over each "
            "sampling interval (tau, tau_w held); the sampled-data law and its delayed weight update stay discrete",
        }
    return out


def _table(results: dict) -> str:
    lines = []
    base = results.get("baselines", {})
    a = base.get("numpy_loop", {}).get("run_steps_per_s")
    for label, rows in results["engine"].items():
        lines.append(f"{label}:")
        lines.append(
            f"  {'B':>6} {'run-steps/s':>12} {'follower-steps/s':>16} {'compile s':>9} {'x NumPy':>8} {'XLA MiB':>8}"
        )
        if label in GRAD_CONFIGS:
            lines[-1] = (
                f"  {'B':>6} {'grad run-steps/s':>16} {'forward':>12} {'grad/fwd':>8} {'compile s':>9} {'XLA MiB':>8}"
            )
            for r in rows:
                mib = f"{r['xla_memory_bytes'] / 2**20:8.1f}" if r.get("xla_memory_bytes") is not None else "       -"
                lines.append(
                    f"  {r['batch']:>6} {r['run_steps_per_s']:16.3g} {r['forward_run_steps_per_s']:12.3g} "
                    f"{r['grad_over_forward']:8.3f} {r['compile_s']:9.1f} {mib}"
                )
            continue
        for r in rows:
            ratio = f"{r['run_steps_per_s'] / a:8.0f}" if a else "       -"
            mib = f"{r['xla_memory_bytes'] / 2**20:8.1f}" if r.get("xla_memory_bytes") is not None else "       -"
            lines.append(
                f"  {r['batch']:>6} {r['run_steps_per_s']:12.3g} {r['follower_steps_per_s']:16.3g} {r['compile_s']:9.1f} {ratio} {mib}"
            )
    for name, b in base.items():
        if "run_steps_per_s" in b:
            lines.append(f"baseline {name}: {b['run_steps_per_s']:.3g} run-steps/s  -- {b['what']}")
        else:
            lines.append(f"baseline {name}: {b}")
    fl = results.get("flops")
    if fl:
        lines.append(
            f"flops: {fl['flops_per_run_step']:.0f} per run-step (+{fl['transcendentals_per_run_step']:.0f} transcendental); "
            f"achieved {fl['achieved_gflops']:.2f} GFLOP/s = {100 * fl['fraction_of_peak']:.2f} % of the FP32 peak "
            f"{fl['peak']['gflops']:.0f} GFLOP/s ({fl['peak']['how']})"
            if fl.get("peak")
            else f"flops: {fl['flops_per_run_step']:.0f} per run-step"
        )
    return "\n".join(lines)


def host_devices(n: int | None) -> int:
    """Set up ``n`` CPU host devices (``None``: one per core) before JAX starts; returns the count.
    A GPU run ignores host devices."""
    from auvjax.sharding import use_host_devices

    n = n or os.cpu_count() or 1
    if n > 1:
        use_host_devices(n)
    return n


def main(argv=None) -> int:
    args = _parse(argv)
    args.devices = host_devices(args.devices)
    import jax

    machine = _machine(jax)
    results = {"machine": machine, "settings": {k: v for k, v in vars(args).items() if k != "json"}, "engine": {}}
    print(
        f"# {machine['device_count']} x {machine['device_kind']} ({machine['platform']}), jax {machine['jax']}, "
        f"load average {machine['loadavg_start'][0]:.2f}",
        flush=True,
    )
    benches = {
        label: GradBench(*GRAD_CONFIGS[label], args.steps, args.tail_fraction)
        if label in GRAD_CONFIGS
        else Bench(*CONFIGS[label][:3], args.steps, args.tail_fraction, *CONFIGS[label][3:])
        for label in args.configs
    }
    for label in args.configs:
        results["engine"][label] = []
    # Batch-major order, configurations interleaved: a change of the machine's load during the
    # run then shifts every configuration alike instead of one of them.
    for batch in args.batches:
        for label, bench in benches.items():
            row = bench.measure(batch, args.repeats)
            results["engine"][label].append(row)
            extra = f", {row['grad_over_forward']:.3f}x forward" if "grad_over_forward" in row else ""
            print(
                f"{label} B={batch}: {row['run_steps_per_s']:.3g} run-steps/s{extra} (compile {row['compile_s']:.1f} s)",
                flush=True,
            )
    head = (benches["state-f32"], results["engine"]["state-f32"]) if "state-f32" in benches else None
    if head is not None:
        bench, rows = head
        jax.config.update("jax_enable_x64", False)
        cost = bench.step_cost()
        best = max(rows, key=lambda r: r["run_steps_per_s"])
        cost["at_batch"] = best["batch"]
        cost["achieved_gflops"] = cost["flops_per_run_step"] * best["run_steps_per_s"] / 1e9
        cost["peak"] = _fp32_peak(machine)
        if cost["peak"]:
            cost["fraction_of_peak"] = cost["achieved_gflops"] / cost["peak"]["gflops"]
        results["flops"] = cost
    if not args.no_baselines:
        results["baselines"] = _baselines(args.steps, args.quick, args.numpy_steps, args.repeats)
        ratios = {}
        for label, rows in results["engine"].items():
            if label in GRAD_CONFIGS:
                continue
            best = max(rows, key=lambda r: r["run_steps_per_s"])
            ratios[label] = {
                name: best["run_steps_per_s"] / b["run_steps_per_s"]
                for name, b in results["baselines"].items()
                if "run_steps_per_s" in b
            } | {"at_batch": best["batch"]}
        results["ratios"] = ratios
    if "state-f32" in results["engine"] and "output-f32" in results["engine"]:
        s = {r["batch"]: r["run_steps_per_s"] for r in results["engine"]["state-f32"]}
        o = {r["batch"]: r["run_steps_per_s"] for r in results["engine"]["output-f32"]}
        results["output_over_state_cost"] = {str(b): s[b] / o[b] for b in s if b in o}
    if "state-f32" in results["engine"]:  # docs/model.md §17's laws against PNDSC, batch by batch
        s = {r["batch"]: r["run_steps_per_s"] for r in results["engine"]["state-f32"]}
        laws = [label for label in results["engine"] if len(CONFIGS.get(label, ())) > 3]
        results["law_over_pndsc"] = {
            label: {str(r["batch"]): r["run_steps_per_s"] / s[r["batch"]] for r in results["engine"][label]}
            for label in laws
        }
        for label, by_batch in results["law_over_pndsc"].items():
            print(f"{label} / state-f32 run-steps/s: " + ", ".join(f"B={b} {v:.3f}" for b, v in by_batch.items()))
    machine["loadavg_end"] = os.getloadavg()
    print(_table(results))
    if "ratios" in results:
        for label, r in results["ratios"].items():
            print(
                f"ratios {label} at B={r['at_batch']}: "
                + ", ".join(f"{k} {v:.0f}x" for k, v in r.items() if k != "at_batch")
            )
    print(f"# load average at the end {machine['loadavg_end'][0]:.2f}")
    if args.json:
        print(f"wrote {write_results(args.json, results)}")
    return 0


def write_results(path, obj) -> Path:
    """The benchmarks' JSON artifact at ``path`` (folders made, written atomically); returns the path."""
    from auvjax._io import write_json_atomic

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, obj, indent=1, default=_jsonable)
    return path


def _jsonable(x):
    if hasattr(x, "tolist"):
        return x.tolist()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return str(x)


if __name__ == "__main__":
    sys.exit(main())
