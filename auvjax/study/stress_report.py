"""A stress study's ``report.md``, its PNGs and ``summary.json`` (:mod:`auvjax.study.stress`).

Contract::

    report(study, out_dir, manifest) -> Report    # the kind's report hook (auvjax.study.kind)

Readable without the code: what was run, the margins of every law (the headline), then one
section per stress with its figure, the per-level table, the laws compared (paired ratios and
which degrades least), the margins compared, the variants compared and the Pareto front.
"""

from __future__ import annotations

import math
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np

from ..reporting import pyplot, save_figure
from .kind import Report, manifest_note, part_table, rerun_block, run_text, scenario_line, what_was_run
from .paths import STORE
from .report import est, g
from .stress import Cell, StressAnalysis, StressResult, StressStudy, analyse_stress

SECTIONS = ("## What was run", "## Margins", "## Files")


def _units(metric: str) -> str:
    from ..quantities import table

    units = table("metrics").get(metric, {}).get("units", "1")
    return "" if units == "1" else f" {units}"


def _criterion(st: StressStudy) -> str:
    return f"{st.metric} < {st.threshold:g}{_units(st.metric)} in at least {st.fraction:.0%} of the seeds"


def plot_stress(r: StressResult, st: StressStudy, path: Path) -> Path:
    plt = pyplot()
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.2))
    x = r.levels * r.stress.scale
    logx = bool(np.all(x > 0) and x.max() / x.min() >= 20)
    for k, cell in enumerate(r.cells):
        color = f"C{k}"
        q = cell.point[st.metric]["q95"]
        v, lo, hi = (np.array([getattr(e, a) for e in q]) for a in ("value", "lo", "hi"))
        ok = np.isfinite(v)
        a0.plot(x[ok], v[ok], "o-", color=color, ms=4, label=cell.label)
        band = ok & np.isfinite(lo) & np.isfinite(hi)
        a0.fill_between(x[band], lo[band], hi[band], color=color, alpha=0.15, lw=0)
        f = cell.frac
        fv, flo, fhi = (np.array([getattr(e, a) for e in f]) for a in ("value", "lo", "hi"))
        a1.errorbar(x, fv, yerr=[fv - flo, fhi - fv], fmt="o-", color=color, ms=4, capsize=3, lw=1, label=cell.label)
    a0.axhline(st.threshold, color="k", ls=":", lw=1, label=f"threshold {st.threshold:g}")
    a0.set_yscale("log")
    a0.set_ylabel(f"95 % quantile of {st.metric} over seeds")
    a1.axhline(st.fraction, color="k", ls=":", lw=1, label=f"{st.fraction:.0%}")
    a1.set_ylim(-0.03, 1.03)
    a1.set_ylabel(f"fraction of seeds with {st.metric} < {st.threshold:g}")
    unit = "× the scenario's value" if r.relative else r.stress.unit
    for ax in (a0, a1):
        if logx:
            ax.set_xscale("log")
        ax.set_xlabel(f"{r.stress.title} ({unit})" if unit else r.stress.title)
        ax.legend(fontsize=7)
    fig.suptitle(f"{r.stress.title}: containment per law ({st.level:.0%} bootstrap CIs over {st.seeds} seeds)")
    return save_figure(fig, path)


