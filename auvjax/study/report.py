"""The study's ``report.md``, its PNGs and ``summary.json``, from :func:`~auvjax.study.analysis.analyse`.

Contract::

    report(study, out_dir, manifest) -> Report    # the kind's report hook (auvjax.study.kind)

The report is meant to be read without the code: what was run and how long it took, the
headline numbers, then one section per question (distribution of the ultimate bound per
gain, scaling laws, Theorem 1 against measurement, laws compared), each with its table and
plot, and the command that reruns it.
"""

from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np

from ..reporting import fmt, pyplot, save_figure
from .analysis import WINDOWS, Analysis, AxisResult, analyse
from .config import Study
from .kind import Report, manifest_note, part_table, rerun_block, run_text, what_was_run
from .paths import STORE

#: Sections every report has, in order (the tests look for them).
SECTIONS = (
    "## What was run",
    "## Headline numbers",
    "## Theorem 1: what was reconstructed",
    "## Ultimate bound per gain",
    "## Scaling laws",
    "## Theory against measurement",
    "## Laws compared",
    "## Files",
)
UNITS = {"e_tail_max": "m", "settle_time": "s", "hull_dist_tail_max": "m"}
STYLES = {
    ("axiswise", "all"): ("o", "C0"),
    ("axiswise", "tail"): ("s", "C1"),
    ("scalar", "all"): ("x", "C2"),
    ("scalar", "tail"): ("+", "C3"),
}
HEADLINE = ("axiswise", "all")


def g(x: Any, digits: int = 3) -> str:
    """Short number text; NaN as "—"."""
    return fmt(x, f".{digits}g", nan="—", inf=("∞", "−∞"))


def est(e) -> str:
    return f"{g(e.value)} [{g(e.lo)}, {g(e.hi)}]"


def _label(axis: AxisResult, i: int) -> str:
    lab = axis.labels[i]
    return f"{g(lab, 4)}×" if axis.relative else (g(lab, 4) if isinstance(lab, (int, float)) else str(lab))


def _axis_title(axis: AxisResult) -> str:
    return f"{axis.axis} (× scenario value)" if axis.relative else axis.axis


# ---------------------------------------------------------------------------------- plots


def _xpos(axis: AxisResult) -> tuple[np.ndarray, bool]:
    if axis.x is not None:
        return axis.x, bool(np.all(axis.x > 0))
    return np.arange(len(axis.labels), dtype=float), False


def plot_axis(axis: AxisResult, path: Path, level: float) -> Path:
    plt = pyplot()
    x, logx = _xpos(axis)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for k, name in enumerate(("e_tail_max", "settle_time", "hull_dist_tail_max")):
        ax = axes[k]
        for q, style in (("median", "o-"), ("q95", "s--")):
            es = axis.point_stats[name][q]
            v = np.array([e.value for e in es])
            lo = np.array([e.lo for e in es])
            hi = np.array([e.hi for e in es])
            finite = np.isfinite(v) & np.isfinite(lo) & np.isfinite(hi)
            err = [v[finite] - lo[finite], hi[finite] - v[finite]]
            ax.errorbar(x[finite], v[finite], yerr=err, fmt=style, capsize=3, ms=4, lw=1, label=f"{q} ({level:.0%} CI)")
        if name == "e_tail_max":
            for (form, window), terms in axis.bounds.items():
                if form != HEADLINE[0]:
                    continue
                b = np.array([t.bound for t in terms])
                if np.any(np.isfinite(b)):
                    color = {"all": "C2", "tail": "C3"}[window]
                    ax.plot(x, b, ":", marker="^", color=color, ms=4, label=f"Theorem 1 bound ({form}, q̄/W̄ {window})")
            if any(e.value > 0 for e in axis.point_stats[name]["median"]):
                ax.set_yscale("log")
        elif np.all(np.array([e.value for e in axis.point_stats[name]["median"]]) > 0):
            ax.set_yscale("log")
        if logx:
            ax.set_xscale("log")
        n_seeds = axis.samples[name].shape[1]
        for i in np.nonzero(axis.diverged)[0]:
            ax.axvline(x[i], color="C3", ls=":", lw=0.8)
            ax.annotate(
                f"{int(axis.diverged[i])}/{n_seeds}\ndiverged",
                xy=(x[i], 0.5),
                xycoords=("data", "axes fraction"),
                ha="center",
                fontsize=7,
                color="C3",
            )
        if axis.x is None:
            ax.set_xticks(x, [str(lab) for lab in axis.labels], rotation=20)
        ax.set_xlabel(_axis_title(axis))
        ax.set_ylabel(f"{name} ({UNITS[name]})")
        ax.set_title(name, fontsize=10)
        ax.legend(fontsize=7, loc="center left" if name == "e_tail_max" else "best")
    fig.suptitle(f"Swept {axis.axis}: distribution over seeds (median, 95 % quantile) with bootstrap CIs")
    return save_figure(fig, path)


