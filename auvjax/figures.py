"""The paper's Figs. 2-11 for one scenario, with the metric values behind them (docs/model.md §13).

:func:`make_figures` runs the three laws the paper shows on the same disturbance seed
(PNDSC and NDSC with state feedback, PNDSC with output feedback) and PNDSC and NDSC over a
batch of seeds for Figs. 4-5, writes the PNGs with :mod:`auvjax.plotting`, ``metrics.json``
(every metric of every run of the seed), ``nn_error_over_time.json`` (the data of Figs. 4-5)
and ``figures.md``, one page listing each figure file with the numbers it illustrates. Everything written is a
function of the scenario, the seed and the options only (no timings, no dates), so two
calls with the same arguments write the same files.

Figure map (the paper's numbering; Fig. 1, the topology, is an image we do not have):

- Figs. 2, 3, 6: PNDSC, state feedback: paths and hull, ``‖z_i1‖``, control inputs.
- Figs. 4, 5: NN estimate against the true lumped dynamics ``f_i`` (13) for F1, PNDSC (Fig. 4)
  and NDSC (Fig. 5), on a log time axis from ``dt`` to the end of the run, with the NN error
  ``max_i ‖Ŵᵀφ − f_i‖`` over a batch of disturbance seeds (median and 5-95 % band); and both
  laws' NN errors on one log-log plot with the running ratio NDSC/PNDSC
  (:func:`nn_error_over_time`, data in ``nn_error_over_time.json``).
- Figs. 7-11: PNDSC, output feedback: paths, ``‖z_i1‖``, observer, NN, control inputs.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from . import plotting, reporting
from ._io import jsonable, write_bytes_atomic, write_json_atomic
from .logtime import DENSE, PER_DECADE, PREFIX, LogRecords, log_schedule, times
from .quantities import table

#: The runs behind the figures: label -> (law, feedback).
RUNS: dict[str, tuple[str, str]] = {
    "PNDSC state": ("pndsc", "state"),
    "NDSC state": ("ndsc", "state"),
    "PNDSC output": ("pndsc", "output"),
}

#: Units and meaning of the metrics quoted (docs/model.md §11; :mod:`auvjax.quantities`' ``short`` entries).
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
    Figure(
        "fig4_nn_pndsc.png",
        "Fig. 4: f_i and Ŵᵀφ for F1 with PNDSC (log time); NN error over the seeds (median, 5-95 %)",
        _S,
        _NN,
    ),
    Figure(
        "fig5_nn_ndsc.png",
        "Fig. 5: f_i and Ŵᵀφ for F1 with NDSC (log time; same gains, same seeds); NN error over the seeds",
        _N,
        _NN,
    ),
    Figure(
        "fig4_5_nn_error.png",
        "Figs. 4-5 compared: max_i ‖Ŵᵀφ − f_i‖ over the seeds (median, 5-95 %), log time, and the running "
        "ratio NDSC/PNDSC",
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


#: The quantiles of the bands over seeds: 5 %, median, 95 % (NumPy's default, linear interpolation).
QUANTILES = (0.05, 0.5, 0.95)
#: Times (seconds) at which figures.md quotes the data of Figs. 4-5 (those within the run).
QUOTE_TIMES = (0.0, 1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0)


def _quantiles(x: np.ndarray) -> np.ndarray:
    """``(3, K)``: :data:`QUANTILES` over axis 0 of ``x`` ``(S, K)``, NaN (a diverged run, a ratio
    with a zero denominator) left out; NaN where a column has no finite value."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN columns give NaN, as documented
        return np.nanquantile(np.where(np.isfinite(x), x, np.nan), QUANTILES, axis=0)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """``num / den`` where ``den > 0`` and both are finite, NaN elsewhere."""
    ok = (den > 0) & np.isfinite(den) & np.isfinite(num)
    return np.where(ok, num / np.where(ok, den, 1.0), np.nan)


