"""Bit-identity of a refactor: every output array of a fixed set of runs, written to one ``.npz``,
and the comparison of two such files.

A refactor that promises identical results (CHANGELOG.md) is checked by running this on the
revision before and after it and comparing, on the same machine (XLA:CPU's code, and so the
last bits, depend on the CPU)::

    git worktree add /tmp/before <rev>
    PYTHONPATH=/tmp/before python -m benchmarks.identity --out /tmp/before.npz
    python -m benchmarks.identity --out /tmp/after.npz
    python -m benchmarks.identity --compare /tmp/before.npz /tmp/after.npz

The runs cover every built-in law and feedback; the perfect and the acoustic channel
(constant and per-edge delays, periods, an event trigger, Bernoulli and Gilbert-Elliott
loss, acoustic delays, periodic and Markov switching); thruster limits with and without
anti-windup; random initial states; a generated fleet on edge lists; a batch over gains; in
float64 and float32, with records (``save_every = 1``) and with the disturbance on.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

import auvjax

LAWS = (("pndsc", "state"), ("ndsc", "state"), ("pndsc", "output"))


def _switching(sc: dict) -> dict:
    m, n = sc["n_followers"], sc["n_followers"] + sc["n_leaders"]
    leaders_only = np.zeros((n, n))
    leaders_only[:m, m:] = 1.0
    return {"modes": [sc["adjacency"], leaders_only.tolist()], "dwell_s": [0.03, 0.02]}


def cases() -> dict[str, tuple[dict, dict]]:
    """``name -> (scenario, simulate keywords)`` of every run compared."""
    paper = auvjax.paper_scenario()
    n = paper["n_followers"] + paper["n_leaders"]
    delays = np.random.default_rng(3).integers(0, 9, size=(n, n)).tolist()
    comm = {
        "delay": {"comm": {"delay_steps": delays, "max_delay_steps": 8}},
        "period": {"comm": {"period_steps": [1, 2, 3, 4, 5, 3, 7, 2], "delay_steps": 3, "max_delay_steps": 3}},
        "trigger": {"comm": {"period_steps": 2, "trigger": {"c0": 0.3, "c1": 1.0, "c2": 20.0}}},
        "bernoulli": {"comm": {"loss": {"model": "bernoulli", "p": 0.4}, "delay_steps": 1, "max_delay_steps": 1}},
        "gilbert": {
            "comm": {"loss": {"model": "gilbert_elliott", "p_gb": 0.2, "p_bg": 0.3, "loss_good": 0.05, "loss_bad": 0.9}}
        },
        "acoustic": {
            "comm": {
                "acoustic": {"sound_speed": 1500.0, "base_delay_s": 0.0025},
                "max_delay_steps": 12,
                "period_steps": 3,
            }
        },
        "periodic": {"switching": {"kind": "periodic"}, "comm": {"delay_steps": 2, "max_delay_steps": 2}},
        "markov": {"switching": {"kind": "markov"}},
    }
    out: dict[str, tuple[dict, dict]] = {}
    for law, feedback in LAWS:
        tag = f"{law}_{feedback}"
        run = {"law": law, "feedback": feedback, "duration": 0.2, "save_every": 1}
        out[f"paper_{tag}_x64"] = (paper, {**run, "x64": True, "seed": 4})
        out[f"paper_{tag}_x32"] = (paper, {**run, "seed": 4})
        for name, tables in comm.items():
            sc = dict(paper)
            for key, table in tables.items():
                sc[key] = {**_switching(paper), **table} if key == "switching" else table
            out[f"{name}_{tag}"] = (sc, {**run, "x64": True, "seed": 1})
        thrust = auvjax.load_scenario("thrust_limited")
        out[f"thrust_{tag}"] = (thrust, {**run, "x64": True, "seed": 2})
        windup = auvjax.apply_overrides(thrust, ['gains.anti_windup={"K_zeta": 2.0}'])
        out[f"antiwindup_{tag}"] = (windup, {**run, "x64": True, "seed": 2})
        initial = auvjax.apply_overrides(
            paper, ['initial.random={"position_radius": 2.0, "heading": 0.2, "velocity": [0.2, 0.1, 0.05]}']
        )
        out[f"initial_{tag}"] = (initial, {**run, "x64": True, "seed": 3})
    fleet = auvjax.load_scenario("fleet:40")
    out["fleet40_pndsc"] = (fleet, {"duration": 0.1, "save_every": 5, "x64": True, "seed": 5})
    delayed = auvjax.apply_overrides(fleet, ["comm.delay_steps=2", "comm.max_delay_steps=2"])
    out["fleet40_delay_pndsc"] = (delayed, {"duration": 0.1, "save_every": 5, "x64": True, "seed": 5})
    return out


def arrays() -> dict[str, np.ndarray]:
    """Every metric and record of every case, and of one batch over gains (``batch_*``)."""
    out: dict[str, np.ndarray] = {}
    for name, (sc, kw) in cases().items():
        res = auvjax.simulate(sc, **kw)
        for k, v in {**res.metrics, **{f"rec_{r}": x for r, x in res.records.items()}}.items():
            out[f"{name}/{k}"] = np.asarray(v)
    gains = {"k1": np.array([3.0, 5.0, 8.0]), "kappa": np.array([0.9, 0.8, 0.95])}
    for law, feedback in LAWS:
        res = auvjax.simulate_batch("paper", gains, law=law, feedback=feedback, duration=0.2, x64=True, seed=6)
        for k, v in res.metrics.items():
            out[f"batch_{law}_{feedback}/{k}"] = np.asarray(v)
    return out


def compare(before: str, after: str) -> int:
    """Print every array that differs (or is missing on one side); 0 when all are identical."""
    a, b = np.load(before), np.load(after)
    bad = 0
    for k in sorted(set(a.files) | set(b.files)):
        if k not in a.files or k not in b.files:
            print(f"{k}: only in {'after' if k not in a.files else 'before'}")
            bad += 1
        elif a[k].shape != b[k].shape or not np.array_equal(a[k], b[k], equal_nan=True):
            diff = np.nanmax(np.abs(a[k].astype(float) - b[k].astype(float))) if a[k].shape == b[k].shape else "shape"
            print(f"{k}: differs ({diff})")
            bad += 1
    print(f"{len(set(a.files) | set(b.files))} arrays, {bad} differ")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.identity", description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--out", help="write every output array of the cases to this .npz")
    group.add_argument("--compare", nargs=2, metavar=("BEFORE", "AFTER"), help="compare two such files")
    args = parser.parse_args(argv)
    if args.compare:
        return compare(*args.compare)
    data = arrays()
    np.savez(args.out, **data)
    print(f"{len(data)} arrays -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
