"""Outputs of a finished tuning run: the tuned gains, plots and ``report.md``.

- ``tuned_gains.json``: the validated gains and their ``theta``; ``tuned_scenario.json``:
  the scenario with those gains (``auvjax simulate --scenario tuned_scenario.json``);
- ``validation.json``: per-seed and summary numbers of :mod:`auvjax.tune.validate` (the
  validation sweeps themselves are under ``validation/``);
- ``tune_history.png``: cost, gradient norm and gains over the iterations;
- ``tune_validation.png``: per-seed cost, ``e_tail_max`` and ``tau_energy``, paper vs tuned,
  and the error and control traces of the first held-out seed;
- ``report.md``: the setup, the verdict, the numbers, memory and wall time.
"""

from __future__ import annotations

import os
import platform
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from .._io import jsonable, write_bytes_atomic, write_json_atomic
from ..reporting import fmt, pyplot, save_figure
from .validate import BASIS_TEXT, MIN_CLAIM_SEEDS, scenario_with_gains


def _write_json(path: Path, obj: Any) -> None:
    write_json_atomic(path, jsonable(obj), indent=1)


def write_gains(out: Path, problem, best: dict[str, Any]) -> None:
    """``tuned_gains.json`` and ``tuned_scenario.json`` for the history entry ``best``."""
    _write_json(
        out / "tuned_gains.json",
        {"iteration": best["iteration"], "cost": best["cost"], "gains": best["gains"], "theta": best["theta"]},
    )
    data = scenario_with_gains(problem.data, best["gains"])
    data["description"] = f"{data.get('description', '')} Gains tuned by auvjax tune (iteration {best['iteration']})."
    write_json_atomic(out / "tuned_scenario.json", data, indent=2)  # as save_scenario writes it, atomically


def plot_history(history: list[dict[str, Any]], path: Path) -> Path:
    plt = pyplot()
    it = np.array([h["iteration"] for h in history])
    fig, ax = plt.subplots(1, 3, figsize=(15, 4))
    ax[0].plot(it, [h["cost"] for h in history], "o-")
    ax[0].set(xlabel="iteration", ylabel="training cost J", title="cost (mean over training runs)")
    ax[1].semilogy(it, [h["grad_norm"] for h in history], "o-")
    ax[1].set(xlabel="iteration", ylabel="|grad J| (theta)", title="gradient norm")
    g0 = history[0]["gains"]
    for name in g0:
        v = np.array([np.ravel(h["gains"][name]) for h in history]) / np.ravel(g0[name])
        for j in range(v.shape[1]):
            ax[2].plot(it, v[:, j], label=f"{name}[{j}]" if v.shape[1] > 1 else name)
    ax[2].set(xlabel="iteration", ylabel="gain / initial gain", title="gains (relative)", yscale="log")
    ax[2].legend(fontsize=7, ncol=2)
    return save_figure(fig, path)


def plot_validation(val: dict[str, Any], path: Path) -> Path:
    plt = pyplot()
    per = val["per_seed"]
    seeds = np.asarray(val["seeds"])
    fig, ax = plt.subplots(1, 5, figsize=(22, 4))
    for a, (key, title) in zip(
        ax[:3], (("cost", "cost J"), ("e_tail_max", "e_tail_max [m]"), ("tau_energy", "tau_energy [N² s]")), strict=True
    ):
        for label, marker in (("paper", "o"), ("tuned", "s")):
            a.plot(np.arange(len(seeds)), np.asarray(per[label][key], float), marker, label=label)
        a.set(xlabel="held-out seed", title=title, xticks=np.arange(len(seeds)))
        a.set_xticklabels([str(x) for x in seeds], fontsize=7)
        a.legend()
    tr = val["traces"]
    t = np.asarray(tr["t"])
    for label in ("paper", "tuned"):
        ax[3].semilogy(t, tr[label]["e_max"], label=label, lw=0.8)
        ax[4].semilogy(t, np.maximum(tr[label]["tau_norm"], 1e-12), label=label, lw=0.8)
    ax[3].set(xlabel="t [s]", ylabel="max_i ||e_i|| [m]", title=f"containment error, seed {seeds[0]}")
    ax[4].set(xlabel="t [s]", ylabel="||tau|| (all followers)", title=f"control, seed {seeds[0]}")
    ax[3].legend()
    ax[4].legend()
    return save_figure(fig, path)