@dataclasses.dataclass(frozen=True)
class NNErrorOverTime:
    """The NN error ``max_i ‖Ŵᵀφ − f_i‖`` of two or more laws over a batch of seeds, on the
    log-spaced steps of :func:`~auvjax.logtime.log_schedule` (what Figs. 4-5 plot).

    Attributes:
      steps: ``(K,)`` step indices; t: ``(K,)`` their times ``k dt`` (s).
      seeds: ``(S,)`` the disturbance seeds, shared by the laws (so the runs are paired).
      err: law label -> ``(S, K)`` NN error per seed (N, N·m).
      f, f_hat: law label -> ``(K, 3)``: F1's ``f`` and ``Ŵᵀφ`` in the run of ``seeds[0]``.
      diverged: law label -> ``(S,)`` the runs' ``diverged`` flags.
      setup: what produced the data (scenario label, feedback, dt, duration, precision, schedule).
    """

    steps: np.ndarray
    t: np.ndarray
    seeds: np.ndarray
    err: dict[str, np.ndarray]
    f: dict[str, np.ndarray]
    f_hat: dict[str, np.ndarray]
    diverged: dict[str, np.ndarray]
    setup: dict[str, Any]

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(self.err)

    def band(self, label: str) -> np.ndarray:
        """``(3, K)``: the 5 % quantile, the median and the 95 % quantile over the seeds."""
        return _quantiles(self.err[label])

    def ratio_of_medians(self, num: str, den: str) -> np.ndarray:
        """``(K,)``: median over seeds of ``num``'s error over that of ``den`` (NaN where it is 0)."""
        return _ratio(self.band(num)[1], self.band(den)[1])

    def paired_ratio(self, num: str, den: str) -> np.ndarray:
        """``(3, K)``: quantiles over seeds of the per-seed ratio ``err[num] / err[den]`` (same seed)."""
        return _quantiles(_ratio(self.err[num], self.err[den]))

    def crossover(self, a: str, b: str) -> tuple[float, np.ndarray]:
        """When ``a``'s error drops below ``b``'s for good (:func:`auvjax.transient.crossover_time`):
        of the medians, and per seed ``(S,)`` (NaN: not below at the end)."""
        from .transient import crossover_time

        ba, bb = self.band(a)[1], self.band(b)[1]
        return float(crossover_time(self.t, ba, bb)), crossover_time(self.t, self.err[a], self.err[b])

    def to_json(self) -> dict[str, Any]:
        """Everything plotted, with the per-seed data it is computed from (NaN as ``null``)."""
        labels = self.labels
        out: dict[str, Any] = {
            "setup": dict(self.setup),
            "quantiles": list(QUANTILES),
            "seeds": self.seeds,
            "steps": self.steps,
            "t": self.t,
            "laws": {},
        }
        for label in labels:
            q05, med, q95 = self.band(label)
            out["laws"][label] = {
                "median": med,
                "q05": q05,
                "q95": q95,
                "err": self.err[label],
                "diverged": self.diverged[label],
                "f_F1": self.f[label],
                "f_hat_F1": self.f_hat[label],
            }
        if len(labels) >= 2:
            num, den = labels[1], labels[0]
            q05, med, q95 = self.paired_ratio(num, den)
            out["ratio"] = {
                "of": f"{num}/{den}",
                "of_medians": self.ratio_of_medians(num, den),
                "paired": {"median": med, "q05": q05, "q95": q95},
            }
        return jsonable(out)


