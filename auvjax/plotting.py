"""The paper's figures from one run's saved records (Figs. 2-11).

Every function takes the records of :class:`~auvjax.simulation.Result` for a single run
(``t`` ``(T,)``, ``eta`` ``(T, M, 3)``, ...) and writes one PNG, except the log-time
figures of the NN error (:func:`plot_nn_log`, :func:`plot_nn_error_bands`), which take the
arrays of :class:`~auvjax.figures.NNErrorOverTime`: times ``(K,)`` and bands over seeds
``(3, K)`` (5 % quantile, median, 95 % quantile). Matplotlib runs headless.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.patches import Polygon
from matplotlib.ticker import NullLocator

from .reporting import pyplot, save_figure

plt = pyplot()

_AXES = (("surge u", "m/s"), ("sway v", "m/s"), ("yaw rate r", "rad/s"))
_FORCES = (("surge", "N"), ("sway", "N"), ("yaw", "N·m"))


def _hull(points: np.ndarray) -> np.ndarray:
    """Convex hull vertices of 2-D points (monotone chain), counter-clockwise."""
    pts = sorted(map(tuple, points))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def plot_paths(rec: dict, path: Path, title: str = "Fig. 2: paths in the plane") -> Path:
    """Follower and leader paths with the leaders' convex hull at a few instants."""
    t, eta, lead = rec["t"], rec["eta"], rec["leaders"]
    fig, ax = plt.subplots(figsize=(8, 5.5))
    for j in range(lead.shape[1]):
        ax.plot(lead[:, j, 0], lead[:, j, 1], "k--", lw=1, label="leaders" if j == 0 else None)
    for i in range(eta.shape[1]):
        ax.plot(eta[:, i, 0], eta[:, i, 1], lw=1.3, label=f"F{i + 1}")
        ax.plot(eta[0, i, 0], eta[0, i, 1], "o", ms=4, color=ax.lines[-1].get_color())
    for idx in np.linspace(0, len(t) - 1, 5).astype(int):
        ax.add_patch(Polygon(_hull(lead[idx, :, :2]), closed=True, fill=False, ec="0.5", lw=0.8))
        ax.plot(eta[idx, :, 0], eta[idx, :, 1], "k.", ms=3)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.axis("equal")
    ax.legend(fontsize=8, loc="best")
    return save_figure(fig, path)