def _mib(x: int | None) -> str:
    return "n/a" if x is None else f"{x / 2**20:.1f} MiB"


def _fmt(x: float | None, spec: str = ".4g") -> str:
    return fmt(x, spec, none="n/a")


def limits_line(problem) -> str | None:
    """The report's line on the thruster limits of docs/model.md §16 (``None`` with the ideal actuator)."""
    from ..thrusters import ThrusterParams
    from .smooth import SmoothThrusters

    act, p = problem.cfg.actuator, problem.params.actuator
    if not isinstance(p, ThrusterParams):
        return None

    def axes(x) -> str:
        v = np.asarray(x, float)
        same = bool(np.all(v == v[:1]))
        return " ".join(f"{a:.4g}" for a in (v[0] if same else v.mean(axis=0))) + ("" if same else " (follower mean)")

    aw = "off"
    if getattr(act, "anti_windup", False):
        aw = f"on, K_zeta {axes(p.k_zeta)} (scenario)" if float(p.aw_on) == 1.0 else "off (gains.anti_windup.on = 0)"
    training = (
        "training on their smooth surrogate (`[train] smooth_limits`, `auvjax/tune/smooth.py`), validation on the exact limits"
        if isinstance(act, SmoothThrusters)
        else "the same in training and validation"
    )
    return (
        f"Thruster limits (docs/model.md §16) on for both gain sets, {training}: saturation tau_max {axes(p.tau_max)}, "
        f"rate limit {axes(p.rate_max)} per s, lag T_a {axes(p.time_constant)} s, the predictor sees the "
        f"{getattr(act, 'predictor_input', 'applied')} thrust; anti-windup {aw}. `sat_frac` is the fraction of steps "
        "in which some follower's command saturates."
    )


def _ci(e: dict[str, float], spec: str = ".4g") -> str:
    return f"{e['value']:{spec}} [{e['lo']:{spec}}, {e['hi']:{spec}}]"


def _paired_lines(val: dict[str, Any]) -> list[str]:
    """The paired comparisons of the held-out seeds (study statistics) and the claim they back."""
    comps = val.get("paired") or {}
    c = comps.get("cost")
    if c is None:
        return []
    level = f"{100 * c['ratio']['level']:g} %"
    claim = (
        f"**Tuned beats paper**: the geometric-mean cost ratio tuned / paper is {_ci(c['ratio'])} ({level} BCa "
        f"bootstrap interval over {c['n']} held-out seeds, paired), wholly below 1."
        if val.get("tuned_beats_paper")
        else f"**Too few held-out seeds for an interval or a claim** ({c['n']} < {MIN_CLAIM_SEEDS}; give at least 100): "
        f"the geometric-mean cost ratio tuned / paper is {c['ratio']['value']:.4g} (paired); a bootstrap over so few "
        "seeds gives no interval worth stating, so the verdict above rests on the means alone."
        if c["n"] < MIN_CLAIM_SEEDS
        else f"**Tuned does not beat paper with confidence**: the geometric-mean cost ratio tuned / paper is "
        f"{_ci(c['ratio'])} ({level} BCa bootstrap interval over {c['n']} held-out seeds, paired), not wholly below 1."
    )
    lines = [
        claim,
        "",
        "| metric (held-out, paired) | tuned / paper (geometric mean) | mean difference tuned - paper | seeds tuned > paper | sign test p |",
        "|---|---|---|---|---|",
    ]
    names = {"cost": "cost J (nominal)", "e_tail_max": "e_tail_max (nominal)", "tau_energy": "tau_energy (nominal)"}
    names["worst_cost"] = "worst cost over the perturbation set"
    for key, name in names.items():
        d = comps.get(key)
        if d is None:
            continue
        dropped = f" ({d['n_dropped']} dropped: diverged)" if d["n_dropped"] else ""
        few = d["n"] < MIN_CLAIM_SEEDS  # no interval on so few seeds: the estimate alone
        ratio, diff = (f"{d[k]['value']:.4g} (no interval)" if few else _ci(d[k]) for k in ("ratio", "mean_diff"))
        lines.append(
            f"| {name} | {ratio} | {diff} | {100 * d['frac_tuned_greater']:.1f} % of {d['n']}{dropped} | "
            f"{d['sign_p']:.2g} |"
        )
    lines += [
        "",
        "Intervals: `auvjax.study.stats.paired_comparison` (BCa bootstrap over the seeds, 2000 resamples, seed 0).",
        "",
    ]
    return lines


