"""What the report writers share: number text, the headless matplotlib, saving a figure.

Contract::

    fmt(value, spec=".3g", *, none=None, nan=None, inf=None) -> str
    pyplot() -> module                    # matplotlib.pyplot on the headless Agg backend
    save_figure(fig, path, *, dpi=110, crop=False) -> Path   # atomic (auvjax._io): all or nothing

Used by the sweep report (:mod:`auvjax.sweep.report`), the study report
(:mod:`auvjax.study.report`), the tuning report (:mod:`auvjax.tune.report`) and the paper's
figures (:mod:`auvjax.figures`, :mod:`auvjax.plotting`). Matplotlib is imported on the first
:func:`pyplot` call, not with this module.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

from ._io import write_bytes_atomic

#: Resolution of every PNG the reports write.
DPI = 110


def fmt(
    value: Any,
    spec: str = ".3g",
    *,
    none: str | None = None,
    nan: str | None = None,
    inf: tuple[str, str] | None = None,
) -> str:
    """``value`` as text in the format ``spec`` (``format(float(value), spec)``).

    ``none``: the text of ``None`` (default ``"None"``); ``nan``: the text of NaN (default
    Python's, ``"nan"``); ``inf``: the texts of ``+inf`` and ``-inf`` (default Python's,
    ``"inf"``, ``"-inf"``). A value that is not a number is ``str(value)``.
    """
    if value is None and none is not None:
        return none
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(v) and nan is not None:
        return nan
    if math.isinf(v) and inf is not None:
        return inf[0] if v > 0 else inf[1]
    return format(v, spec)


def pyplot():
    """``matplotlib.pyplot`` with the headless Agg backend selected (reports never open a window)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, *, dpi: int = DPI, crop: bool = False) -> Path:
    """Write ``fig`` as a PNG at ``path`` and close it; returns ``path``.

    By default the subplots are laid out again first (``tight_layout``); ``crop=True`` keeps the
    figure's own layout (e.g. ``layout="constrained"``) and crops the image to what is drawn.
    """
    plt = pyplot()
    buffer = io.BytesIO()  # whole in memory, then atomic: a full disk leaves no part of a PNG
    kind = Path(path).suffix.lstrip(".").lower() or "png"
    try:
        if crop:
            fig.savefig(buffer, dpi=dpi, bbox_inches="tight", format=kind)
        else:
            fig.tight_layout()
            fig.savefig(buffer, dpi=dpi, format=kind)
    finally:
        plt.close(fig)
    write_bytes_atomic(path, buffer.getbuffer())
    return Path(path)
