"""An animation of one run from its saved records (``auvjax simulate --animate FILE``).

Each frame shows the leaders and their convex hull, the followers with their containment
targets ``eta_i - e_i = (H phi)_i`` and every link of the graph (receiver <- sender), drawn
while the message the receiver holds is fresh and fading with its age (docs/model.md §15's
``msg_age`` records; without a channel every link is fresh). GIF through Pillow (which
matplotlib brings), MP4 through ffmpeg when it is installed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ._io import atomic_file
from .reporting import pyplot

#: Suffixes --animate writes, and what each needs.
FORMATS = {".gif": "pillow", ".mp4": "ffmpeg"}
#: Most frames an animation holds (the records are subsampled to it).
MAX_FRAMES = 200


def writer_problem(path: str | Path) -> str | None:
    """Why ``path`` cannot be written (a one-line fix), or ``None``."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        return f"--animate {path!r}: the file must end in .gif or .mp4 (got {suffix or 'no suffix'!r})"
    from matplotlib import animation

    if not animation.writers.is_available(FORMATS[suffix]):
        if suffix == ".mp4":
            return f"--animate {path!r}: MP4 needs ffmpeg on the PATH; install ffmpeg or write a .gif"
        return f"--animate {path!r}: GIF needs Pillow: pip install pillow"
    return None


def animate_run(rec: dict, adjacency: np.ndarray, path: str | Path, fps: int = 20, fade_s: float = 1.0) -> Path:
    """Write the animation of one run's records (``t``, ``eta``, ``e``, ``leaders``, optionally
    ``msg_age``); ``fade_s``: the age at which a link has faded out."""
    from matplotlib import animation
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Polygon

    from .plotting import _hull

    plt = pyplot()
    t, eta, e, lead = rec["t"], rec["eta"], rec["e"], rec["leaders"]
    m = eta.shape[1]
    age = rec.get("msg_age")
    frames = np.unique(np.linspace(0, len(t) - 1, min(MAX_FRAMES, len(t))).astype(int))
    a = np.asarray(adjacency, float)
    links = [(i, j) for i in range(m) for j in range(a.shape[1]) if a[i, j] > 0]

    fig, ax = plt.subplots(figsize=(7, 5))
    everything = np.concatenate([eta[:, :, :2].reshape(-1, 2), lead[:, :, :2].reshape(-1, 2)])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    pad = 0.05 * (hi - lo).max() + 1.0
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    hull = Polygon(np.zeros((3, 2)), closed=True, fill=True, fc="0.92", ec="0.5", lw=0.8)
    ax.add_patch(hull)
    wires = LineCollection([], lw=1.0)
    ax.add_collection(wires)
    (leaders,) = ax.plot([], [], "ks", ms=6, label="leaders")
    (followers,) = ax.plot([], [], "o", color="C0", ms=6, label="followers")
    (targets,) = ax.plot([], [], "x", color="C3", ms=6, label="targets (H φ)")
    ax.legend(fontsize=8, loc="upper left")
    title = ax.set_title("")

    def position(k: int, j: int) -> np.ndarray:
        return eta[k, j, :2] if j < m else lead[k, j - m, :2]

    def draw(k: int):
        hull.set_xy(_hull(lead[k, :, :2]))
        leaders.set_data(lead[k, :, 0], lead[k, :, 1])
        followers.set_data(eta[k, :, 0], eta[k, :, 1])
        goal = eta[k, :, :2] - e[k, :, :2]
        targets.set_data(goal[:, 0], goal[:, 1])
        segments, colours = [], []
        for i, j in links:
            fresh = 1.0 if age is None else max(0.0, 1.0 - float(age[k, i, j]) / fade_s)
            if fresh > 0:
                segments.append([position(k, j), position(k, i)])
                colours.append((0.2, 0.4, 0.8, 0.15 + 0.85 * fresh))
        wires.set_segments(segments)
        wires.set_color(colours)
        title.set_text(f"t = {t[k]:.2f} s")
        return hull, wires, leaders, followers, targets, title

    movie = animation.FuncAnimation(fig, draw, frames=frames, blit=False)
    path = Path(path)
    writer = animation.PillowWriter(fps=fps) if path.suffix.lower() == ".gif" else animation.FFMpegWriter(fps=fps)
    try:
        with atomic_file(path) as tmp:  # a full disk leaves no part of a GIF or MP4 behind
            movie.save(str(tmp), writer=writer)
    finally:
        plt.close(fig)
    return path
