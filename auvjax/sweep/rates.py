"""Run-steps per second measured on this machine, for ``auvjax sweep --dry-run`` estimates.

Every sweep that simulates for at least :data:`MIN_SECONDS` (compiles excluded) records its
rate per device in ``rates.json`` of the user cache folder (``$XDG_CACHE_HOME/auvjax``, by
default ``~/.cache/auvjax``, next to the compile cache), one entry per host, platform,
dtype and feedback: the last sweep's. A dry run reads it back (:func:`measured_rate`);
without one, it falls back to the nominal rate (:data:`auvjax.sweep.plan.NOMINAL_RATE`).
``AUVJAX_RATES=off`` neither records nor reads; ``AUVJAX_RATES=PATH`` uses another file.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform as _platform
from pathlib import Path
from typing import Any

#: A sweep shorter than this (simulation seconds, compiles excluded) records nothing: too noisy.
MIN_SECONDS = 1.0


def rates_path() -> Path | None:
    """The rates file, or ``None`` when ``AUVJAX_RATES=off``."""
    env = os.environ.get("AUVJAX_RATES", "")
    if env.lower() == "off":
        return None
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "auvjax" / "rates.json"


def _key(platform: str, x64: bool, feedback: str) -> str:
    return f"{_platform.node()}/{platform}/{'float64' if x64 else 'float32'}/{feedback}"


def feedback_of(sweep) -> str:
    """``"state"``, ``"output"`` or ``"output+state"``: the feedbacks of the sweep's controllers."""
    return "+".join(sorted({c.feedback for c in sweep.controllers}))


def _read(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def record_rate(sweep, platform: str, n_devices: int, run_steps: int, run_s: float) -> None:
    """Record the rate of a sweep that just ran (``run_s``: its simulation seconds). Never raises."""
    path = rates_path()
    if path is None or run_s < MIN_SECONDS or run_steps <= 0 or n_devices < 1:
        return
    try:
        rates = _read(path)
        rates[_key(platform, sweep.x64, feedback_of(sweep))] = {
            "run_steps_per_s_per_device": run_steps / run_s / n_devices,
            "devices": n_devices,
            "platform": platform,
            "dtype": "float64" if sweep.x64 else "float32",
            "feedback": feedback_of(sweep),
            "sweep": sweep.name,
            "date": _dt.date.today().isoformat(),
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}")
        tmp.write_text(json.dumps(rates, indent=1, sort_keys=True))
        os.replace(tmp, path)
    except OSError:  # a read-only or full cache folder costs the estimate, never the sweep
        pass


def measured_rate(sweep, platform: str) -> dict[str, Any] | None:
    """The last recorded rate on this host for the sweep's platform, dtype and feedback; else the
    same platform and dtype with another feedback (its ``feedback`` says which); else ``None``."""
    path = rates_path()
    if path is None:
        return None
    rates = _read(path)
    exact = rates.get(_key(platform, sweep.x64, feedback_of(sweep)))
    if isinstance(exact, dict) and exact.get("run_steps_per_s_per_device"):
        return exact
    prefix = _key(platform, sweep.x64, "")
    near = [v for k, v in rates.items() if k.startswith(prefix) and isinstance(v, dict)]
    near = [v for v in near if v.get("run_steps_per_s_per_device")]
    return max(near, key=lambda v: v.get("date", "")) if near else None
