"""Validation of tuned gains against the initial (paper) gains on held-out seeds.

Both gain sets run on every ``[validation] seeds`` seed (disjoint from the training seeds,
checked by the config) over ``[validation] duration`` on the scenario's topology, and at
every ``[train] perturb`` factor combination when there are some:

- with the sweep engine (:func:`auvjax.sweep.run_sweep`, one sweep per gain set, axes
  ``seed`` and the perturbed gains as relative axes, ``common_disturbance`` so that both
  sets see the same ocean; results under ``DIR/validation/<set>/``), for the engine's
  metrics ``e_tail_max``, ``tau_energy``, ``diverged`` (and ``sat_frac`` with thruster
  limits, docs/model.md §16: both sets run under the scenario's limits) and the traces of the plot;
- with the (forward) differentiable rollout, for the tuning cost itself, with the
  coefficients of training (same weights and scales), on the same keys.

The two share the dynamics and the keys; their ``tau_energy`` must agree (reported as a
cross-check). The verdict is on the nominal runs (every factor 1):
``improvement = 1 - mean J_tuned / mean J_paper >= min_cost_improvement`` and
``mean tau_energy_tuned / mean tau_energy_paper <= max_energy_ratio``, no diverged run, and,
on enough seeds for an interval (:data:`MIN_CLAIM_SEEDS`) with a stated improvement
(``min_cost_improvement > 0``), "tuned beats paper" by the interval (below): a PASS never
stands beside "tuned does not beat paper". On fewer seeds the verdict is on the means
alone and says so; no interval is given for so few seeds (a bootstrap over them is
degenerate: 4 seeds gave 0.9496 [0.9496, 0.9496]).

Paired comparisons (:func:`auvjax.study.stats.paired_comparison`: BCa bootstrap intervals over
the held-out seeds, the same seeds for both gain sets) of the cost, ``e_tail_max`` and
``tau_energy`` on the nominal runs, and with a perturbation set of each seed's worst cost over
it, back the claim "tuned beats paper": it is made when the upper end of the interval of the
geometric-mean ratio tuned / paper of the cost is below 1, on at least ten seeds (:func:`beats`).
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from .config import DT_KEY, TuneConfig
from .cost import PART_NAMES
from .gains import gains_from_theta
from .objective import evaluate
from .problem import Problem, dt_config, run_config, seed_keys

#: The validation engine, named in the report.
ENGINE = "auvjax.sweep.run_sweep"
LABELS = ("paper", "tuned")
#: Scenario key of each tunable gain (``gains.<key>``; a dotted name is the scenario key itself,
#: e.g. ``gains.anti_windup.K_zeta``).
SCENARIO_KEY = {"xi_gain": "xi"}


def scenario_with_gains(data: dict[str, Any], gains: dict[str, Any]) -> dict[str, Any]:
    """A copy of the scenario with the given gains (Params names) written in."""
    out = copy.deepcopy(data)
    for name, value in gains.items():
        *parents, leaf = name.split(".") if "." in name else ("gains", SCENARIO_KEY.get(name, name))
        node = out
        for part in parents:
            node = node[part]
        node[leaf] = np.asarray(value, float).tolist()
    return out


def _summary(values: np.ndarray) -> dict[str, float | None]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"mean": None, "std": None, "max": None}
    return {"mean": float(v.mean()), "std": float(v.std()), "max": float(v.max())}


def _estimate(e) -> dict[str, float]:
    return {"value": e.value, "lo": e.lo, "hi": e.hi, "level": e.level}


def paired(a: np.ndarray, b: np.ndarray, seed: int = 0) -> dict[str, Any] | None:
    """:func:`auvjax.study.stats.paired_comparison` of ``b`` (tuned) against ``a`` (paper), JSON-ready
    (``None`` with fewer than 2 seeds where both are finite)."""
    from ..study.stats import paired_comparison

    a, b = np.asarray(a, float), np.asarray(b, float)
    if int(np.sum(np.isfinite(a) & np.isfinite(b))) < 2:
        return None
    c = paired_comparison(a, b, seed=seed)
    return {
        "mean_diff": _estimate(c.mean_diff),
        "median_diff": _estimate(c.median_diff),
        "ratio": _estimate(c.ratio),
        "effect_size": c.effect_size,
        "frac_tuned_greater": c.frac_b_greater,
        "sign_p": c.sign_p,
        "n": c.n,
        "n_dropped": int(a.size - c.n),
    }


#: Fewest paired held-out seeds on which the claim "tuned beats paper" is made at all (a
#: bootstrap over fewer seeds gives intervals too narrow to mean anything).
MIN_CLAIM_SEEDS = 10


def beats(comparison: dict[str, Any] | None) -> bool:
    """Tuned beats paper: on at least :data:`MIN_CLAIM_SEEDS` seeds, the interval of the
    geometric-mean cost ratio tuned / paper lies below 1."""
    return comparison is not None and comparison["n"] >= MIN_CLAIM_SEEDS and comparison["ratio"]["hi"] < 1.0


#: What a verdict rests on (``validation.json`` ``verdict_basis``), as the log line says it.
BASIS_TEXT = {
    "means": f"on the means alone: too few held-out seeds for an interval, at least {MIN_CLAIM_SEEDS}",
    "means and interval": "on the means and the paired interval of the cost ratio",
    "means, interval shown": "on the means; no improvement was stated, so the interval is shown, not required",
}


def verdict_basis(comparison: dict[str, Any] | None, min_cost_improvement: float) -> str:
    """What the PASS/FAIL verdict rests on (a key of :data:`BASIS_TEXT`): the means alone on
    fewer than :data:`MIN_CLAIM_SEEDS` paired seeds; else also the interval (:func:`beats`)
    where an improvement is stated (``min_cost_improvement > 0``)."""
    if comparison is None or comparison["n"] < MIN_CLAIM_SEEDS:
        return "means"
    return "means and interval" if min_cost_improvement > 0 else "means, interval shown"


def passes(
    improvement: float | None, energy_ratio: float | None, n_diverged: int, val: dict[str, Any], comparison
) -> bool:
    """The verdict (module docstring): the stated margins on the means, no diverged tuned run,
    and "tuned beats paper" by the interval where :func:`verdict_basis` requires it."""
    return (
        improvement is not None
        and energy_ratio is not None
        and improvement >= float(val["min_cost_improvement"])
        and energy_ratio <= float(val["max_energy_ratio"])
        and n_diverged == 0
        and (verdict_basis(comparison, float(val["min_cost_improvement"])) != "means and interval" or beats(comparison))
    )


def paired_line(comparison: dict[str, Any] | None) -> str:
    """The log line of the paired cost comparison: the interval and the claim, or, on fewer
    than :data:`MIN_CLAIM_SEEDS` seeds, the ratio alone and that they are too few for either."""
    c = comparison
    if c is None:
        return "paired cost ratio tuned / paper: fewer than 2 held-out seeds where both gain sets are finite: no comparison"
    r = c["ratio"]
    if c["n"] < MIN_CLAIM_SEEDS:
        return (
            f"paired cost ratio tuned / paper {r['value']:.4f} on {c['n']} held-out seeds: too few for an interval "
            f"or a claim either way (at least {MIN_CLAIM_SEEDS}; [validation] seeds, e.g. {{ first = 100000, count = 128 }})"
        )
    return (
        f"paired cost ratio tuned / paper {r['value']:.4f} [{r['lo']:.4f}, {r['hi']:.4f}] "
        f"({100 * r['level']:g} % BCa, {c['n']} seeds): tuned {'beats' if beats(c) else 'does not beat'} paper"
    )


def validate_gains(
    config: TuneConfig,
    problem: Problem,
    theta_paper: dict[str, np.ndarray],
    theta_tuned: dict[str, np.ndarray],
    coef,
    out: Path,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run the validation into ``out/validation``; per-seed arrays, summaries, verdict (JSON-ready)."""
    from ..sweep import open_records, open_results, run_sweep, sweep_from_dict

    val = config["validation"]
    top = config[""]
    seeds = np.asarray(val["seeds"], np.int64)
    s = len(seeds)
    data = copy.deepcopy(problem.data)
    data["time"]["tail_window"] = float(config["cost"]["tail_window"])
    cfg = run_config(config, data, val["duration"])
    # Nominal factor first in every list, so run 0 of a sweep is (first seed, nominal).
    perturb = {n: [1.0] + [f for f in fs if f != 1.0] for n, fs in config["train"]["perturb"].items()}
    combos = list(itertools.product(*perturb.values()))
    n_runs = s * len(combos)
    nominal = np.array([all(f == 1.0 for f in combo) for _ in seeds for combo in combos])
    # A dt perturbation: one sweep (and one cost batch) per step factor, over the other factors;
    # ``rows[f]`` places its runs (seed major) in the layout seeds x combos.
    gain_perturb = {n: fs for n, fs in perturb.items() if n != DT_KEY}
    sub_combos = list(itertools.product(*gain_perturb.values()))
    dt_factors = perturb.get(DT_KEY, [1.0])
    at = list(perturb).index(DT_KEY) if DT_KEY in perturb else None
    rows = {f: np.empty(s * len(sub_combos), np.int64) for f in dt_factors}
    for c, combo in enumerate(combos):
        f = 1.0 if at is None else combo[at]
        j = sub_combos.index(tuple(x for i, x in enumerate(combo) if i != at))
        rows[f][j :: len(sub_combos)] = np.arange(c, n_runs, len(combos))
    cfgs = {f: dt_config(cfg, f) for f in dt_factors}
    dtype = problem.params.gains.k1.dtype
    gains = [
        {k: np.asarray(v) for k, v in gains_from_theta({k: jnp.asarray(v, dtype) for k, v in th.items()}).items()}
        for th in (theta_paper, theta_tuned)
    ]
    root = Path(out) / "validation"
    root.mkdir(parents=True, exist_ok=True)
    steps = (
        f"{cfg.n_steps} steps of {cfg.dt:g} s"
        if at is None
        else " / ".join(f"{c.n_steps} steps of {c.dt:g} s" for c in cfgs.values())
        + " (dt x "
        + " / ".join(f"{f:g}" for f in dt_factors)
        + ", one sweep each)"
    )
    log(f"validating on {s} held-out seeds x {len(combos)} perturbation(s) x 2 gain sets, {steps} ({ENGINE})")
    results, traces = {}, {}
    for label, g in zip(LABELS, gains, strict=True):
        results[label] = {}
        for f in dt_factors:
            c = cfgs[f]
            folder = root / (label if f == 1.0 else f"{label}-dt{f:g}")
            n_sub = s * len(sub_combos)
            sweep = sweep_from_dict(
                {
                    "name": f"tune-validation-{label}" + ("" if f == 1.0 else f"-dt{f:g}"),
                    "law": top["law"],
                    "feedback": top["feedback"],
                    "duration": cfg.n_steps * cfg.dt,
                    "dt": c.dt,
                    "seed": 0,
                    "common_disturbance": True,
                    "x64": bool(top["x64"]),
                    "integrator": top["integrator"],
                    "save": {"every": max(1, c.n_steps // int(val["save_points"])), "runs": n_sub},
                    "axes": {
                        "seed": seeds.tolist(),
                        **{n: {"values": fs, "relative": True} for n, fs in gain_perturb.items()},
                    },
                },
                scenario=scenario_with_gains(data, g),  # the gains as a dict: no scenario file to read back
            )
            run_sweep(sweep, folder, force=True)
            ds = open_results(folder)
            if not np.array_equal(ds["run"].values, np.arange(n_sub)) or sweep.n_steps != c.n_steps:
                raise RuntimeError(f"validation sweep {folder} is incomplete")
            # sat_frac: the thruster limits' fraction of saturated steps (docs/model.md §16), when the scenario has them
            names = ("e_tail_max", "tau_energy", "diverged") + (("sat_frac",) if "sat_frac" in ds else ())
            for k in names:
                v = np.asarray(ds[k].values)
                full = results[label].setdefault(k, np.empty((n_runs,) + v.shape[1:], v.dtype))
                full[rows[f]] = v
            if f != 1.0:
                continue
            rec = open_records(folder)
            e = np.asarray(rec["e"].values[0])  # run 0: first seed, nominal
            tau = np.asarray(rec["tau"].values[0])
            traces[label] = {
                "e_max": np.linalg.norm(e, axis=-1).max(-1),
                "tau_norm": np.linalg.norm(tau.reshape(len(e), -1), axis=-1),
            }
            traces["t"] = np.asarray(rec["time"].values)
    keys = seed_keys(np.repeat(seeds, len(sub_combos)))
    n_sub = s * len(sub_combos)
    adjacency = jnp.broadcast_to(problem.params.adjacency, (n_sub,) + problem.params.adjacency.shape)
    multipliers = {
        n: jnp.asarray([combo[i] for _ in seeds for combo in sub_combos], dtype) for i, n in enumerate(gain_perturb)
    }
    per_all: dict[str, dict[str, np.ndarray]] = {}
    for label, th in zip(LABELS, (theta_paper, theta_tuned), strict=True):
        th = {k: jnp.asarray(v, dtype) for k, v in th.items()}
        cost = ok = parts = None
        for f in dt_factors:
            _, aux = evaluate(
                th, problem.params, keys, adjacency, multipliers, coef, cfg=cfgs[f], spec=problem.spec, chunk=None
            )
            c, o, p = np.asarray(aux["cost"]), np.asarray(aux["ok"]), np.stack([np.asarray(x) for x in aux["parts"]])
            if cost is None:
                cost, ok, parts = (
                    np.empty(n_runs, c.dtype),
                    np.empty(n_runs, o.dtype),
                    np.empty((len(p), n_runs), p.dtype),
                )
            cost[rows[f]], ok[rows[f]], parts[:, rows[f]] = c, o, p
        per_all[label] = {
            "cost": np.where(ok, cost, np.nan),
            **{f"part_{n}": p for n, p in zip(PART_NAMES, parts, strict=True)},
            "e_tail_max": results[label]["e_tail_max"],
            "tau_energy": results[label]["tau_energy"],
            **({"sat_frac": results[label]["sat_frac"]} if "sat_frac" in results[label] else {}),
            "diverged": results[label]["diverged"] | ~ok,
        }
    per = {lb: {k: v[nominal] for k, v in per_all[lb].items()} for lb in LABELS}
    robustness = []
    for c, combo in enumerate(combos):
        rows = np.arange(c, n_runs, len(combos))
        entry = {"factors": dict(zip(perturb, combo, strict=True))}
        for lb in LABELS:
            d = per_all[lb]
            entry[lb] = {
                k: _summary(np.asarray(d[k][rows], float))["mean"] for k in ("cost", "e_tail_max", "tau_energy")
            }
            entry[lb]["n_diverged"] = int(d["diverged"][rows].sum())
        robustness.append(entry)
    energy_check = max(
        float(
            np.nanmax(
                np.abs(per_all[lb]["part_energy"] - per_all[lb]["tau_energy"]) / np.abs(per_all[lb]["tau_energy"])
            )
        )
        for lb in LABELS
    )
    summary = {lb: {k: _summary(np.asarray(v, float)) for k, v in per[lb].items() if k != "diverged"} for lb in LABELS}
    for lb in LABELS:
        summary[lb]["n_diverged"] = int(per[lb]["diverged"].sum())

    def ratio(key: str) -> float | None:
        a, b = summary["tuned"][key]["mean"], summary["paper"][key]["mean"]
        return a / b if a is not None and b else None

    cost_ratio, energy_ratio, tail_ratio = ratio("cost"), ratio("tau_energy"), ratio("e_tail_max")
    comparisons = {k: paired(per["paper"][k], per["tuned"][k]) for k in ("cost", "e_tail_max", "tau_energy")}
    if len(combos) > 1:  # each seed's worst cost over the perturbation set (a diverged run: +inf)
        worst = {
            lb: np.max(np.where(per_all[lb]["diverged"], np.inf, per_all[lb]["cost"]).reshape(s, len(combos)), axis=1)
            for lb in LABELS
        }
        comparisons["worst_cost"] = paired(worst["paper"], worst["tuned"])
    improvement = None if cost_ratio is None else 1.0 - cost_ratio
    wins = int(np.sum(per["tuned"]["cost"] < per["paper"]["cost"]))
    c = comparisons["cost"]
    basis = verdict_basis(c, float(val["min_cost_improvement"]))
    passed = passes(improvement, energy_ratio, summary["tuned"]["n_diverged"], val, c)
    log(
        f"validation: cost {summary['paper']['cost']['mean']:.6g} -> {summary['tuned']['cost']['mean']:.6g} "
        f"(improvement {100 * (improvement or float('nan')):.2f} %, stated margin {100 * val['min_cost_improvement']:.2f} %), "
        f"tau_energy ratio {energy_ratio if energy_ratio is not None else float('nan'):.4f} (limit {val['max_energy_ratio']}), "
        f"e_tail_max ratio {tail_ratio if tail_ratio is not None else float('nan'):.4f}, tuned better on {wins}/{s} seeds: "
        f"{'PASS' if passed else 'FAIL'} ({BASIS_TEXT[basis]})"
    )
    log(paired_line(c))
    return {
        "engine": ENGINE,
        "seeds": seeds.tolist(),
        "n_steps": cfg.n_steps,
        "dt": cfg.dt,
        **(
            {"dt_runs": [{"factor": f, "dt": c.dt, "n_steps": c.n_steps} for f, c in cfgs.items()]}
            if at is not None
            else {}
        ),
        "gains": {lb: {k: np.asarray(v).tolist() for k, v in g.items()} for lb, g in zip(LABELS, gains, strict=True)},
        "per_seed": {lb: {k: np.asarray(v).tolist() for k, v in per[lb].items()} for lb in LABELS},
        "summary": summary,
        "cost_ratio": cost_ratio,
        "improvement": improvement,
        "energy_ratio": energy_ratio,
        "e_tail_max_ratio": tail_ratio,
        "tuned_better_seeds": wins,
        "min_cost_improvement": float(val["min_cost_improvement"]),
        "max_energy_ratio": float(val["max_energy_ratio"]),
        "passed": bool(passed),
        "verdict_basis": basis,
        "energy_crosscheck_rel": energy_check,
        "robustness": robustness,
        "paired": comparisons,
        "tuned_beats_paper": beats(comparisons["cost"]),
        "traces": traces,
    }