def _objective_lines(config, problem) -> list[str]:
    train, out = config["train"], []
    if problem.minibatch:
        out.append(
            f"- seeds: {problem.minibatch} drawn afresh each iteration from a pool of {len(problem.pool)} "
            f"(`numpy.random.default_rng([{problem.draw_seed}, iteration])`)"
        )
    objective = train["objective"]
    if objective == "cvar":
        out.append(
            f"- objective: CVaR at alpha = {train['alpha']:g}: the mean of the worst {train['alpha']:g} of the runs' costs"
        )
    elif objective == "worst":
        out.append("- objective: per seed the worst cost over the perturbation set, then the mean over seeds")
    else:
        out.append("- objective: the mean cost over the runs")
    return out


def _dt_lines(problem, val: dict[str, Any]) -> list[str]:
    """The setup line of a ``dt`` perturbation (``[]`` without one)."""
    split = problem.dt_split
    if split is None:
        return []
    runs = ", ".join(f"x {f:g}: {c.dt:g} s, {c.n_steps} steps" for f, c in zip(split.factors, split.cfgs, strict=True))
    held = ", ".join(f"x {r['factor']:g}: {r['n_steps']} steps" for r in val.get("dt_runs", []))
    line = (
        f"- step perturbed (`perturb.dt`, sampled-data robustness): training {runs} (the same horizon; each factor one "
        f"compiled sub-batch, the costs reduced together); validation {held} (one sweep per factor)"
    )
    return [line]


def _iterations_text(config, run) -> str:
    stop, cap = config["stop"], config["train"]["iterations"]
    if not stop["patience"]:
        return f"{cap} iterations"
    stopped = run.stopped or {}
    how = (
        f"stopped at iteration {stopped.get('iteration')} by the plateau rule"
        if stopped.get("by") == "plateau"
        else f"ran to the cap of {cap} iterations without a plateau"
    )
    return (
        f"stopping rule: monitor cost on {len(stop['seeds'])} seeds every {stop['every']} iteration(s), stop after "
        f"{stop['patience']} evaluations without a relative improvement of {100 * stop['min_improvement']:g} % "
        f"(cap {cap} iterations): {how}"
    )


