"""Memory of the gradient through the rollout: checkpointed (nested scan) vs plain.

:func:`grad_memory` compiles the gradient of the batch cost for a horizon of ``n_steps``
and returns XLA's ``memory_analysis()`` of it (bytes of temporaries, i.e. the residuals
reverse mode keeps); nothing is run, so even a plain gradient too large to run can be
measured. Run as a script for a table::

    python -m auvjax.tune.memory --steps 1000 10000 100000 [--run 100000]

``--run N`` also runs the checkpointed gradient once at ``N`` steps (one run) and reports
its wall time and the process's peak resident memory.
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import time

import jax

from ..params import params_from_scenario
from ..scenario import paper_scenario
from ..simulation import make_config
from .cost import CostSpec, coefficients
from .diffrollout import default_chunk
from .gains import initial_theta
from .objective import compile_value_and_grad
from .problem import seed_keys

GAINS = ("k1", "k2", "xi_gain", "Gamma", "kappa", "gamma_filter")


def _inputs(n_steps: int, batch: int):
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    data = paper_scenario()
    cfg = make_config(data, duration=n_steps * float(data["time"]["dt"]))
    tail = min(20.0, cfg.n_steps * cfg.dt / 2)
    cfg = dataclasses.replace(cfg, tail_window=tail)
    params = params_from_scenario(data, jnp.float64)
    theta = {k: jnp.asarray(v) for k, v in initial_theta(params, GAINS, "fleet").items()}
    keys = seed_keys(np.arange(batch))
    adjacency = jnp.broadcast_to(params.adjacency, (batch,) + params.adjacency.shape)
    coef = coefficients((1.0, 1.0, 1.0), (1e-2, 1e11, 1.0))
    return cfg, CostSpec(tail_window=tail), (theta, params, keys, adjacency, {}, coef)


def grad_memory(n_steps: int, chunk: int | None, batch: int = 1) -> dict[str, int]:
    """Compiled memory (bytes) of the gradient at ``n_steps`` on the paper scenario."""
    cfg, spec, args = _inputs(n_steps, batch)
    m = compile_value_and_grad(*args, cfg=cfg, spec=spec, chunk=chunk).memory_analysis()
    return {"temp_bytes": int(m.temp_size_in_bytes), "argument_bytes": int(m.argument_size_in_bytes)}


def run_grad(n_steps: int, batch: int = 1) -> dict[str, float]:
    """Compile and run the checkpointed gradient once; wall times and peak RSS."""
    cfg, spec, args = _inputs(n_steps, batch)
    t0 = time.perf_counter()
    compiled = compile_value_and_grad(*args, cfg=cfg, spec=spec, chunk=default_chunk(n_steps))
    t1 = time.perf_counter()
    (value, _), grad = compiled(*args)
    jax.block_until_ready(grad)
    t2 = time.perf_counter()
    finite = all(bool(jax.numpy.all(jax.numpy.isfinite(g))) for g in jax.tree_util.tree_leaves(grad))
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    return {"compile_s": t1 - t0, "run_s": t2 - t1, "peak_rss_bytes": rss, "finite": finite, "cost": float(value)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m auvjax.tune.memory", description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, nargs="+", default=[1000, 10000, 100000])
    p.add_argument("--batch", type=int, default=1)
    p.add_argument("--no-plain", action="store_true", help="skip the plain (unchekpointed) column")
    p.add_argument("--run", type=int, metavar="N", help="also run the checkpointed gradient at N steps")
    args = p.parse_args(argv)
    print(f"gradient memory, paper scenario, {args.batch} run(s), float64 (XLA memory_analysis, temporaries)")
    print(f"{'steps':>8} {'chunk':>6} {'checkpointed MiB':>17} {'plain MiB':>10} {'ratio':>7}")
    for n in args.steps:
        chunk = default_chunk(n)
        ck = grad_memory(n, chunk, args.batch)["temp_bytes"]
        pl = None if args.no_plain else grad_memory(n, None, args.batch)["temp_bytes"]
        ratio = f"{pl / ck:7.1f}" if pl else "      -"
        print(f"{n:>8} {chunk:>6} {ck / 2**20:>17.2f} {pl / 2**20 if pl else float('nan'):>10.1f} {ratio}", flush=True)
    if args.run:
        r = run_grad(args.run, args.batch)
        print(
            f"checkpointed gradient at {args.run} steps: compile {r['compile_s']:.1f} s, run {r['run_s']:.1f} s, "
            f"peak RSS {r['peak_rss_bytes'] / 2**20:.0f} MiB, finite {r['finite']}, cost {r['cost']:.6g}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