def nn_error_over_time(
    scenario: Mapping[str, Any] | str = "paper",
    seeds: Any = range(32),
    *,
    laws: tuple[str, ...] = ("pndsc", "ndsc"),
    feedback: str = "state",
    batch: Mapping[str, Any] | None = None,
    duration: float | None = None,
    dt: float | None = None,
    x64: bool = False,
    dense: float = DENSE,
    per_decade: int = PER_DECADE,
    scenario_label: str = "paper",
    on_run: Any = None,
    **config: Any,
) -> NNErrorOverTime:
    """The NN error of each law over ``seeds`` on a log-spaced time grid (one batch per law).

    ``scenario`` and ``batch`` go to :func:`~auvjax.simulation.simulate_batch` unchanged, so
    anything that varies per run there varies here: a scenario key that draws per-seed
    initial states, or ``batch`` fields (each with a leading axis of ``len(seeds)``). The laws
    share ``seeds``, hence disturbances: ratios per seed are paired. ``dense`` and
    ``per_decade`` set :func:`~auvjax.logtime.log_schedule`; ``**config`` goes to
    :func:`~auvjax.simulation.make_config` (``integrator``, ``disturbance``, ...).
    ``on_run(label, wall_seconds)`` is called after each law's batch.
    """
    import time

    from .scenario import ScenarioError, load_scenario, validate
    from .simulation import make_config, simulate_batch

    data = load_scenario(scenario) if isinstance(scenario, str) else dict(scenario)
    validate(data)
    seeds = np.asarray(list(seeds) if isinstance(seeds, range) else seeds)
    if seeds.ndim != 1 or seeds.size < 1:
        raise ValueError(f"seeds must be a non-empty 1-D sequence of integers (got shape {seeds.shape})")
    cfg = make_config(data, law=laws[0], feedback=feedback, duration=duration, dt=dt)
    if cfg.n_steps < 2:
        raise ScenarioError(
            f"a log time axis needs a run of at least 2 steps (duration {cfg.n_steps * cfg.dt:g} s at dt {cfg.dt:g} s "
            "is 1 step): give a longer duration"
        )
    steps = log_schedule(cfg.n_steps, cfg.dt, dense, per_decade)
    recorder = LogRecords(tuple(steps.tolist()), ("nn_err", "f", "f_hat"))
    err, f, f_hat, diverged = {}, {}, {}, {}
    shared = {"seeds": seeds, "x64": x64, "feedback": feedback, "duration": duration, "dt": dt}
    for law in laws:
        t0 = time.perf_counter()
        res = simulate_batch(data, batch, law=law, reducers=(recorder,), **shared, **config)
        label = law.upper()
        if on_run is not None:
            on_run(f"{label} {feedback}, {seeds.size} seeds", time.perf_counter() - t0)
        err[label] = np.asarray(res.metrics[PREFIX + "nn_err"], float)
        f[label] = np.asarray(res.metrics[PREFIX + "f"][0], float)
        f_hat[label] = np.asarray(res.metrics[PREFIX + "f_hat"][0], float)
        diverged[label] = np.asarray(res.metrics["diverged"], bool)
    setup = {
        "scenario": scenario_label,
        "feedback": feedback,
        "laws": list(err),
        "n_seeds": int(seeds.size),
        "duration": cfg.n_steps * cfg.dt,
        "dt": cfg.dt,
        "precision": "float64" if x64 else "float32",
        "dense": dense,
        "per_decade": per_decade,
        "batch_fields": sorted(batch or {}),
    }
    t = times(steps, cfg.dt, np.float64 if x64 else np.float32).astype(float)
    return NNErrorOverTime(steps, t, seeds, err, f, f_hat, diverged, setup)


def _plot_all(recs: Mapping[str, dict], bands: NNErrorOverTime, out: Path) -> list[Path]:
    s, n, o = recs["PNDSC state"], recs["NDSC state"], recs["PNDSC output"]
    count = bands.seeds.size
    nn = {}
    for label, fig, file in (("PNDSC", "Fig. 4", "fig4_nn_pndsc.png"), ("NDSC", "Fig. 5", "fig5_nn_ndsc.png")):
        nn[label] = plotting.plot_nn_log(
            bands.t,
            bands.f[label],
            bands.f_hat[label],
            bands.band(label),
            out / file,
            title=f"{fig}: f and its NN estimate, F1, {label} (seed {bands.seeds[0]}); NN error over {count} seeds",
        )
    return [
        plotting.plot_paths(s, out / "fig2_paths.png", "Fig. 2: paths in the plane, PNDSC"),
        plotting.plot_z1(s, out / "fig3_z1.png", "Fig. 3: surface errors ‖z_i1‖, PNDSC"),
        nn["PNDSC"],
        nn["NDSC"],
        plotting.plot_nn_error_bands(
            bands.t,
            {label: bands.band(label) for label in ("PNDSC", "NDSC")},
            bands.ratio_of_medians("NDSC", "PNDSC"),
            bands.paired_ratio("NDSC", "PNDSC"),
            out / "fig4_5_nn_error.png",
            ratio_label="NDSC/PNDSC",
            title=f"Figs. 4-5: NN error over {count} seeds, PNDSC vs NDSC",
        ),
        plotting.plot_tau(s, out / "fig6_tau.png", "Fig. 6: control inputs τ_i, PNDSC"),
        plotting.plot_tau(n, out / "fig6_tau_ndsc.png", "Control inputs τ_i, NDSC (for comparison with Fig. 6)"),
        plotting.plot_paths(o, out / "fig7_paths.png", "Fig. 7: paths, output feedback"),
        plotting.plot_z1(o, out / "fig8_z1.png", "Fig. 8: ‖z_i1‖, output feedback"),
        plotting.plot_observer(o, out / "fig9_observer.png"),
        plotting.plot_nn(o, out / "fig10_nn.png", title="Fig. 10: f and its NN estimate, F1, output feedback"),
        plotting.plot_tau(o, out / "fig11_tau.png", "Fig. 11: control inputs, output feedback"),
        plotting.plot_containment_error(dict(recs), out / "figS1_containment_error.png"),
    ]


