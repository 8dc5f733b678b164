"""Spread a batch over the visible JAX devices along its batch axis (``jax.sharding``).

On CPU, XLA runs a vmapped scan on one thread; exposing several host devices
(``XLA_FLAGS=--xla_force_host_platform_device_count=N``, see :func:`use_host_devices`) and
sharding the batch axis lets every core work. Leaves without a batch axis are replicated.
:func:`use_host_devices` refuses a device count beyond ``MAX_DEVICES_PER_CORE`` per usable core.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

#: :func:`use_host_devices` refuses more than this many host devices per usable CPU core.
MAX_DEVICES_PER_CORE = 4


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
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if "xla_force_host_platform_device_count" not in f]
    os.environ["XLA_FLAGS"] = " ".join(flags + [f"--xla_force_host_platform_device_count={int(n)}"])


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