def plot_ratios(an: Analysis, path: Path) -> Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 4.2))
    ticks, names, pos = [], [], 0
    for axis in an.axes.values():
        for (form, window), terms in axis.bounds.items():
            maxes = np.array([np.max(np.where(np.isnan(s), np.inf, s)) for s in axis.samples["e_tail_max"]])
            r = np.array([t.bound if t.feasible else np.nan for t in terms]) / maxes
            marker, color = STYLES[(form, window)]
            ax.semilogy(
                pos + np.arange(len(r)),
                r,
                marker,
                color=color,
                ms=5,
                ls="none",
                label=f"{form}, q̄/W̄ {window}" if axis is next(iter(an.axes.values())) else None,
            )
        ticks += list(pos + np.arange(len(axis.labels)))
        names += [f"{axis.axis}={_label(axis, i)}" for i in range(len(axis.labels))]
        pos += len(axis.labels) + 1
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(ticks, names, rotation=70, fontsize=7)
    ax.set_ylabel("Theorem 1 bound / max e_tail_max over seeds")
    ax.set_title("Theory against measurement (above 1: the bound holds; missing: conditions fail or runs diverged)")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def plot_compare(an: Analysis, path: Path) -> Path:
    plt = pyplot()
    cmp_ = an.compare
    others = cmp_.controllers[1:]
    metrics = list(dict.fromkeys(m for _, m, _ in cmp_.rows))
    ncol = min(4, len(metrics))
    nrow = math.ceil(len(metrics) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol + 0.5, 3.6 * nrow), squeeze=False)
    for ax in axes.ravel()[len(metrics) :]:
        ax.set_visible(False)
    for k, metric in enumerate(metrics):
        ax = axes.ravel()[k]
        data, labels = [], []
        for c in others:
            a, b = cmp_.samples[cmp_.reference].get(metric), cmp_.samples[c].get(metric)
            if a is None or b is None:
                continue
            ok = np.isfinite(a) & np.isfinite(b) & (a > 0) & (b > 0)
            data.append(b[ok] / a[ok])
            labels.append(c)
        if data:
            ax.boxplot(data, showfliers=True)
            ax.set_xticks(range(1, len(labels) + 1), labels, rotation=25, fontsize=7)
            ax.set_yscale("log")
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_title(metric, fontsize=9)
        if k % ncol == 0:
            ax.set_ylabel(f"per-seed ratio to {cmp_.reference}")
    fig.suptitle(f"Laws compared over the same {an.study.seeds} seeds")
    return save_figure(fig, path)


# ------------------------------------------------------------------------------- markdown