def _nearest(t: np.ndarray, at: float) -> int:
    return int(np.argmin(np.abs(t - at)))


def _interval(q: np.ndarray, j: int) -> str:
    return f"{fmt(q[1, j])} [{fmt(q[0, j])}, {fmt(q[2, j])}]"


def nn_error_markdown(bands: NNErrorOverTime, num: str = "NDSC", den: str = "PNDSC") -> list[str]:
    """The lines of figures.md on the data of Figs. 4-5: the bands and ratios at :data:`QUOTE_TIMES`,
    the crossover time and the divergences."""
    t, count = bands.t, bands.seeds.size
    seeds = f"{bands.seeds[0]}" if count == 1 else f"{bands.seeds[0]}..{bands.seeds[-1]}"
    lines = [
        "",
        f"## NN error over time, {count} seeds (Figs. 4-5)",
        "",
        (
            f"max_i ‖Ŵᵀφ − f_i‖ (N, N·m) of {' and '.join(bands.labels)} ({bands.setup['feedback']} feedback) "
            f"over disturbance seeds {seeds}, shared by the laws (paired), sampled at {t.size} log-spaced steps: "
            f"every step up to {bands.setup['dense']:g} s, then {bands.setup['per_decade']} per decade "
            "(`nn_error_over_time.json` holds every value, per seed). Each cell: median [5 %, 95 %] over the "
            f"seeds; *ratio of medians* is the median of {num} over the median of {den}, *paired ratio* the "
            f"median [5 %, 95 %] of the per-seed ratios {num}/{den}. Figs. 4-5 start at the first step "
            "after t = 0 (a log axis has no 0); the row t = 0 is the value there."
        ),
        "",
        f"| t (s) | {den} | {num} | ratio of medians {num}/{den} | paired ratio {num}/{den} |",
        "|---:|---|---|---:|---|",
    ]
    lo, hi = bands.band(den), bands.band(num)
    ratio, paired = bands.ratio_of_medians(num, den), bands.paired_ratio(num, den)
    shown = sorted({_nearest(t, at) for at in QUOTE_TIMES if at <= t[-1] + bands.setup["dt"] * (1 + 1e-9)})
    for j in shown:
        # a zero median of the denominator (PNDSC at t = 0: ν̂(0) = ν(0)) under a positive numerator
        quoted = "∞" if lo[1, j] == 0 and hi[1, j] > 0 else fmt(ratio[j])
        lines.append(f"| {t[j]:.4g} | {_interval(lo, j)} | {_interval(hi, j)} | {quoted} | {_interval(paired, j)} |")
    median_cross, per_seed = bands.crossover(num, den)
    found = per_seed[np.isfinite(per_seed)]
    lines += [
        "",
        (
            f"- Crossover ({num} below {den} from then on): of the medians "
            + (f"t = {median_cross:.4g} s" if np.isfinite(median_cross) else "none within the run")
            + f"; per seed: {found.size} of {count} cross"
            + (
                f", median {fmt(np.median(found))} s, range [{fmt(found.min())}, {fmt(found.max())}] s"
                if found.size
                else ""
            )
            + "."
        ),
    ]
    dead = {label: int(np.sum(d)) for label, d in bands.diverged.items()}
    lines.append(
        "- Diverged runs (left out of the quantiles from where their error is not finite): "
        + ", ".join(f"{label} {n} of {count}" for label, n in dead.items())
        + "."
    )
    return lines