def write_report(config, problem, run, log: Callable[[str], None] = print) -> Path:
    """Write ``validation.json``, the two plots and ``report.md`` into ``run.out``."""
    out = Path(run.out)
    val = run.validation
    _write_json(out / "validation.json", {k: v for k, v in val.items() if k != "traces"})
    plot_history(run.history, out / "tune_history.png")
    plot_validation(val, out / "tune_validation.png")
    cfg, train, cost, opt = problem.cfg, config["train"], config["cost"], config["optimizer"]
    s_p, s_t = val["summary"]["paper"], val["summary"]["tuned"]
    weights = [cost[w] for w in ("w_tail", "w_energy", "w_transient")]
    limits = limits_line(problem)
    lines = [
        "# Gain tuning report",
        "",
        f"Config: `{config.path}`. Scenario: `{config['']['scenario']}`"
        + (f" with `{config['']['set']}`" if config[""]["set"] else "")
        + f", law {config['']['law']} ({config['']['feedback']} feedback), {'float64' if config['']['x64'] else 'float32'}.",
        "",
        *([limits, ""] if limits else []),
        "## Verdict",
        "",
        (
            f"**{'PASS' if val['passed'] else 'FAIL'}**: on {len(val['seeds'])} held-out seeds the tuned gains change the mean cost "
            f"by {_fmt(-100 * val['improvement'] if val['improvement'] is not None else None, '+.2f')} % "
            f"(stated margin: at least {100 * val['min_cost_improvement']:.2f} % lower) and the mean control energy `tau_energy` "
            f"by a factor {_fmt(val['energy_ratio'], '.4f')} (stated limit: at most {val['max_energy_ratio']:g}); "
            f"tuned runs diverged: {s_t['n_diverged']}. The tuned cost is lower on {val['tuned_better_seeds']}/{len(val['seeds'])} seeds. "
            f"The verdict rests {BASIS_TEXT[val.get('verdict_basis', 'means')]}."
        ),
        "",
        *_paired_lines(val),
        "## Cost",
        "",
        (
            f"J = {weights[0]:g} tail_rms/{run.scales[0]:.6g} + {weights[1]:g} energy/{run.scales[1]:.6g} + "
            f"{weights[2]:g} transient/{run.scales[2]:.6g}, with tail_rms the RMS of ||e_i|| over the last "
            f"{cost['tail_window']:g} s, energy = int ||tau||² dt over the run, transient = (int mean_i ||e_i||^p dt)^(1/p), "
            f"p = {cost['transient_power']:g} (see `auvjax/tune/cost.py`). Scales are those of the initial gains on the training runs "
            "where `auto`. The same coefficients are used in validation."
        ),
        "",
        "## Setup",
        "",
        f"- training: {problem.batch_size} runs (seeds {sorted(set(problem.seeds.tolist()))}"
        + (f" x {len(train['topologies'])} topologies" if train["topologies"] else "")
        + (f" x perturbations {train['perturb']}" if train["perturb"] else "")
        + f"), {cfg.n_steps} steps of dt = {cfg.dt:g} s ({cfg.n_steps * cfg.dt:g} s), integrator {cfg.integrator}",
        "- gradient: forward mode, one `jax.jvp` per tuned number, vectorised (`vmap`), through one plain `lax.scan` "
        "(no residuals stored)"
        if config["train"]["gradient"] == "forward"
        else f"- gradient: `jax.value_and_grad` through nested `lax.scan`, inner chunk of {problem.chunk} steps under `jax.checkpoint`"
        if problem.chunk
        else "- gradient: `jax.value_and_grad` through one plain `lax.scan` (no checkpointing)",
        f"- tuned: {', '.join(config['gains']['tune'])} (share = {config['gains']['share']}), log / logit parameterisation",
        *_objective_lines(config, problem),
        *_dt_lines(problem, val),
        (
            f"- optimiser: optax {opt['name']} lr {opt['learning_rate']:g}, schedule {opt['schedule']}, clip_norm {opt['clip_norm']:g}, "
            f"{_iterations_text(config, run)}; validated gains: "
            f"{'lowest monitor cost' if config['stop']['patience'] else 'best training cost'}, iteration {run.best['iteration']}"
        ),
        (
            f"- validation: {len(val['seeds'])} held-out seeds {val['seeds']}, {val['n_steps']} steps of {val['dt']:g} s "
            f"({val['n_steps'] * val['dt']:g} s), engine `{val['engine']}`, scenario topology"
        ),
        "",
        "## Gains",
        "",
        "| gain | paper | tuned |",
        "|---|---|---|",
    ]
    for name in val["gains"]["paper"]:
        p = " ".join(f"{x:.5g}" for x in np.ravel(val["gains"]["paper"][name]))
        t = " ".join(f"{x:.5g}" for x in np.ravel(val["gains"]["tuned"][name]))
        lines.append(f"| {name} | {p} | {t} |")
    lines += [
        "",
        "## Held-out validation (mean ± std over seeds; max)",
        "",
        "| metric | paper | tuned | tuned / paper |",
        "|---|---|---|---|",
    ]
    for key in ("cost", "part_tail_rms", "part_energy", "part_transient", "e_tail_max", "tau_energy", "sat_frac"):
        if key not in s_p:  # sat_frac: thruster limits only
            continue
        a, b = s_p[key], s_t[key]
        r = b["mean"] / a["mean"] if a["mean"] and b["mean"] is not None else None
        lines.append(
            f"| {key} | {_fmt(a['mean'])} ± {_fmt(a['std'], '.2g')} (max {_fmt(a['max'])}) | "
            f"{_fmt(b['mean'])} ± {_fmt(b['std'], '.2g')} (max {_fmt(b['max'])}) | {_fmt(r, '.4f')} |"
        )
    if len(val["robustness"]) > 1:
        lines += [
            "",
            "## Robustness: the same held-out seeds with the gains perturbed (`[train] perturb`)"
            if problem.dt_split is None
            else "## Robustness: the same held-out seeds with the gains, model or step perturbed (`[train] perturb`)",
            "",
            "| factors | paper: cost, e_tail_max, tau_energy, diverged | tuned: cost, e_tail_max, tau_energy, diverged |",
            "|---|---|---|",
        ]
        for r in val["robustness"]:
            cells = [
                f"{_fmt(r[lb]['cost'])}, {_fmt(r[lb]['e_tail_max'])} m, {_fmt(r[lb]['tau_energy'])}, {r[lb]['n_diverged']}"
                for lb in ("paper", "tuned")
            ]
            factors = ", ".join(f"{k} x {v:g}" for k, v in r["factors"].items())
            lines.append(f"| {factors} | {cells[0]} | {cells[1]} |")
    lines += [
        "",
        (
            f"Diverged: paper {s_p['n_diverged']}, tuned {s_t['n_diverged']}. Cross-check: `tau_energy` of the engine and the "
            f"differentiable rollout agree to {val['energy_crosscheck_rel']:.1e} (relative)."
        ),
        "",
        "## Training",
        "",
        (
            f"Initial cost {_fmt(run.history[0]['cost'] if run.history else None, '.6g')}, best {run.best['cost']:.6g} "
            f"(iteration {run.best['iteration']}), diverged runs per iteration: max "
            f"{max((h['n_diverged'] for h in run.history), default=0)}. See `history.json` and `tune_history.png`."
        ),
        "",
        "## Memory and time",
        "",
    ]
    mem = run.memory
    grad = mem.get("grad") or {}
    chunk = "forward mode" if mem.get("gradient") == "forward" else f"chunk {mem['chunk']}"
    lines.append(
        f"- compiled gradient ({mem['batch']} runs x {mem['n_steps']} steps, {chunk}): temporaries "
        f"{_mib(grad.get('temp_bytes'))}, arguments {_mib(grad.get('argument_bytes'))} (XLA `memory_analysis()`)"
    )
    if mem.get("grad_plain"):
        lines.append(
            f"- the same gradient without checkpointing (compiled only, not run): temporaries {_mib(mem['grad_plain']['temp_bytes'])}"
        )
    lines.append(f"- peak resident memory of the process: {_mib(mem.get('peak_rss_bytes'))}")
    tm = run.timing
    per_it = tm["iterations_s"] / tm["iterations_run"] if tm["iterations_run"] else None
    lines += [
        (
            f"- wall time: total {_fmt(tm.get('total_s'), '.1f')} s; compile {tm['compile_s']:.1f} s; "
            f"{tm['iterations_run']} iterations in this call {tm['iterations_s']:.1f} s ({_fmt(per_it, '.2f')} s each); "
            f"validation {_fmt(tm.get('validation_s'), '.1f')} s"
        ),
        f"- machine: {platform.machine()} {platform.system()}, {os.cpu_count()} CPU threads, JAX {jax.__version__} on {jax.devices()[0].platform}",
        "",
        "![history](tune_history.png)",
        "",
        "![validation](tune_validation.png)",
        "",
    ]
    path = out / "report.md"
    write_bytes_atomic(path, "\n".join(lines).encode())
    log(f"wrote {path}")
    return path