def _what_was_run(an: Analysis, out: Path, manifest: dict[str, Any]) -> list[str]:
    st = an.study
    sw = st.sweep(st.axes[0])
    tail = sw.scenario["time"].get("tail_window", 20.0)
    total = st.n_runs
    lines = [
        *what_was_run("Study", st, SECTIONS[0]),
        (
            f"- Scenario: `{sw.data.get('scenario', 'paper')}` with overrides {json.dumps(sw.data.get('set', {}))}; "
            f"controller of the gain sweeps: {sw.controllers[0].label}."
        ),
        (
            f"- Each run: {run_text(sw)}, tail window the last {tail:g} s: `e_tail_max` = max over t in [{sw.duration - tail:g}, "
            f"{sw.duration:g}] s of max_i ‖e_i(t)‖ (the empirical ultimate bound)."
        ),
        (
            f"- One axis at a time around the scenario's gains, each point over the same {st.seeds} disturbance seeds "
            f"(replicate j uses PRNG key run_key({sw.seed}, j) at every point and for every law: paired comparisons)."
        ),
        f"- Theorem 1 suprema (q̄_i1, W̄) re-measured on the first {st.sup_seeds} seeds of every point.",
        f"- Bootstrap: {st.n_boot} resamples of the seeds, BCa (bias-corrected and accelerated) intervals at {st.level:.0%}.",
        f"- {total} runs in all ({total * sw.n_steps:.3g} run-steps).",
        "",
    ]
    timings = manifest.get("timings", {})
    cells = {}
    for part in st.sweeps:
        sub = st.sweep(part)
        if part == "compare":
            cells[part] = (", ".join(c.label for c in sub.controllers), len(sub.controllers))
        else:
            ax = sub.axis(part)
            cells[part] = (f"{part} = " + ", ".join(_label(an.axes[part], i) for i in range(ax.size)), ax.size)
    lines += part_table(st, timings, ("part", "swept", "points"), cells)
    t = timings.get("suprema", {})
    lines.append(
        f"| suprema | every gain point | {sum(len(a.labels) for a in an.axes.values())} | {t.get('runs', '—')} | "
        f"{g(t.get('wall_s'), 4)} | {g(t['compile_s'], 3) if 'compile_s' in t else '(included)'} |"
    )
    runs = {k: v for k, v in timings.items() if k != "report"}
    wall = sum(float(v.get("wall_s") or 0) for v in runs.values())
    compile_s = sum(float(v.get("compile_s") or 0) for v in runs.values())
    cpus = os.cpu_count()
    lines += [
        "",
        (
            f"Total simulation wall time {wall:.0f} s on {platform.machine()} {platform.system()} with {cpus} CPU core(s)"
            f", of which {compile_s:.0f} s ({compile_s / wall if wall else 0:.0%}) tracing and compiling"
            " (the parts share one compile per controller: `auvjax.study.runner.shared_layout`;"
            " a shared machine: absolute times are indicative only)."
        ),
        "",
        "Rerun (resumes: only missing chunks are simulated):",
        "",
        *rerun_block(st, out),
    ]
    return lines