def figures_markdown(
    metrics: Mapping[str, Mapping[str, Any]], setup: Mapping[str, Any], bands: NNErrorOverTime | None = None
) -> str:
    """The one-page listing of the figure files with the metric values behind them (and, given
    ``bands``, the data of Figs. 4-5: :func:`nn_error_markdown`)."""
    lines = [
        "# Figures 2-11 of Peng et al. (2015), reproduced by auvjax",
        "",
        (
            f"Scenario `{setup['scenario']}`, disturbance seed {setup['seed']}, {setup['duration']:g} s at "
            f"dt = {setup['dt']:g} s ({setup['precision']}), tail window {setup['tail_window']:g} s, "
            f"samples every {setup['save_every']} steps. The three runs share the seed (same ocean disturbance)."
            + (
                f" Figs. 4-5 add PNDSC and NDSC on {bands.seeds.size} seeds, sampled on a log time grid (below)."
                if bands is not None
                else ""
            )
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
    lines += ["", "## PNDSC against NDSC (docs/model.md §13: PNDSC learns with a much smaller transient error)", ""]
    for name in ("nn_err_transient_max", "w_dot_l2", "e_tail_max", "tau_energy"):
        a, b = float(np.asarray(s[name])), float(np.asarray(n[name]))
        ratio = b / a if a > 0 else float("nan")
        lines.append(f"- `{name}`: PNDSC {fmt(a)}, NDSC {fmt(b)}, NDSC/PNDSC = {fmt(ratio)}")
    peak_ratio = np.asarray(n["tau_peak"], float) / np.asarray(s["tau_peak"], float)
    lines.append(f"- `tau_peak` NDSC/PNDSC per axis = {fmt(peak_ratio)}")
    if bands is not None:
        lines += nn_error_markdown(bands)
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
    n_seeds: int = 32,
    batch: Mapping[str, Any] | None = None,
    scenario_label: str = "paper",
    command: str = "auvjax figures --out DIR",
    on_run: Any = None,
) -> list[Path]:
    """Run the three laws on ``seed`` and PNDSC and NDSC on seeds ``seed .. seed + n_seeds - 1``
    (:func:`nn_error_over_time`, with ``batch`` its per-seed fields), and write the figures,
    ``metrics.json``, ``nn_error_over_time.json`` and ``figures.md``.

    ``on_run(label, wall_seconds)`` is called after each run (timings stay out of the files).
    Returns the paths written.
    """
    import time

    from .scenario import load_scenario, validate
    from .simulation import simulate

    data = load_scenario(scenario) if isinstance(scenario, str) else dict(scenario)
    validate(data)
    if not isinstance(n_seeds, (int, np.integer)) or isinstance(n_seeds, bool) or n_seeds < 1:
        raise ValueError(f"n_seeds must be an integer >= 1 (got {n_seeds!r})")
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
    horizon = {"duration": duration, "dt": dt, "x64": x64}
    bands = nn_error_over_time(
        data, np.arange(seed, seed + n_seeds), batch=batch, scenario_label=scenario_label, on_run=on_run, **horizon
    )
    paths = _plot_all(recs, bands, out)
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
    write_json_atomic(
        out / "metrics.json",
        {
            "setup": {k: v for k, v in setup.items() if k != "command"},
            "runs": {r: {k: jsonable(v) for k, v in m.items()} for r, m in metrics.items()},
        },
    )
    write_json_atomic(out / "nn_error_over_time.json", bands.to_json(), indent=None)
    write_bytes_atomic(out / "figures.md", figures_markdown(metrics, setup, bands).encode())
    return paths + [out / "metrics.json", out / "nn_error_over_time.json", out / "figures.md"]