def plot_z1(rec: dict, path: Path, title: str = "Fig. 3: surface errors ‖z_i1‖") -> Path:
    t, z1 = rec["t"], rec["z1"]
    fig, ax = plt.subplots(figsize=(7, 4))
    for i in range(z1.shape[1]):
        ax.semilogy(t, np.linalg.norm(z1[:, i], axis=-1) + 1e-12, lw=1, label=f"F{i + 1}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("‖z_i1‖ (m)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def _two_windows(t: np.ndarray, split: float):
    """Masks of the transient ``t <= split`` and the rest (each at least one sample)."""
    early = t <= split
    late = ~early if (~early).any() else early
    return early, late


def plot_nn(rec: dict, path: Path, follower: int = 0, title: str = "Figs. 4-5: f and its NN estimate, F1") -> Path:
    """True ``f`` against ``W^T phi`` per axis: the transient [0, 5 s] and the rest, side by side."""
    t, f, f_hat = rec["t"], rec["f"], rec["f_hat"]
    early, late = _two_windows(t, 5.0)
    fig, axes = plt.subplots(3, 2, figsize=(10, 7), sharex="col")
    for a in range(3):
        for c, mask in enumerate((early, late)):
            ax = axes[a, c]
            ax.plot(t[mask], f[mask, follower, a], "k", lw=1.2, label="f (true)")
            ax.plot(t[mask], f_hat[mask, follower, a], "r--", lw=1, label="Ŵᵀφ (estimate)")
            if c == 1:
                lo, hi = np.percentile(f[mask, follower, a], [0.5, 99.5])
                pad = 0.5 * (hi - lo) + 1.0
                ax.set_ylim(lo - pad, hi + pad)
        axes[a, 0].set_ylabel(f"{_FORCES[a][0]} ({_FORCES[a][1]})")
    axes[0, 0].set_title(f"{title}\ntransient, t ≤ 5 s", fontsize=10)
    axes[0, 1].set_title("t > 5 s", fontsize=10)
    axes[0, 0].legend(fontsize=8)
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    return save_figure(fig, path)


def plot_tau(rec: dict, path: Path, title: str = "Fig. 6: control inputs τ_i") -> Path:
    t, tau = rec["t"], rec["tau"]
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for a, ax in enumerate(axes):
        for i in range(tau.shape[1]):
            ax.plot(t, tau[:, i, a], lw=0.8, label=f"F{i + 1}")
        ax.set_ylabel(f"τ {_FORCES[a][0]} ({_FORCES[a][1]})")
    axes[0].legend(fontsize=7, ncol=5)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t (s)")
    return save_figure(fig, path)


def plot_observer(
    rec: dict, path: Path, follower: int = 0, title: str = "Fig. 9: observed and true velocities, F1"
) -> Path:
    t, nu, nu_hat = rec["t"], rec["nu"], rec["nu_hat"]
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    for a, ax in enumerate(axes):
        ax.plot(t, nu[:, follower, a], "k", lw=1.2, label="true ν")
        ax.plot(t, nu_hat[:, follower, a], "r--", lw=1, label="observed ν̂")
        ax.set_ylabel(f"{_AXES[a][0]} ({_AXES[a][1]})")
        lo, hi = np.percentile(nu[:, follower, a], [0, 100])
        pad = 0.5 * (hi - lo) + 0.05
        ax.set_ylim(lo - pad, hi + pad)
    axes[0].legend(fontsize=8)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t (s)")
    return save_figure(fig, path)


def plot_run(rec: dict, out_dir: str | Path, feedback: str = "state", prefix: str = "") -> list[Path]:
    """All figures of one run; output feedback gives the Figs. 7-11 versions; a run with the
    channel of docs/model.md §15 adds the information-age figure (:func:`plot_comm`)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    extra = [plot_comm(rec, out / f"{prefix}comm_age.png")] if "msg_age" in rec else []
    extra += [plot_thrust(rec, out / f"{prefix}thrust.png")] if "tau_cmd" in rec else []
    return _paper_figures(rec, out, feedback, prefix) + extra


def _paper_figures(rec: dict, out: Path, feedback: str, prefix: str) -> list[Path]:
    if feedback == "output":
        return [
            plot_paths(rec, out / f"{prefix}fig7_paths.png", "Fig. 7: paths, output feedback"),
            plot_z1(rec, out / f"{prefix}fig8_z1.png", "Fig. 8: ‖z_i1‖, output feedback"),
            plot_observer(rec, out / f"{prefix}fig9_observer.png"),
            plot_nn(rec, out / f"{prefix}fig10_nn.png", title="Fig. 10: f and its NN estimate, F1, output feedback"),
            plot_tau(rec, out / f"{prefix}fig11_tau.png", "Fig. 11: control inputs, output feedback"),
        ]
    return [
        plot_paths(rec, out / f"{prefix}fig2_paths.png"),
        plot_z1(rec, out / f"{prefix}fig3_z1.png"),
        plot_nn(rec, out / f"{prefix}fig4_5_nn.png"),
        plot_tau(rec, out / f"{prefix}fig6_tau.png"),
    ]


def plot_containment_error(recs: dict[str, dict], path: Path, title: str = "Containment error max_i ‖e_i‖") -> Path:
    """``max_i ‖e_i(t)‖`` of several runs (label -> records) on a log scale."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, rec in recs.items():
        ax.semilogy(rec["t"], np.linalg.norm(rec["e"], axis=-1).max(-1) + 1e-12, lw=1, label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("max_i ‖e_i‖ (m, rad)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def plot_comm(rec: dict, path: Path, title: str = "Communication: information age and messages") -> Path:
    """The age of the held messages over time (max and mean over the links that ever wait, docs/model.md
    §15) and each node's messages sent so far; needs the channel's records."""
    t, age, count = rec["t"], rec["msg_age"], rec["msg_count"]
    links = np.any(age > 0, axis=0)  # the links that ever wait (off the graph the age stays 0)
    used = age[:, links] if links.any() else age.reshape(age.shape[0], -1)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    top.plot(t, used.max(axis=1), lw=1.2, label="max over links")
    top.plot(t, used.mean(axis=1), lw=1.0, label="mean over links")
    top.set_ylabel("age of held message (s)")
    top.legend(fontsize=8)
    top.set_title(title)
    m = age.shape[1]
    for j in range(count.shape[1]):
        name = f"F{j + 1}" if j < m else f"L{j + 1}"
        bottom.plot(t, count[:, j], lw=1.0, ls="-" if j < m else "--", label=name)
    bottom.set_xlabel("t (s)")
    bottom.set_ylabel("messages sent")
    bottom.legend(fontsize=7, ncol=4)
    return save_figure(fig, path)


def plot_thrust(rec: dict, path: Path, follower: int = 0, title: str = "Commanded and applied thrust, F1") -> Path:
    """The law's command ``tau_cmd`` against the applied ``tau`` (docs/model.md §16) per axis, symlog."""
    t, cmd, applied = rec["t"], rec["tau_cmd"], rec["tau"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for a, ax in enumerate(axes):
        ax.plot(t, cmd[:, follower, a], lw=1.0, color="0.6", label="commanded τ_cmd")
        ax.plot(t, applied[:, follower, a], lw=1.2, color="C0", label="applied τ")
        ax.set_yscale("symlog", linthresh=max(1.0, float(np.max(np.abs(applied[:, follower, a])))))
        ax.set_ylabel(f"{_FORCES[a][0]} ({_FORCES[a][1]})")
    axes[0].legend(fontsize=8)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t (s)")
    return save_figure(fig, path)


def _log_time_axis(ax, t: np.ndarray) -> None:
    """A log time axis from the first sample after ``t = 0`` to the last (none: a run of one step)."""
    positive = t[t > 0]
    if positive.size:
        ax.set_xscale("log")
        ax.set_xlim(positive[0], max(positive[-1], positive[0] * 1.01))


def _log_y(ax, *values: np.ndarray) -> None:
    """A log y axis, where ``values`` hold a positive finite value (else linear: every run diverged)."""
    if any(np.any(np.isfinite(v) & (v > 0)) for v in values):
        ax.set_yscale("log")
    else:
        ax.text(0.5, 0.5, "no positive finite value", transform=ax.transAxes, ha="center")


def _symlog(ax, magnitudes: np.ndarray, typical: np.ndarray) -> None:
    """A symlog y axis, linear up to the power of ten nearest the median of ``|typical|``, ticked at
    0 and at powers of ten beyond it (at most about eight per sign, so the labels do not collide)."""
    finite = magnitudes[np.isfinite(magnitudes)]
    typical = np.abs(typical[np.isfinite(typical)])
    lin = 10.0 ** round(np.log10(max(1.0, float(np.median(typical)) if typical.size else 1.0)))
    top = int(np.ceil(np.log10(max(lin * 10, float(finite.max()) if finite.size else lin * 10))))
    low = int(np.log10(lin)) + 1
    step = max(1, -(-(top - low + 1) // 8))
    powers = [10.0**n for n in range(low, top + 1, step)]
    ax.set_yscale("symlog", linthresh=lin)
    limits = ax.get_ylim()  # the data's: the ticks beyond them are not drawn
    ax.set_yticks([-p for p in reversed(powers)] + [0.0] + powers)
    ax.set_ylim(limits)
    ax.yaxis.set_minor_locator(NullLocator())


def plot_nn_log(
    t: np.ndarray,
    f: np.ndarray,
    f_hat: np.ndarray,
    band: np.ndarray,
    path: Path,
    title: str = "Figs. 4-5: f and its NN estimate, F1",
) -> Path:
    """True ``f`` against ``Ŵᵀφ`` of one follower per axis (``(K, 3)`` each; symlog scale, linear
    up to about the median of ``|f|``), and below the NN error band over seeds (``(3, K)``: 5 %, median,
    95 %), all on a log time axis."""
    positive = t > 0
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for a in range(3):
        ax = axes[a]
        ax.plot(t[positive], f[positive, a], "k", lw=1.2, label="f (true)")
        ax.plot(t[positive], f_hat[positive, a], "r--", lw=1, label="Ŵᵀφ (estimate)")
        _symlog(ax, np.abs(np.concatenate([f[positive, a], f_hat[positive, a]])), f[positive, a])
        ax.set_ylabel(f"{_FORCES[a][0]} ({_FORCES[a][1]})")
    axes[0].legend(fontsize=8)
    axes[0].set_title(title, fontsize=10)
    ax = axes[3]
    q05, med, q95 = (np.where(q > 0, q, np.nan)[positive] for q in band)
    ax.fill_between(t[positive], q05, q95, color="C0", alpha=0.3, lw=0, label="5-95 % over seeds")
    ax.plot(t[positive], med, color="C0", lw=1.2, label="median")
    _log_y(ax, band)
    ax.set_ylabel("max_i ‖Ŵᵀφ − f_i‖")
    ax.legend(fontsize=8)
    _log_time_axis(ax, t)
    ax.set_xlabel("t (s, log scale)")
    return save_figure(fig, path)


def plot_nn_error_bands(
    t: np.ndarray,
    bands: dict[str, np.ndarray],
    ratio_of_medians: np.ndarray,
    paired_ratio: np.ndarray,
    path: Path,
    ratio_label: str = "NDSC/PNDSC",
    title: str = "Figs. 4-5: NN error over seeds, PNDSC vs NDSC",
) -> Path:
    """Top: the NN error of each law (label -> ``(3, K)`` band over seeds) on log-log axes, median
    and 5-95 % band. Bottom: the running ratio, median over median (solid) and the per-seed
    (paired) ratio's median and 5-95 % band (dashed), log scale, with the line ratio = 1."""
    positive = t > 0
    tp = t[positive]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True, height_ratios=(3, 2))
    for c, (label, band) in enumerate(bands.items()):
        q05, med, q95 = (np.where(q > 0, q, np.nan)[positive] for q in band)
        top.fill_between(tp, q05, q95, color=f"C{c}", alpha=0.25, lw=0)
        top.plot(tp, med, color=f"C{c}", lw=1.3, label=f"{label}: median, 5-95 % band")
    _log_y(top, *bands.values())
    top.set_ylabel("max_i ‖Ŵᵀφ − f_i‖ (N, N·m)")
    top.legend(fontsize=8)
    top.set_title(title, fontsize=10)
    q05, med, q95 = (np.where(q > 0, q, np.nan)[positive] for q in paired_ratio)
    bottom.fill_between(tp, q05, q95, color="0.6", alpha=0.35, lw=0, label="per-seed ratio, 5-95 %")
    bottom.plot(tp, med, color="0.3", lw=1, ls="--", label="per-seed ratio, median")
    ratio = np.where(ratio_of_medians > 0, ratio_of_medians, np.nan)[positive]
    bottom.plot(tp, ratio, color="k", lw=1.3, label="median / median")
    bottom.axhline(1.0, color="C3", lw=0.8, ls=":")
    _log_y(bottom, ratio_of_medians, paired_ratio)
    bottom.set_ylabel(f"ratio {ratio_label}")
    bottom.legend(fontsize=8)
    _log_time_axis(bottom, t)
    bottom.set_xlabel("t (s, log scale)")
    return save_figure(fig, path)