def _headline(an: Analysis) -> list[str]:
    lines = [SECTIONS[1], ""]
    for axis in an.axes.values():
        for q, fit in axis.fits.items():
            lines.append(
                f"- Scaling of the {'median' if q == 0.5 else f'{q:.0%} quantile'} of e_tail_max with "
                f"{axis.axis}: slope **{g(fit.slope)}** (bootstrap CI [{g(fit.ci_boot[0])}, {g(fit.ci_boot[1])}],"
                f" OLS CI [{g(fit.ci_ols[0])}, {g(fit.ci_ols[1])}], R² {g(fit.r2)})."
            )
        slopes = [
            f"{g(axis.bound_fit[(HEADLINE[0], w)][0])} (q̄/W̄ {w})" for w in WINDOWS if (HEADLINE[0], w) in axis.bound_fit
        ]
        if slopes and axis.fits:
            lines.append(f"  Theorem 1 bound ({HEADLINE[0]}) against {axis.axis}: slope {', '.join(slopes)}.")
    for window in WINDOWS:
        ratios, failed = [], []
        for axis in an.axes.values():
            for i, t in enumerate(axis.bounds.get((HEADLINE[0], window), [])):
                s = axis.samples["e_tail_max"][i]
                worst = float(np.max(np.where(np.isnan(s), np.inf, s)))
                if t.feasible and np.isfinite(worst):
                    ratios.append((t.bound / worst, t.bound / float(axis.point_stats["e_tail_max"]["median"][i].value)))
                else:
                    failed.append((f"{axis.axis}={_label(axis, i)}", t.failed[0] if t.failed else "diverged"))
        what = "over the whole run" if window == "all" else "over the tail window"
        if ratios:
            r = np.array(ratios)
            verdict = "no point violates the bound" if np.all(r[:, 0] >= 1) else "SOME POINTS VIOLATE THE BOUND"
            lines.append(
                f"- Theorem 1 bound ({HEADLINE[0]} form, q̄/W̄ {what}) / measured worst e_tail_max over the "
                f"seeds: **{g(np.min(r[:, 0]))} to {g(np.max(r[:, 0]))}** (median {g(np.median(r[:, 0]))}) "
                f"over {len(r)} points; / median e_tail_max {g(np.min(r[:, 1]))} to {g(np.max(r[:, 1]))}; "
                f"{verdict}."
            )
        if failed:
            lines.append(f"  Not evaluated ({window}): " + "; ".join(f"{p} ({why})" for p, why in failed) + ".")
    div = [
        f"{a.axis}={_label(a, i)}: {int(n)}/{an.study.seeds}"
        for a in an.axes.values()
        for i, n in enumerate(a.diverged)
        if n
    ]
    lines.append("- Diverged runs in the gain sweeps: " + ("; ".join(div) if div else "none") + ".")
    scalar = [t for a in an.axes.values() for t in a.bounds.get(("scalar", "all"), [])]
    if scalar:
        lines.append(
            f"- Literal (scalar λmin/λmax) form: conditions hold at {sum(t.feasible for t in scalar)} of "
            f"{len(scalar)} points."
        )
    cmp_ = an.compare
    for c, metric, pc in cmp_.rows:
        if metric in ("nn_err_transient_max", "w_dot_l2", "e_tail_max") or metric.startswith("tau_peak"):
            lines.append(
                f"- {metric}: {c} / {cmp_.reference} = **{est(pc.ratio)}** (geometric mean of paired ratios), "
                f"d_z = {g(pc.effect_size)}, {c} larger on {pc.frac_b_greater:.0%} of {pc.n} seeds."
            )
    lines.append("")
    return lines


