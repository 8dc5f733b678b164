"""Spread a batch over the visible JAX devices along its batch axis (``jax.sharding``).

On CPU, XLA runs a vmapped scan on one thread; exposing several host devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=N``, see :func:`use_host_devices`) and
sharding the batch axis lets every core work. Leaves without a batch axis are replicated.
:func:`use_host_devices` refuses a device count beyond ``MAX_DEVICES_PER_CORE`` per usable core.

Every core from Python. The ``auvjax`` commands use one host device per usable core by
default (``--devices 1`` opts out). A Python program gets the same by asking for the devices
before its first JAX computation; ``simulate_batch`` and ``run_batch`` then split every batch
over them, with results bit for bit the same as on one device (one exception: the delayed
channel of docs/model.md §15 with a graph per run at large fleets, 40 followers for instance, differs
in the last bits, as it does between batch sizes: CHANGELOG.md)::

    from auvjax.sharding import usable_cores, use_host_devices

    use_host_devices(usable_cores())  # before JAX starts (the first array or computation)
    import auvjax

A batch of more than one run that runs on one CPU device while the process may use several
cores gets one ``OneCoreWarning`` per process (:func:`warn_if_one_core`), unless the device
count was chosen (a call of :func:`use_host_devices`, or a count already in ``XLA_FLAGS``).
"""

from __future__ import annotations

import os
import re
import warnings

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

#: :func:`use_host_devices` refuses more than this many host devices per usable CPU core.
MAX_DEVICES_PER_CORE = 4

_FLAG = "xla_force_host_platform_device_count"
_state = {"chosen": False, "warned": False}


class OneCoreWarning(UserWarning):
    """A batch ran on one CPU device of a process that may use several cores (:func:`warn_if_one_core`)."""


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # macOS, Windows
        return max(1, os.cpu_count() or 1)


def use_host_devices(n: int) -> None:
    """Ask XLA for ``n`` CPU devices; must run before JAX initialises its backends.

    Every device runs its share of a batch on its own thread, so more devices than usable
    cores (:func:`usable_cores`) gives no speed; one per core is the fastest. ``n`` is refused
    with a ``ValueError`` that names the range to pass when it is below 1 or above
    ``MAX_DEVICES_PER_CORE`` per usable core (XLA would try to create them all, and crashes
    for very large ``n``); up to that, oversubscription is allowed (e.g. to exercise sharding
    on a small machine). ``XLA_FLAGS`` is left as it was when ``n`` is refused.
    """
    cores = usable_cores()
    limit = MAX_DEVICES_PER_CORE * cores
    if not 1 <= int(n) <= limit:
        raise ValueError(
            f"{n} host devices requested: use 1 to {limit} ({MAX_DEVICES_PER_CORE} per usable CPU core, "
            f"{cores} here); {cores} (one per core) is the fastest"
        )
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if _FLAG not in f]
    os.environ["XLA_FLAGS"] = " ".join(flags + [f"--{_FLAG}={int(n)}"])
    _state["chosen"] = True


def flagged_host_devices() -> int | None:
    """The host device count that ``XLA_FLAGS`` sets, if it sets one."""
    match = re.search(_FLAG + r"=(\d+)", os.environ.get("XLA_FLAGS", ""))
    return int(match.group(1)) if match else None


def jax_started() -> bool:
    """Whether JAX has initialised its backends (after which the host device count is fixed)."""
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # a JAX without this helper: assume started, change nothing
        return True


def start_host_devices(n: int | None = None) -> int | None:
    """The command line's device choice, before JAX starts: ``n`` host devices, or by default one
    per usable core unless ``XLA_FLAGS`` already sets a count. Returns the count asked for
    (``None`` when left as it was: a count in ``XLA_FLAGS``, or JAX already started).
    ``n`` out of range raises :func:`use_host_devices`'s ``ValueError``."""
    if n is not None:
        use_host_devices(n)
        return int(n)
    if flagged_host_devices() is not None or jax_started():
        return None
    use_host_devices(usable_cores())
    return usable_cores()


def warn_if_one_core(batch: int) -> None:
    """Warn once per process (:class:`OneCoreWarning`) that a batch of ``batch`` > 1 runs uses one
    of several cores: one local CPU device, more than one usable core, and no device count
    chosen (no :func:`use_host_devices` call, no count in ``XLA_FLAGS``). Call it where a batch
    is about to run; it costs a few attribute reads once the warning is given or ruled out."""
    if _state["warned"] or _state["chosen"] or batch < 2:
        return
    cores = usable_cores()
    if cores < 2 or flagged_host_devices() is not None:
        return
    devices = jax.local_devices()
    if len(devices) != 1 or devices[0].platform != "cpu" or jax.process_count() > 1:
        return
    _state["warned"] = True
    warnings.warn(
        f"this batch of {batch} runs uses 1 of the {cores} usable CPU cores: call "
        f"auvjax.sharding.use_host_devices({cores}) before JAX starts to split batches over every core "
        "(the same results, bit for bit in all but one large-fleet case: auvjax.sharding); "
        "use_host_devices(1) silences this warning",
        OneCoreWarning,
        stacklevel=3,
    )


def shard_batch(tree, in_axes, keys, devices=None):
    """``device_put`` the batched leaves (``in_axes`` 0) and ``keys`` split over ``devices``.

    Returns ``(tree, keys)`` unchanged when there is one device or the batch size does not
    divide evenly.
    """
    devices = list(devices or jax.local_devices())  # this process's devices (several under jax.distributed)
    batch = keys.shape[0]
    if len(devices) < 2 or batch % len(devices):
        return tree, keys
    mesh = Mesh(np.array(devices), ("batch",))
    split = NamedSharding(mesh, PartitionSpec("batch"))
    whole = NamedSharding(mesh, PartitionSpec())
    tree = jax.tree.map(
        lambda leaf, ax: jax.device_put(leaf, split if ax == 0 else whole),
        tree,
        in_axes,
        is_leaf=lambda x: x is None,
    )
    return tree, jax.device_put(keys, split)
