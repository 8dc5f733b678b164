"""The paper's Figs. 2-11 for one scenario, with the metric values behind them (SPEC §13).

:func:`make_figures` runs the three laws the paper shows on the same disturbance seed
(PNDSC and NDSC with state feedback, PNDSC with output feedback), writes the PNGs with
:mod:`auvjax.plotting`, ``metrics.json`` (every metric of every run) and ``figures.md``,
one page listing each figure file with the numbers it illustrates. Everything written is a
function of the scenario, the seed and the options only (no timings, no dates), so two
calls with the same arguments write the same files.

Figure map (the paper's numbering; Fig. 1, the topology, is an image we do not have):

- Figs. 2, 3, 6: PNDSC, state feedback: paths and hull, ``‖z_i1‖``, control inputs.
- Figs. 4, 5: NN estimate against the true lumped dynamics ``f_i`` (13), PNDSC (Fig. 4) and
  NDSC (Fig. 5), plus their NN errors on one log-scale plot.
- Figs. 7-11: PNDSC, output feedback: paths, ``‖z_i1‖``, observer, NN, control inputs.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from . import plotting, reporting
from ._io import jsonable
from .quantities import table

#: The runs behind the figures: label -> (law, feedback).
RUNS: dict[str, tuple[str, str]] = {
    "PNDSC state": ("pndsc", "state"),
    "NDSC state": ("ndsc", "state"),
    "PNDSC output": ("pndsc", "output"),
}

#: Units and meaning of the metrics quoted (SPEC §11; :mod:`auvjax.quantities`' ``short`` entries).
UNITS: dict[str, tuple[str, str]] = {
    name: (entry.get("short_units", entry["units"]), entry["short"])
    for name, entry in table("metrics").items()
    if "short" in entry
}


@dataclasses.dataclass(frozen=True)
class Figure:
    """One figure file: what it shows and which run's metrics stand behind it."""

    file: str
    caption: str
    runs: tuple[str, ...]
    metrics: tuple[str, ...]


#: Metrics quoted with each kind of figure.
_PATHS = ("e_tail_max", "hull_dist_tail_max", "inside_hull_frac", "settle_time")
_Z1 = ("z1_tail_max", "e_peak")
_NN = ("nn_err_transient_max", "nn_err_tail_rms", "w_dot_l2")
_TAU = ("tau_peak", "tau_energy")
_S, _N, _O = ("PNDSC state",), ("NDSC state",), ("PNDSC output",)

FIGURES = (
    Figure("fig2_paths.png", "Fig. 2: follower and leader paths, leaders' hull at five instants", _S, _PATHS),
    Figure("fig3_z1.png", "Fig. 3: surface errors ‖z_i1‖ (log scale)", _S, _Z1),
    Figure("fig4_nn_pndsc.png", "Fig. 4: f_i and Ŵᵀφ for F1 with PNDSC", _S, _NN),
    Figure("fig5_nn_ndsc.png", "Fig. 5: f_i and Ŵᵀφ for F1 with NDSC (same gains, same seed)", _N, _NN),
    Figure(
        "fig4_5_nn_error.png",
        "Figs. 4-5 compared: max_i ‖Ŵᵀφ − f_i‖, PNDSC vs NDSC (log scale)",
        _S + _N,
        ("nn_err_transient_max", "w_dot_l2"),
    ),
    Figure("fig6_tau.png", "Fig. 6: control inputs τ_i, PNDSC", _S, _TAU),
    Figure("fig6_tau_ndsc.png", "Fig. 6 with NDSC (not in the paper; for comparison)", _N, _TAU),
    Figure("fig7_paths.png", "Fig. 7: paths, output feedback", _O, _PATHS),
    Figure("fig8_z1.png", "Fig. 8: ‖z_i1‖, output feedback", _O, _Z1),
    Figure(
        "fig9_observer.png", "Fig. 9: observed ν̂ and true ν of F1", _O, ("obs_err_tail_max", "eta_obs_err_tail_max")
    ),
    Figure("fig10_nn.png", "Fig. 10: f_i and Ŵᵀφ(ξ̂) for F1, output feedback", _O, _NN),
    Figure("fig11_tau.png", "Fig. 11: control inputs, output feedback", _O, _TAU),
    Figure(
        "figS1_containment_error.png",
        "Supplement: max_i ‖e_i(t)‖ of the three runs (log scale)",
        tuple(RUNS),
        ("e_tail_max", "settle_time"),
    ),
)