def _theorem(an: Analysis) -> list[str]:
    return [
        SECTIONS[2],
        "",
        (
            "The paper's text of (30)-(37) lost minus signs and subscripts in extraction; docs/model.md §14 reconstructs the "
            "structure and this study evaluates exactly that:"
        ),
        "",
        (
            "- ‖e‖ ≤ √(ϑ1 ε1) / σ_min(L1) (37), ϑ1 = Σ_i [1/h_i11 + λmax(M_i)/h_i12 + λmax(M_i)/h_i13 + q_i t_d/h_i14], "
            "ε1 = Σ_i [d_i q̄_i1²/2 + q_i(μ_i + μ_i²/ϱ_i0) P̄²], q_i μ_i = 1/Γ_i, μ_i = 1 + ϱ_i, P̄ = W̄(1 + ‖κ_i‖);"
        ),
        (
            "- conditions h_i11 = λmin(k_i1) − 3d_i/2, h_i12 = λmin(k_i2) − d_i/2 − λmax(ξ_i)ϱ_i1/2, "
            "h_i13 = λmin(k_i2 + ξ_i) − λmax(ξ_i)/(2ϱ_i1), h_i14 = q_iϱ_i, h_i15 = q_i λmin[I − (μ_i + ϱ_i0)κ_iᵀκ_i], "
            "all > 0."
        ),
        "",
        "Choices made here (the reconstruction's free parts):",
        "",
        (
            "- The free constants ϱ_i, ϱ_i0, ϱ_i1 > 0 are chosen per point to minimise ϑ1·ε1: ϱ_i1 by a 1-D search "
            "(it only enters 1/h_i12 + 1/h_i13), ϱ_i0 at the h_i15 boundary less a 1e-6 relative margin "
            "(ε1 decreases in it), the ϱ_i by coordinate descent (bounded 1-D searches, scipy.optimize.minimize_scalar); a hand-computed case and "
            "a brute-force grid check the optimiser (tests/test_study_bound.py)."
        ),
        (
            "- Two forms. `scalar` is the literal text: λmin/λmax mix the axes. With the paper's gains it cannot hold: "
            "h_i12, h_i13 > 0 needs λmax(ξ)² < 4(λmin(k2) − d/2)λmin(k2 + ξ), and 2500² = 6.25e6 > 4·799·1600 = 5.11e6. "
            "`axiswise` ([choice]) applies the Young inequality behind h_i12/h_i13 per axis of the diagonal gains, with "
            "its own ϱ_i1a, and takes h_i12, h_i13 as the minima over axes; it is the headline form."
        ),
        (
            "- q̄_i1 (the DSC filter error bound) is the largest sup_t ‖ν_id − α_i1‖ of follower i over the suprema "
            "seeds; W̄ (bound on ‖W_i‖_F, one for the fleet) the largest sup_t ‖Ŵ_i‖_F over seeds and followers. "
            "`all`: sup over the whole run (the literal reading: constants valid for every t); `tail`: sup over the "
            "tail window only. These are measured, so the bound is an a-posteriori one."
        ),
        "- t_d = td_steps·dt (Remark 5), λmax(M_i) the largest mass entry, σ_min(L1) the smallest singular value of L1.",
        "- The bound is on the stacked error, so it also bounds max_i ‖e_i‖ = `e_tail_max`.",
        "",
    ]


def _per_axis(an: Analysis, pngs: dict[str, str]) -> list[str]:
    lines = [
        SECTIONS[3],
        "",
        (
            f"Median and 95 % quantile over {an.study.seeds} seeds with {an.study.level:.0%} bootstrap CIs "
            "(a diverged run counts as +∞)."
        ),
        "",
    ]
    for axis in an.axes.values():
        lines += [
            f"### {_axis_title(axis)}",
            "",
            f"![{axis.axis}]({pngs[axis.axis]})",
            "",
            (
                "| value | e_tail_max median (m) | e_tail_max q95 (m) | settle_time median (s) | settle_time q95 (s) "
                "| hull_dist_tail_max median (m) | hull_dist_tail_max q95 (m) | diverged |"
            ),
            "|---|---|---|---|---|---|---|---|",
        ]
        for i in range(len(axis.labels)):
            ps = axis.point_stats
            lines.append(
                f"| {_label(axis, i)} | {est(ps['e_tail_max']['median'][i])} | {est(ps['e_tail_max']['q95'][i])} "
                f"| {est(ps['settle_time']['median'][i])} | {est(ps['settle_time']['q95'][i])} "
                f"| {est(ps['hull_dist_tail_max']['median'][i])} | {est(ps['hull_dist_tail_max']['q95'][i])} "
                f"| {int(axis.diverged[i])} |"
            )
        lines.append("")
    return lines