def plot_pareto(r: StressResult, st: StressStudy, path: Path) -> Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.6))
    for k, cell in enumerate(r.cells):
        pts = [p for p in r.pareto if p["cell"] == cell.label and p["x"] is not None]
        xs = np.array([p["x"].value for p in pts])
        ys = np.array([p["y"].value for p in pts])
        ax.plot(xs, ys, "o-", color=f"C{k}", ms=4, lw=1, label=cell.label)
        front = [p for p in pts if p["front"]]
        ax.plot([p["x"].value for p in front], [p["y"].value for p in front], "o", mfc="none", mec="k", ms=9)
    ax.axhline(st.threshold, color="k", ls=":", lw=1)
    ax.set_xlabel(f"mean {r.stress.pareto} over seeds")
    ax.set_ylabel(f"95 % quantile of {st.metric}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.legend(fontsize=7, title="circled: Pareto front", title_fontsize=7)
    ax.set_title(f"{r.stress.title}: {r.stress.pareto} against {st.metric}", fontsize=10)
    return save_figure(fig, path)


def _what_was_run(an: StressAnalysis, out: Path, manifest: dict[str, Any]) -> list[str]:
    st = an.study
    first = st.sweep(next(iter(st.stresses)))
    tail = first.scenario["time"].get("tail_window", 20.0)
    total = st.n_runs
    lines = [
        *what_was_run(f"{st.kind} study", st, SECTIONS[0]),
        scenario_line(st.data),
        f"- Each run: {run_text(first)}; `e_tail_max` = max over the last {tail:g} s of max_i ‖e_i(t)‖.",
        f"- Controllers: {', '.join(c.label for c in first.controllers)}.",
        (
            f"- A run **contains** when {st.metric} < {st.threshold:g}{_units(st.metric)} (a diverged run does not). The **margin** of a "
            f"law is the last stress level, walking from the least stressed one, at which {_criterion(st)} with "
            "every less stressed level contained too; it is a tested level (`≥ v`, or `≤ v` where the small "
            "values are the stressed ones: no tested level failed; `< v` or `> v`: the least stressed level failed "
            "already)."
        ),
        (
            f"- Every level, law and variant uses the same {st.seeds} disturbance seeds (replicate j: PRNG key "
            f"run_key({first.seed}, j)): comparisons are paired. Margins: percentile intervals over {st.n_boot} "
            f"bootstrap resamples of the seeds (one resample shared by every law); other intervals BCa at {st.level:.0%}."
        ),
        f"- {total} runs in all ({total * first.n_steps:.3g} run-steps).",
        "",
    ]
    timings = manifest.get("timings", {})
    cells = {}
    for part, r in an.results.items():
        levels = ", ".join(r.level_text(i) for i in range(len(r.levels)))
        vary = f"; {r.stress.vary} = {', '.join(map(str, r.vary_values))}" if r.stress.vary else ""
        cells[part] = (f"{r.stress.axis} = {levels}{vary}", len(r.levels), f"`{r.stress.settings}`")
    lines += part_table(st, timings, ("stress", "swept", "levels", "settings of this stress"), cells)
    return lines + run_footer(st, out, timings, "Rerun (resumes: only missing chunks are simulated):")


def run_footer(st, out: Path, timings: dict[str, Any], rerun: str | None = None) -> list[str]:
    """The lines that close a study report's "What was run": the total wall time on this
    machine and the command that reruns the study (``rerun``: a line before it)."""
    wall = sum(float(v.get("wall_s") or 0) for v in timings.values())
    lines = [
        "",
        (
            f"Total wall time {wall:.0f} s on {platform.machine()} {platform.system()} with {os.cpu_count()} CPU "
            "core(s) (a shared machine: absolute times are indicative only)."
        ),
        "",
    ]
    if rerun:
        lines += [rerun, ""]
    return lines + rerun_block(st, out)


def _margins(an: StressAnalysis) -> list[str]:
    st = an.study
    lines = [
        SECTIONS[1],
        "",
        (
            f"Criterion: {_criterion(st)}. Interval: {st.level:.0%} bootstrap percentile interval over the seeds; it "
            "covers the seed noise, not the grid: the true margin lies between the margin and the first failing level."
        ),
        "",
        (
            "| stress | controller | margin | seed-resampling interval | contained at the margin | first failing level "
            "| every level that contains |"
        ),
        "|---|---|---|---|---|---|---|",
    ]
    for r in an.results.values():
        for cell in r.cells:
            m = cell.margin
            at = f"{cell.frac[m.index].value:.0%}" if m.index >= 0 else "—"
            fail = r.level_text(m.index + 1) if m.index + 1 < m.n else "none"
            every = [r.level_text(j) for j, f in enumerate(cell.frac) if f.value >= st.fraction - 1e-12]
            ends = (m.lo, m.hi) if r.stress.largest else (m.hi, m.lo)  # the interval in increasing values
            lines.append(
                f"| {r.stress.title} | {cell.label} | {r.margin_text(m)} | [{r.margin_text(m, ends[0])}, "
                f"{r.margin_text(m, ends[1])}] | {at} | {fail} | {', '.join(every) or 'none'} |"
            )
    lines += [
        "",
        (
            "The last column shows where the response is not monotone in the stress: a level that contains beyond "
            "the first failing one does not count towards the margin."
        ),
        "",
    ]
    return lines


def _level_table(r: StressResult, st: StressStudy) -> list[str]:
    cols = [f"{m} median" for m in st.report_metrics] + [f"{st.metric} 95 % quantile"]
    lines = [
        f"| level | controller | contained | diverged | {' | '.join(cols)} |",
        "|---|---|---|---|" + "---|" * len(cols),
    ]
    for j in range(len(r.levels)):
        for cell in r.cells:
            vals = [_point(cell.point[m]["median"][j], m, st) for m in st.report_metrics]
            vals.append(est(cell.point[st.metric]["q95"][j]))
            f = cell.frac[j]
            lines.append(
                f"| {r.level_text(j)} | {cell.label} | {f.value:.0%} [{f.lo:.0%}, {f.hi:.0%}] "
                f"| {int(cell.diverged[j])} | {' | '.join(vals)} |"
            )
    return lines


def _point(e, metric: str, st: StressStudy) -> str:
    """A median with its CI; a ``settle_time`` at the end of the run reads as not settled."""
    duration = st.sweep(next(iter(st.stresses))).duration
    if metric == "settle_time" and e.value >= duration * (1 - 1e-9):
        return f"not settled (≥ {duration:g})"
    return est(e)


def _pc_row(pc) -> str:
    if pc is None:
        return "— (fewer than 2 seeds finite under both) | — | — | 0"
    return f"{est(pc.ratio)} | {pc.frac_b_greater:.0%} | {g(pc.sign_p, 2)} | {pc.n}"


def _least_degrading(r: StressResult, st: StressStudy) -> list[str]:
    """Per variant, which law's metric changes least from the least to the most stressed level.

    Only lines that contain at the least stressed level, with no diverged seed at the most
    stressed one, are ranked (a relative change of a line that never contains, or of the
    seeds that survived, says nothing); the medians at the stressed level stand beside the factors.
    """
    j = len(r.levels) - 1
    out = []
    for variant in dict.fromkeys(c.variant for c in r.cells):
        group = [c for c in r.cells if c.variant == variant]
        ranked = [
            c
            for c in group
            if c.frac[0].value >= st.fraction - 1e-12 and not c.diverged[j] and math.isfinite(c.degradation[j].value)
        ]
        where = f" ({variant})" if variant is not None else ""
        left = [c.label for c in group if c not in ranked]
        note = f" Not ranked (not contained at {r.level_text(0)}, or diverged): {', '.join(left)}." if left else ""
        if len(ranked) < 2:
            out.append(f"- {r.level_text(0)} → {r.level_text(j)}{where}: fewer than two lines to rank.{note}")
            continue
        best = min(ranked, key=lambda c: c.degradation[j].value)
        worst = max(ranked, key=lambda c: c.degradation[j].value)
        parts = ", ".join(
            f"{c.controller} ×{est(c.degradation[j])} (median {g(c.point[st.metric]['median'][j].value)})"
            for c in ranked
        )
        verdict = (
            f"alike (within 5 %; {best.controller} least)"
            if worst.degradation[j].value <= 1.05 * best.degradation[j].value
            else f"**{best.controller} changes least**"
        )
        out.append(
            f"- {r.level_text(0)} → {r.level_text(j)}{where}: {st.metric} changes by a factor (geometric mean over "
            f"seeds) of {parts}: {verdict}. A line that starts from a larger error changes by a smaller factor for "
            f"the same end value: read the medians too.{note}"
        )
    return out


def _stress_section(r: StressResult, st: StressStudy, pngs: list[str]) -> list[str]:
    lines = [f"## {r.stress.title} (`{r.stress.axis}`)", ""]
    lines += [f"![{r.stress.title}]({pngs[0]})", ""]
    lines += _level_table(r, st) + [""]
    ratio_head = "ratio other/ref (geometric mean, CI) | other larger | sign-test p | seeds |"
    if r.law_rows:
        lines += [
            "### Laws compared",
            "",
            (
                f"Paired over the seeds: {st.metric} of each law against {r.cells[0].controller} with the same "
                "variant, at every level."
            ),
            "",
            f"| level | ref | other | {ratio_head}",
            "|---|---|---|---|---|---|---|",
        ]
        lines += [f"| {r.level_text(j)} | {a} | {b} | {_pc_row(pc)} |" for a, b, j, pc in r.law_rows]
        lines += ["", "### Which law degrades least", "", *_least_degrading(r, st), ""]
        lines += [
            "| level | ref | other | degradation ratio other/ref | other larger | sign-test p | seeds |",
            "|---|---|---|---|---|---|---|",
        ]
        lines += [f"| {r.level_text(j)} | {a} | {b} | {_pc_row(pc)} |" for a, b, j, pc in r.degradation_rows]
        lines.append("")
    if r.variant_rows:
        first = r.cells[0].variant
        lines += [
            f"### Variants compared ({r.stress.vary})",
            "",
            f"Paired over the seeds, per law: {st.metric} with each variant against {first}.",
            "",
            f"| level | controller | variant | {ratio_head}",
            "|---|---|---|---|---|---|---|",
        ]
        lines += [f"| {r.level_text(j)} | {c} | {v} | {_pc_row(pc)} |" for c, v, j, pc in r.variant_rows]
        lines.append("")
    if r.margin_rows:
        lines += [
            "### Margins compared",
            "",
            (
                "On the same bootstrap resamples of the seeds: the share in which b's margin is more tolerant "
                "(a more stressed level), equal, or less tolerant than a's."
            ),
            "",
            "| a | b | b more tolerant | equal | b less tolerant |",
            "|---|---|---|---|---|",
        ]
        lines += [f"| {a} | {b} | {gt:.0%} | {eq:.0%} | {lt:.0%} |" for a, b, gt, eq, lt in r.margin_rows]
        lines.append("")
    if r.pareto:
        lines += [
            f"### Pareto front: {r.stress.pareto} against {st.metric}",
            "",
            f"![Pareto front]({pngs[1]})",
            "",
            f"| controller | level | mean {r.stress.pareto} | {st.metric} 95 % quantile | on the front |",
            "|---|---|---|---|---|",
        ]
        lines += [
            f"| {p['cell']} | {r.level_text(p['level'])} | {est(p['x']) if p['x'] else '—'} | {est(p['y'])} "
            f"| {'yes' if p['front'] else ''} |"
            for p in r.pareto
        ]
        lines.append("")
    return lines


def _num(x: Any) -> Any:
    v = float(x)
    return v if math.isfinite(v) else None


def _estimate(e) -> dict[str, Any]:
    return {"value": _num(e.value), "lo": _num(e.lo), "hi": _num(e.hi)}


def _cell_summary(r: StressResult, cell: Cell, st: StressStudy) -> dict[str, Any]:
    m = cell.margin
    level = lambda i: None if i < 0 else float(r.levels[i])
    before = -math.inf if r.stress.largest else math.inf  # where "fails at the least stressed level" lies
    ends = sorted((level(i) for i in (m.lo, m.hi)), key=lambda v: before if v is None else v)
    return {
        "controller": cell.controller,
        "variant": cell.variant,
        "margin": {"value": level(m.index), "lo": ends[0], "hi": ends[1], "censored": m.censored},
        "contained_frac": [_estimate(e) for e in cell.frac],
        "q95": [_estimate(e) for e in cell.point[st.metric]["q95"]],
        "median": {k: [_estimate(e) for e in v["median"]] for k, v in cell.point.items()},
        "degradation": [_estimate(e) for e in cell.degradation],
        "diverged": cell.diverged.tolist(),
    }


def _summary(an: StressAnalysis) -> dict[str, Any]:
    st = an.study
    return {
        "kind": st.kind,
        "criterion": {"metric": st.metric, "threshold": st.threshold, "fraction": st.fraction},
        "stresses": {
            part: {
                "axis": r.stress.axis,
                "levels": r.levels.tolist(),
                "scale": r.stress.scale,
                "unit": r.stress.unit,
                "relative": r.relative,
                "cells": [_cell_summary(r, c, st) for c in r.cells],
                "pareto": [
                    {"cell": p["cell"], "level": float(r.levels[p["level"]]), "front": p["front"]}
                    | ({"x": _estimate(p["x"])} if p["x"] else {})
                    | {"y": _estimate(p["y"])}
                    for p in r.pareto
                ],
            }
            for part, r in an.results.items()
        },
    }


def report(study: StressStudy, out: Path, manifest: dict[str, Any]) -> Report:
    """The report of the stored stress study (:class:`~auvjax.study.kind.Report`)."""
    an = analyse_stress(study, out)
    written: list[Path] = []
    body: list[str] = []
    for part, r in an.results.items():
        pngs = [f"stress_{part}.png"]
        written.append(plot_stress(r, study, out / pngs[0]))
        if r.pareto:
            pngs.append(f"pareto_{part}.png")
            written.append(plot_pareto(r, study, out / pngs[1]))
        body += _stress_section(r, study, pngs)
    lines = [f"# {study.kind.capitalize()} study `{study.name}`", ""]
    lines += _what_was_run(an, out, manifest) + _margins(an) + body
    store = (
        f"- `{STORE}/<stress>/results.nc`: every run's metrics (xarray/netCDF; coordinates controller, the "
        "stress axis, the vary axis, seed); open with `auvjax.sweep.open_results`."
    )
    return Report(lines + files_section(store, written), _summary(an), written)


def files_section(store: str, written: list[Path]) -> list[str]:
    """The Files section of a stress or laws report: ``store`` (what the store holds), the
    manifest, the figures."""
    return [SECTIONS[2], "", store, manifest_note(), "- " + ", ".join(f"`{p.name}`" for p in written) + ".", ""]