def fmt(value: Any) -> str:
    """Compact text of a metric value (scalar or small vector)."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return reporting.fmt(arr, ".4g", nan="NaN")
    return "(" + ", ".join(fmt(v) for v in arr.ravel()) + ")"


def _plot_all(recs: Mapping[str, dict], out: Path) -> list[Path]:
    s, n, o = recs["PNDSC state"], recs["NDSC state"], recs["PNDSC output"]
    return [
        plotting.plot_paths(s, out / "fig2_paths.png", "Fig. 2: paths in the plane, PNDSC"),
        plotting.plot_z1(s, out / "fig3_z1.png", "Fig. 3: surface errors ‖z_i1‖, PNDSC"),
        plotting.plot_nn(s, out / "fig4_nn_pndsc.png", title="Fig. 4: f and its NN estimate, F1, PNDSC"),
        plotting.plot_nn(n, out / "fig5_nn_ndsc.png", title="Fig. 5: f and its NN estimate, F1, NDSC"),
        plotting.plot_nn_error_compare({"PNDSC": s, "NDSC": n}, out / "fig4_5_nn_error.png"),
        plotting.plot_tau(s, out / "fig6_tau.png", "Fig. 6: control inputs τ_i, PNDSC"),
        plotting.plot_tau(n, out / "fig6_tau_ndsc.png", "Control inputs τ_i, NDSC (for comparison with Fig. 6)"),
        plotting.plot_paths(o, out / "fig7_paths.png", "Fig. 7: paths, output feedback"),
        plotting.plot_z1(o, out / "fig8_z1.png", "Fig. 8: ‖z_i1‖, output feedback"),
        plotting.plot_observer(o, out / "fig9_observer.png"),
        plotting.plot_nn(o, out / "fig10_nn.png", title="Fig. 10: f and its NN estimate, F1, output feedback"),
        plotting.plot_tau(o, out / "fig11_tau.png", "Fig. 11: control inputs, output feedback"),
        plotting.plot_containment_error(dict(recs), out / "figS1_containment_error.png"),
    ]


def figures_markdown(metrics: Mapping[str, Mapping[str, Any]], setup: Mapping[str, Any]) -> str:
    """The one-page listing of the figure files with the metric values behind them."""
    lines = [
        "# Figures 2-11 of Peng et al. (2015), reproduced by auvjax",
        "",
        (
            f"Scenario `{setup['scenario']}`, disturbance seed {setup['seed']}, {setup['duration']:g} s at "
            f"dt = {setup['dt']:g} s ({setup['precision']}), tail window {setup['tail_window']:g} s, "
            f"samples every {setup['save_every']} steps. The three runs share the seed (same ocean disturbance)."
        ),
        "",
        f"Rerun: `{setup['command']}`",
        "",
    ]
    if setup["tail_window"] >= setup["duration"]:
        lines += [
            (
                f"Note: the tail window covers the whole {setup['duration']:g} s run, so the `*_tail_*` values "
                "include the initial transient."
            ),
            "",
        ]
    lines += [
        "| file | shows | run | metric values |",
        "|---|---|---|---|",
    ]
    for fig in FIGURES:
        cells = []
        for name in fig.metrics:
            vals = [metrics[r][name] for r in fig.runs if name in metrics[r]]
            if not vals:
                continue
            unit = UNITS[name][0]
            text = " / ".join(fmt(v) for v in vals)
            cells.append(f"`{name}` = {text}{' ' + unit if unit else ''}")
        lines.append(f"| [{fig.file}]({fig.file}) | {fig.caption} | {' / '.join(fig.runs)} | {'; '.join(cells)} |")
    s, n = metrics["PNDSC state"], metrics["NDSC state"]
    lines += ["", "## PNDSC against NDSC (SPEC §13: PNDSC learns with a much smaller transient error)", ""]
    for name in ("nn_err_transient_max", "w_dot_l2", "e_tail_max", "tau_energy"):
        a, b = float(np.asarray(s[name])), float(np.asarray(n[name]))
        ratio = b / a if a > 0 else float("nan")
        lines.append(f"- `{name}`: PNDSC {fmt(a)}, NDSC {fmt(b)}, NDSC/PNDSC = {fmt(ratio)}")
    peak_ratio = np.asarray(n["tau_peak"], float) / np.asarray(s["tau_peak"], float)
    lines.append(f"- `tau_peak` NDSC/PNDSC per axis = {fmt(peak_ratio)}")
    lines += [
        "",
        "## Metrics",
        "",
        "| metric | unit | " + " | ".join(metrics) + " | meaning |",
        "|---|---|" + "---|" * len(metrics) + "---|",
    ]
    for name, (unit, what) in UNITS.items():
        row = [fmt(metrics[r][name]) if name in metrics[r] else "—" for r in metrics]
        lines.append(f"| `{name}` | {unit} | " + " | ".join(row) + f" | {what} |")
    diverged = [r for r in metrics if bool(np.asarray(metrics[r]["diverged"]))]
    lines += ["", f"Diverged runs: {', '.join(diverged) if diverged else 'none'}.", ""]
    return "\n".join(lines)


def make_figures(
    out_dir: str | Path,
    scenario: Mapping[str, Any] | str = "paper",
    *,
    seed: int = 0,
    duration: float | None = None,
    dt: float | None = None,
    save_every: int = 10,
    x64: bool = False,
    scenario_label: str = "paper",
    command: str = "auvjax figures --out DIR",
    on_run: Any = None,
) -> list[Path]:
    """Run the three laws on ``seed`` and write the figures, ``metrics.json`` and ``figures.md``.

    ``on_run(label, wall_seconds)`` is called after each run (timings stay out of the files).
    Returns the paths written.
    """
    import time

    from .scenario import load_scenario, validate
    from .simulation import simulate

    data = load_scenario(scenario) if isinstance(scenario, str) else dict(scenario)
    validate(data)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    recs, metrics = {}, {}
    cfg = None
    for label, (law, feedback) in RUNS.items():
        t0 = time.perf_counter()
        res = simulate(
            data, seed=seed, x64=x64, law=law, feedback=feedback, duration=duration, dt=dt, save_every=save_every
        )
        if on_run is not None:
            on_run(label, time.perf_counter() - t0)
        recs[label], metrics[label], cfg = res.records, res.metrics, res.config
    paths = _plot_all(recs, out)
    setup = {
        "scenario": scenario_label,
        "seed": seed,
        "duration": cfg.n_steps * cfg.dt,
        "dt": cfg.dt,
        "precision": "float64" if x64 else "float32",
        "tail_window": cfg.tail_window,
        "save_every": save_every,
        "command": command,
    }
    (out / "metrics.json").write_text(
        json.dumps(
            {
                "setup": {k: v for k, v in setup.items() if k != "command"},
                "runs": {r: {k: jsonable(v) for k, v in m.items()} for r, m in metrics.items()},
            },
            indent=2,
        )
        + "\n"
    )
    (out / "figures.md").write_text(figures_markdown(metrics, setup))
    return paths + [out / "metrics.json", out / "figures.md"]