def _scaling(an: Analysis) -> list[str]:
    lines = [
        SECTIONS[4],
        "",
        (
            "log e = a + b log x fitted to the per-point quantile of e_tail_max. Bootstrap CI: the seeds resampled "
            "jointly over points (they share seeds); OLS CI: from the fit residuals (t, P − 2 dof), which also "
            "absorbs curvature a power law misses. The bound column is the slope of the Theorem 1 bound "
            f"({HEADLINE[0]} form) over its feasible points, with q̄/W̄ measured over the whole run and over the tail."
        ),
        "",
        "| axis | quantile | slope b | bootstrap CI | OLS CI | R² | points | bound slope (all) | bound slope (tail) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    n_head = len(lines)
    for axis in an.axes.values():
        bs = [axis.bound_fit.get((HEADLINE[0], w)) for w in WINDOWS]
        for q, fit in axis.fits.items():
            lines.append(
                f"| {axis.axis} | {q:g} | {g(fit.slope)} | [{g(fit.ci_boot[0])}, {g(fit.ci_boot[1])}] "
                f"| [{g(fit.ci_ols[0])}, {g(fit.ci_ols[1])}] | {g(fit.r2)} | {fit.n_points} "
                f"| {' | '.join(g(b[0]) if b else '—' for b in bs)} |"
            )
    if len(lines) == n_head:
        lines.append("| (no numeric axis listed in fit.axes) | | | | | | | | |")
    lines.append("")
    return lines


def _theory(an: Analysis, ratio_png: str) -> list[str]:
    forms = an.study.forms
    head = " | ".join(f"bound {f}/{w} (m)" for f in forms for w in WINDOWS)
    lines = [
        SECTIONS[5],
        "",
        f"![bound / measured]({ratio_png})",
        "",
        (
            f"| point | max_i q̄_i1 (m/s) all / tail | W̄ all / tail | {head} | measured q95 (m) | measured max (m) "
            f"| ratio {HEADLINE[0]}/{HEADLINE[1]} : max | failed conditions ({HEADLINE[0]}, all) |"
        ),
        "|---|---|---|" + "---|" * (len(forms) * len(WINDOWS)) + "---|---|---|---|",
    ]
    for axis in an.axes.values():
        for i in range(len(axis.labels)):
            s = axis.samples["e_tail_max"][i]
            worst = float(np.nanmax(np.where(np.isnan(s), np.inf, s)))
            cells = [g(axis.bounds[(f, w)][i].bound) for f in forms for w in WINDOWS]
            head_t = axis.bounds.get(HEADLINE, [None] * len(axis.labels))[i]
            ratio = g(head_t.bound / worst) if head_t is not None and head_t.feasible else "—"
            failed = "; ".join(head_t.failed) if head_t is not None and head_t.failed else "none"
            lines.append(
                f"| {axis.axis}={_label(axis, i)} | {g(axis.qbar['all'][i].max())} / {g(axis.qbar['tail'][i].max())} "
                f"| {g(axis.wbar['all'][i])} / {g(axis.wbar['tail'][i])} | {' | '.join(cells)} "
                f"| {g(axis.point_stats['e_tail_max']['q95'][i].value)} | {g(worst)} | {ratio} | {failed} |"
            )
    repro = [a.reproduced for a in an.axes.values() if np.isfinite(a.reproduced)]
    lines += [
        "",
        (
            f"The suprema pass reproduced the stored runs' e_tail_max to a relative {g(max(repro) if repro else np.nan)} "
            "(it re-runs them with the same keys)."
        ),
        "",
    ]
    scalar_fail = [t for a in an.axes.values() for t in a.bounds.get(("scalar", "all"), []) if not t.feasible]
    if scalar_fail:
        lines += [
            f"Scalar (literal) form fails at {len(scalar_fail)} points; first reason: {scalar_fail[0].failed[0]}.",
            "",
        ]
    return lines


def _laws(an: Analysis, png: str) -> list[str]:
    cmp_ = an.compare
    lines = [
        SECTIONS[6],
        "",
        (
            f"Same {an.study.seeds} seeds for every controller (paired). Reference: {cmp_.reference}. Ratio: geometric "
            "mean of the per-seed ratios with its bootstrap CI; d_z: mean paired difference / its SD; sign test: "
            "two-sided exact p for P(controller > reference) = 1/2. A zero-width CI (and d_z = ±∞ when the paired "
            "difference does not vary at all) means the metric is set by the deterministic start of the run: the "
            "ocean disturbance starts at zero (docs/model.md §4), so transient peaks barely depend on the seed."
        ),
        "",
        f"![laws compared]({png})",
        "",
        (
            "| metric | controller | median (ref) | median (controller) | ratio controller/ref | mean difference "
            "| median difference | d_z | controller larger | sign-test p | seeds |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c, metric, pc in cmp_.rows:
        lines.append(
            f"| {metric} | {c} | {est(cmp_.medians[cmp_.reference][metric])} | {est(cmp_.medians[c][metric])} "
            f"| {est(pc.ratio)} | {est(pc.mean_diff)} | {est(pc.median_diff)} | {g(pc.effect_size)} "
            f"| {pc.frac_b_greater:.0%} | {g(pc.sign_p, 2)} | {pc.n} |"
        )
    lines += ["", "Diverged runs: " + ", ".join(f"{c}: {n}" for c, n in cmp_.diverged.items()) + ".", ""]
    return lines


def _files(pngs: list[str]) -> list[str]:
    return [
        SECTIONS[7],
        "",
        (
            f"- `{STORE}/<part>/results.nc`: every run's metrics (xarray/netCDF: variables = metrics, coordinates = "
            "controller, the swept axis, seed); open with `auvjax.sweep.open_results` or `xarray.open_dataset`."
        ),
        f"- `{STORE}/suprema.nc`: q̄_i1 and ‖Ŵ‖_F suprema (point × seed × follower).",
        manifest_note("identity hash"),
        "- " + ", ".join(f"`{p}`" for p in pngs) + ".",
        "",
    ]


def _summary(an: Analysis) -> dict[str, Any]:
    def num(x: Any) -> Any:
        v = float(x)
        return v if math.isfinite(v) else None

    out: dict[str, Any] = {"axes": {}, "compare": []}
    for axis in an.axes.values():
        out["axes"][axis.axis] = {
            "labels": [str(lab) for lab in axis.labels],
            "points": [
                {
                    name: {
                        q: {"value": num(e.value), "lo": num(e.lo), "hi": num(e.hi)}
                        for q, es in axis.point_stats[name].items()
                        for e in [es[i]]
                    }
                    for name in axis.point_stats
                }
                | {
                    "bounds": {f"{f}/{w}": axis.bounds[(f, w)][i].as_dict() for f, w in axis.bounds},
                    "qbar_all": axis.qbar["all"][i].tolist(),
                    "wbar_all": num(axis.wbar["all"][i]),
                    "diverged": int(axis.diverged[i]),
                }
                for i in range(len(axis.labels))
            ],
            "fits": {
                str(q): {
                    "slope": num(f.slope),
                    "ci_boot": list(map(num, f.ci_boot)),
                    "ci_ols": list(map(num, f.ci_ols)),
                    "r2": num(f.r2),
                }
                for q, f in axis.fits.items()
            },
        }
    for c, metric, pc in an.compare.rows:
        out["compare"].append(
            {
                "controller": c,
                "reference": an.compare.reference,
                "metric": metric,
                "ratio": list(map(num, pc.ratio[:3])),
                "mean_diff": list(map(num, pc.mean_diff[:3])),
                "effect_size": num(pc.effect_size),
                "frac_greater": pc.frac_b_greater,
                "sign_p": pc.sign_p,
                "n": pc.n,
            }
        )
    return out


def report(study: Study, out: Path, manifest: dict[str, Any]) -> Report:
    """The report of the stored study (:class:`~auvjax.study.kind.Report`): its PNGs, lines and summary."""
    an = analyse(study, out)
    written: list[Path] = []
    pngs = {}
    for axis in an.axes.values():
        name = f"axis_{axis.axis.replace('.', '_')}.png"
        written.append(plot_axis(axis, out / name, study.level))
        pngs[axis.axis] = name
    written.append(plot_ratios(an, out / "bound_ratio.png"))
    written.append(plot_compare(an, out / "laws_compared.png"))
    lines = [f"# Ultimate-bound study `{study.name}`", ""]
    lines += _what_was_run(an, out, manifest)
    lines += _headline(an)
    lines += _theorem(an)
    lines += _per_axis(an, pngs)
    lines += _scaling(an)
    lines += _theory(an, "bound_ratio.png")
    lines += _laws(an, "laws_compared.png")
    lines += _files([p.name for p in written])
    return Report(lines, _summary(an), written)
