"""The laws study's ``report.md``, its PNGs and ``summary.json`` (:mod:`auvjax.study.laws`).

Contract::

    report(study, out_dir, manifest) -> Report    # the kind's report hook (auvjax.study.kind)

It opens with "The paper's claim against measurement" (what holds, over which window, by how
much, and what it depends on), then what was run, then one section per stress: the paired
ratio of every metric at every level, the crossover times and the running ratio of the NN
error profiles over time.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..reporting import pyplot, save_figure
from .kind import Report, part_table, run_text, scenario_line, what_was_run
from .laws import LawsAnalysis, LawsResult, analyse_laws, reference_level
from .paths import STORE
from .report import est, g
from .stress import StressStudy
from .stress_report import files_section, run_footer

SECTIONS = ("## The paper's claim against measurement", "## What was run", "## Files")
#: Times (s) at which the running ratio is tabulated (those inside the run).
RATIO_TIMES = (0.0, 0.001, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0)


def _verdict(pc, ref: str, other: str) -> str:
    if pc is None or not np.isfinite(pc.ratio.value):
        return "no comparison (fewer than 2 seeds finite under both)"
    r = pc.ratio
    if r.lo > 1:
        return f"**{ref} smaller**, by {g(r.value)}× [{g(r.lo)}, {g(r.hi)}]"
    if r.hi < 1:
        return f"**{other} smaller**, by {g(1 / r.value)}× [{g(1 / r.hi)}, {g(1 / r.lo)}]"
    return f"no difference resolved ({g(r.value)}× [{g(r.lo)}, {g(r.hi)}])"


def _sign(pc) -> int:
    if pc is None or not np.isfinite(pc.ratio.value):
        return 0
    return 1 if pc.ratio.lo > 1 else -1 if pc.ratio.hi < 1 else 0


def _window(metric: str, end: float, tail: tuple[float, float] | None = None) -> str:
    """The time window a metric covers, in words."""
    if "_after_" in metric:
        start = metric.split("_after_")[1].removesuffix("ms")
        return f"[{float(start) / 1e3:g}, {end:g}] s"
    if metric.endswith("_transient") or metric == "nn_err_transient_max":
        return f"[0, {end:g}] s"
    if "tail" in metric:
        return f"[{tail[0]:g}, {tail[1]:g}] s" if tail else "the tail window"
    return "the run"


def _crossing_text(x, ref: str) -> str:
    if x.median is None:
        return f"{x.frac:.0%} of seeds"
    return f"t = {g(x.median.value)} s [{g(x.median.lo)}, {g(x.median.hi)}] ({x.frac:.0%} of seeds)"


def _claim(an: LawsAnalysis) -> list[str]:
    st = an.study
    part = next(iter(an.results))
    r = an.results[part]
    j = reference_level(r)
    scenario = st.sweep(part).scenario
    end = float(scenario["time"].get("transient_end", 5.0))
    duration = st.sweep(part).duration
    tail = (max(0.0, duration - float(scenario["time"].get("tail_window", 20.0))), duration)
    ref, other = r.reference, r.others[0]
    lines = [
        SECTIONS[0],
        "",
        (
            "The paper's claim: the predictor-based update of PNDSC learns the unknown dynamics with a smoother, "
            "faster transient than NDSC's, whose update is driven by the velocity error z_2 (large at t = 0). "
            f"Measured here as the paired ratio {other} / {ref} of each metric over {st.seeds} seeds of random "
            f"initial states (stress `{part}` at {r.axis} = {r.labels[j]}); a ratio > 1 means {ref} is the smaller. "
            f"Intervals: {st.level:.0%} BCa bootstrap over the seeds."
        ),
        "",
        f"| metric | window | {other} / {ref} [CI] | seeds with {other} larger | verdict |",
        "|---|---|---|---|---|",
    ]
    for m, rows in r.ratios.items():
        pc = rows[0][j]
        frac = "—" if pc is None else f"{pc.frac_b_greater:.0%}"
        ratio = "—" if pc is None else est(pc.ratio)
        lines.append(f"| `{m}` | {_window(m, end, tail)} | {ratio} | {frac} | {_verdict(pc, ref, other)} |")
    x_other, x_ref = r.crossover[0][j]
    lines += [
        "",
        (
            f"**Crossover** (NN-error profile on log-spaced bins): {other}'s NN error stays below {ref}'s from "
            f"{_crossing_text(x_other, ref)}; {ref}'s stays below {other}'s from {_crossing_text(x_ref, ref)}."
        ),
        "",
        (
            "**What it depends on** (the verdict of each NN-error metric at each level of each stress; "
            f"`+`: {ref} smaller, `−`: {other} smaller, `0`: not resolved):"
        ),
        "",
        "| stress | level | " + " | ".join(f"`{m}`" for m in r.ratios if m.startswith("nn_err")) + " | crossover |",
        "|---|---|" + "---|" * sum(m.startswith("nn_err") for m in r.ratios) + "---|",
    ]
    for p, res in an.results.items():
        for k, lab in enumerate(res.labels):
            signs = " | ".join(
                {1: "+", -1: "−", 0: "0"}[_sign(rows[0][k])] for m, rows in res.ratios.items() if m.startswith("nn_err")
            )
            xo = res.crossover[0][k][0]
            cross = "—" if xo.median is None else f"{g(xo.median.value)} s ({xo.frac:.0%})"
            lines.append(f"| {p} | {res.axis} = {lab} | {signs} | {cross} |")
    lines += ["", *_summary_sentences(an, end), ""]
    return lines


def _summary_sentences(an: LawsAnalysis, end: float) -> list[str]:
    """The headline in words: which windows favour which law, at the reference level of every stress."""
    out = []
    first = next(iter(an.results.values()))
    ref, other = first.reference, first.others[0]
    for p, r in an.results.items():
        j = reference_level(r)
        ref_wins = [m for m, rows in r.ratios.items() if m.startswith("nn_err") and _sign(rows[0][j]) > 0]
        other_wins = [m for m, rows in r.ratios.items() if m.startswith("nn_err") and _sign(rows[0][j]) < 0]
        flips = []
        for m, rows in r.ratios.items():
            signs = {_sign(pc) for pc in rows[0]} - {0}
            if len(signs) > 1:
                flips.append(m)
        text = (
            f"- `{p}` ({r.axis} from {r.labels[0]} to {r.labels[-1]}): at {r.labels[j]}, {ref} has the smaller NN "
            f"error in {', '.join(f'`{m}`' for m in ref_wins) or 'no window'}; {other} in "
            f"{', '.join(f'`{m}`' for m in other_wins) or 'no window'}."
        )
        if flips:
            text += f" The verdict changes sign over the levels for {', '.join(f'`{m}`' for m in flips)}."
        else:
            text += " No verdict changes sign over the levels."
        out.append(text)
    return out


def _what_was_run(an: LawsAnalysis, out: Path, manifest: dict[str, Any]) -> list[str]:
    st = an.study
    first = st.sweep(next(iter(st.stresses)))
    scenario = first.scenario
    total = st.n_runs
    lines = [
        *what_was_run("laws study", st, SECTIONS[1]),
        scenario_line(st.data),
        (
            f"- Initial state per seed: {json.dumps({k: v for k, v in scenario['initial'].items() if k not in ('eta', 'nu')})}"
            " (auvjax.initial: the offsets from each follower's hull target scaled, then a disc, a heading and a "
            "velocity box drawn from the run's key)."
        ),
        f"- Each run: {run_text(first)}.",
        f"- Controllers: {', '.join(c.label for c in first.controllers)} (the first is the reference).",
        (
            f"- Every level and law uses the same {st.seeds} seeds (replicate j: PRNG key run_key({first.seed}, j), "
            "which draws both the disturbance and the initial state): comparisons are paired."
        ),
        f"- {total} runs in the store, and as many again in the profile pass ({total * first.n_steps:.3g} run-steps each).",
        "",
    ]
    timings = manifest.get("timings", {})
    cells = {
        part: (f"{r.axis} = {', '.join(r.labels)}", f"`{st.stresses[part].settings}`") for part, r in an.results.items()
    }
    lines += part_table(st, timings, ("stress", "swept", "settings of this stress"), cells, compile_s=False)
    return lines + run_footer(st, out, timings)


def plot_running(r: LawsResult, path: Path) -> Path:
    plt = pyplot()
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(12, 4.2))
    t = r.t_bins.copy()
    t[0] = t[1] / 2 if t.size > 1 else 1e-4  # the sample t = 0, drawn left of the first bin
    for j, lab in enumerate(r.labels):
        a0.plot(t, r.running[0, j], "-", color=f"C{j}", lw=1.2, label=lab)
        a1.plot(t, r.profile_median[0, j], "-", color=f"C{j}", lw=1.2, label=f"{r.reference}, {lab}")
        a1.plot(t, r.profile_median[1, j], "--", color=f"C{j}", lw=1.2, label=f"{r.others[0]}, {lab}")
    a0.axhline(1.0, color="k", ls=":", lw=1)
    for a in (a0, a1):
        a.set_xscale("log")
        a.set_yscale("log")
        a.set_xlabel("t (s; leftmost: t = 0)")
    a0.set_ylabel(f"median running ratio {r.others[0]} / {r.reference}")
    a1.set_ylabel("median NN-error profile")
    a0.set_title(f"{r.part}: {r.axis}")
    a0.legend(fontsize=7)
    a1.legend(fontsize=6, ncol=2)
    return save_figure(fig, path)


def _stress_section(r: LawsResult, st: StressStudy, png: str) -> list[str]:
    ref, other = r.reference, r.others[0]
    lines = [
        f"## Stress `{r.part}`: {r.title}",
        "",
        f"![{r.part}]({png})",
        "",
        f"Paired ratio {other} / {ref} (geometric mean over seeds [CI]; seeds with {other} larger).",
        "",
        "| metric | " + " | ".join(f"{r.axis} = {lab}" for lab in r.labels) + " |",
        "|---|" + "---|" * len(r.labels),
    ]
    for m, rows in r.ratios.items():
        cells = ["—" if pc is None else f"{est(pc.ratio)} ({pc.frac_b_greater:.0%})" for pc in rows[0]]
        lines.append(f"| `{m}` | " + " | ".join(cells) + " |")
    lines += [
        "",
        "| level | median of each law ("
        + ", ".join(f"`{m}`" for m in list(r.samples)[:3])
        + f") | {other} below {ref} "
        f"from | {ref} below {other} from | diverged ({ref} / {other}) |",
        "|---|---|---|---|---|",
    ]
    for j, lab in enumerate(r.labels):
        meds = "; ".join(f"{_median(v[0, j])} / {_median(v[1, j])}" for v in list(r.samples.values())[:3])
        xo, xr = r.crossover[0][j]
        lines.append(
            f"| {lab} | {meds} | {_crossing_text(xo, ref)} | {_crossing_text(xr, ref)} | "
            f"{r.diverged[0, j]} / {r.diverged[1, j]} |"
        )
    times = [t for t in RATIO_TIMES if t <= r.t_bins[-1]]
    idx = [int(np.searchsorted(r.t_bins, t, side="right") - 1) for t in times]
    lines += [
        "",
        f"Running ratio {other} / {ref} of the NN-error profiles (median over seeds) in the bin holding t:",
        "",
        "| level | " + " | ".join(f"t = {t:g} s" for t in times) + " |",
        "|---|" + "---|" * len(times),
    ]
    for j, lab in enumerate(r.labels):
        lines.append(f"| {lab} | " + " | ".join(g(r.running[0, j, i]) for i in idx) + " |")
    lines.append("")
    return lines


def _median(x: np.ndarray) -> str:
    x = x[np.isfinite(x)]
    return g(np.median(x)) if x.size else "—"


def _num(x: Any) -> Any:
    x = float(x)
    return x if np.isfinite(x) else None


def _summary(an: LawsAnalysis) -> dict[str, Any]:
    def pc_json(pc):
        if pc is None:
            return None
        r = pc.ratio
        return {"ratio": _num(r.value), "lo": _num(r.lo), "hi": _num(r.hi), "frac_other_larger": pc.frac_b_greater}

    out: dict[str, Any] = {"study": an.study.name, "kind": "laws", "stresses": {}}
    for part, r in an.results.items():
        out["stresses"][part] = {
            "axis": r.axis,
            "levels": r.labels,
            "reference": r.reference,
            "other": r.others[0],
            "ratios": {m: [pc_json(pc) for pc in rows[0]] for m, rows in r.ratios.items()},
            "diverged": r.diverged.tolist(),
            "crossover_other_below": [
                None
                if x.median is None
                else {"median": x.median.value, "lo": x.median.lo, "hi": x.median.hi} | {"frac": x.frac}
                for x, _ in r.crossover[0]
            ],
            "crossover_reference_below": [
                None
                if x.median is None
                else {"median": x.median.value, "lo": x.median.lo, "hi": x.median.hi} | {"frac": x.frac}
                for _, x in r.crossover[0]
            ],
        }
    return out


def report(study: StressStudy, out: Path, manifest: dict[str, Any]) -> Report:
    """The report of the stored laws study (:class:`~auvjax.study.kind.Report`)."""
    an = analyse_laws(study, out)
    written: list[Path] = []
    body: list[str] = []
    for part, r in an.results.items():
        png = f"laws_{part}.png"
        written.append(plot_running(r, out / png))
        body += _stress_section(r, study, png)
    lines = [f"# Laws study `{study.name}`", ""]
    lines += _claim(an) + _what_was_run(an, out, manifest) + body
    store = f"- `{STORE}/<stress>/results.nc`: every run's metrics; `{STORE}/profiles.nc`: the NN-error profiles."
    return Report(lines + files_section(store, written), _summary(an), written)
