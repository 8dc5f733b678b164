"""Sizes: the byte counts of a run's buffers and records, the machine's memory, and how
both are written in messages (host-side, before anything is traced).

Contract::

    format_bytes(n) -> "512 B", "1.5 GiB"           # every size in a message
    format_duration(seconds) -> "42 s", "7.5 min"   # every rough time in a message
    machine_memory(platform="cpu") -> int | None    # an accelerator's own, else the host's RAM
    memory_limit() -> int                           # one run's default budget: half the host's RAM
    td_buffer_bytes(M, n_hidden, td_steps, itemsize) -> int
    records_bytes(M, L, n_saved, itemsize, arrays) -> int

A leaf module: it imports nothing of the package.
"""

from __future__ import annotations

import os

#: Arrays of one sample of a run's records (:func:`auvjax.simulate`), each ``(M, 3)``;
#: output feedback adds ``eta_hat``.
RECORD_ARRAYS = ("eta", "nu", "e", "z1", "f", "f_hat", "tau", "nu_hat")


def format_bytes(n: float) -> str:
    """``123 B``, ``4.5 MiB``, ``1.5 GiB``, ``2 TiB``: a byte count for messages."""
    if n < 1024:
        return f"{int(n)} B"
    for unit in ("KiB", "MiB", "GiB", "TiB"):
        n /= 1024
        if n < 1024 or unit == "TiB":
            return f"{n:.3g} {unit}"
    raise AssertionError  # pragma: no cover - the loop returns


def format_duration(seconds: float) -> str:
    """``42 s``, ``7.5 min``, ``9.3 h``, ``386 days``, ``1.2e+04 years``: a duration for messages."""
    for unit, scale, limit in (
        ("s", 1, 90),
        ("min", 60, 90 * 60),
        ("h", 3600, 48 * 3600),
        ("days", 86400, 730 * 86400),
    ):
        if seconds < limit:
            value = seconds / scale
            return f"{value:.0f} {unit}" if unit == "s" or value >= 100 else f"{value:.2g} {unit}"
    return f"{seconds / (365.25 * 86400):.3g} years"


def machine_memory(platform: str = "cpu") -> int | None:
    """Memory a computation can use: an accelerator's own (when JAX reports it), else the
    host's physical memory; ``None`` when neither is known."""
    if platform != "cpu":
        import jax

        try:
            stats = jax.local_devices()[0].memory_stats() or {}
        except Exception:  # noqa: BLE001 - a backend without memory statistics: use the host's figure
            stats = {}
        if stats.get("bytes_limit"):
            return int(stats["bytes_limit"])
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def memory_limit() -> int:
    """Default memory budget of one run: half the machine's physical memory (8 GiB if unknown)."""
    host = machine_memory()
    return 8 * 2**30 if host is None else host // 2


def td_buffer_bytes(n_followers: int, n_hidden: int, td_steps: int, itemsize: int = 4) -> int:
    """Bytes of the weight ring buffer: ``td_steps x M x (n_hidden + 1) x 3`` floats (auvjax.laws)."""
    return int(td_steps) * int(n_followers) * (int(n_hidden) + 1) * 3 * int(itemsize)


def records_bytes(n_followers: int, n_leaders: int, n_saved: int, itemsize: int, arrays: int) -> int:
    """Bytes of ``n_saved`` samples of records: per sample ``t``, ``arrays`` arrays of ``M x 3``
    and the leaders (``L x 3``)."""
    per_sample = 1 + int(arrays) * int(n_followers) * 3 + int(n_leaders) * 3
    return int(n_saved) * per_sample * int(itemsize)
