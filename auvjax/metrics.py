"""Per-run metrics as running reductions inside the scan (docs/model.md §11).

``init_metrics`` gives the running state, ``update_metrics`` folds in the sample of step
``k`` (values at ``t_k``), ``finalize_metrics`` turns it into the reported metrics. A run
that diverged keeps ``diverged`` and ``diverged_at`` and reports NaN for the rest. Shapes
are per run with optional trailing batch axes (:mod:`auvjax.layout`).
"""

from __future__ import annotations

import itertools
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import Array, lax

from .layout import on_cpu, reduce_leading

#: Divergence thresholds (docs/model.md §11).
NU_LIMIT = 1e3
E_LIMIT = 1e6

#: Names of the metrics every law reports; output feedback adds :data:`OBSERVER_METRICS`.
STATE_METRICS = (
    "e_tail_max",
    "exy_tail_max",
    "z1_tail_max",
    "e_peak",
    "settle_time",
    "hull_dist_tail_max",
    "inside_hull_frac",
    "nn_err_transient_max",
    "nn_err_tail_rms",
    "w_dot_l2",
    "tau_peak",
    "tau_energy",
    "diverged",
    "diverged_at",
)
OBSERVER_METRICS = ("obs_err_tail_max", "eta_obs_err_tail_max")
#: The metrics of an estimate ``f_hat`` of ``f`` and of a weight step (a law's ``NN_OUTPUTS``).
NN_METRICS = {"f_hat": ("nn_err_transient_max", "nn_err_tail_rms"), "w_step_sq": ("w_dot_l2",)}


def metric_names(observes: bool, nn_outputs: tuple[str, ...] = tuple(NN_METRICS)) -> tuple[str, ...]:
    """The metrics of a law that ``observes`` (output feedback) and reports ``nn_outputs``
    (:func:`auvjax.laws.base.nn_outputs`): the metrics of an output it lacks are absent."""
    absent = {name for output, names in NN_METRICS.items() if output not in nn_outputs for name in names}
    return tuple(n for n in STATE_METRICS if n not in absent) + (OBSERVER_METRICS if observes else ())


class Windows(NamedTuple):
    """Static sample windows, in steps: tail ``k >= tail_start``, transient ``k <= transient_end``."""

    tail_start: int
    transient_end: int
    n_steps: int
    dt: float
    settle_eps: float


class Sample(NamedTuple):
    """What one step contributes, all at ``t_k``."""

    t: Array
    e: Array
    z1: Array
    eta: Array
    nu: Array
    f: Array
    f_hat: Array | None
    tau: Array
    leader_pos: Array
    w_step_sq: Array | None
    nu_obs_err: Array | None
    eta_obs_err: Array | None


class MetricsState(NamedTuple):
    e_tail_max: Array
    exy_tail_max: Array
    z1_tail_max: Array
    e_peak: Array
    settle_time: Array
    hull_dist_tail_max: Array
    inside_count: Array
    nn_err_transient_max: Array | None
    nn_err_tail_sq: Array | None
    w_dot_sq: Array | None
    tau_peak: Array
    tau_energy: Array
    diverged: Array
    diverged_at: Array
    obs_err_tail_max: Array | None
    eta_obs_err_tail_max: Array | None


def component_sq(x: Array) -> Array:
    """Squared Euclidean norm over the component axis 1: ``(M, C, *b) -> (M, *b)``, summed in order."""
    sq = x[:, 0] * x[:, 0]
    for c in range(1, x.shape[1]):
        sq = sq + x[:, c] * x[:, c]
    return sq


def component_norm(x: Array) -> Array:
    """Euclidean norm over the component axis 1: ``(M, C, *b) -> (M, *b)``."""
    return jnp.sqrt(component_sq(x))


_norm = component_norm


def _fleet_max_norm(x: Array) -> Array:
    """``max_i ||x_i||``: ``(M, C, *b) -> (*b)``."""
    return reduce_leading(_norm(x), 1, "max")


def _all_finite(x: Array) -> Array:
    return reduce_leading(jnp.isfinite(x), 2, "all")


def hull_distance(points: Array, vertices: Array) -> Array:
    """Exact Euclidean distance of ``points`` ``(M, 2)`` to ``Co{vertices}``, ``vertices`` ``(L, 2)``.

    A point is inside when it lies in a triangle of three vertices (0 there); outside, its
    distance to the hull is the least distance to a segment between two vertices (docs/model.md §11).
    Trailing batch axes are allowed on both (:mod:`auvjax.layout`); the result is ``(M, *b)``.
    """
    n = vertices.shape[0]
    px, py = points[:, 0], points[:, 1]
    vx, vy = vertices[:, 0], vertices[:, 1]
    if n == 1:
        return jnp.sqrt((px - vx[0]) ** 2 + (py - vy[0]) ** 2)
    best = None
    for i, j in itertools.combinations(range(n), 2):
        abx, aby = vx[j] - vx[i], vy[j] - vy[i]
        dx, dy = px - vx[i], py - vy[i]
        t = jnp.clip((dx * abx + dy * aby) / jnp.maximum(abx * abx + aby * aby, 1e-30), 0.0, 1.0)
        sq = (dx - t * abx) ** 2 + (dy - t * aby) ** 2
        best = sq if best is None else jnp.minimum(best, sq)
    dist = jnp.sqrt(best)  # sqrt is monotone: the least distance is the root of the least square
    if n >= 3:

        def cross(a: int, b: int) -> Array:
            return (vx[b] - vx[a]) * (py - vy[a]) - (vy[b] - vy[a]) * (px - vx[a])

        inside = None
        for i, j, k in itertools.combinations(range(n), 3):
            c1, c2, c3 = cross(i, j), cross(j, k), cross(k, i)
            # A zero-area triangle (collinear leaders) contains nothing: every point on its
            # line would pass the sign test; the segment distances cover such hulls.
            area = (vx[j] - vx[i]) * (vy[k] - vy[i]) - (vy[j] - vy[i]) * (vx[k] - vx[i])
            tri = (area != 0) & (((c1 >= 0) & (c2 >= 0) & (c3 >= 0)) | ((c1 <= 0) & (c2 <= 0) & (c3 <= 0)))
            inside = tri if inside is None else inside | tri
        dist = jnp.where(inside, 0.0, dist)
    return dist


def init_metrics(
    n_followers: int, dtype, observer: bool, batch_shape: tuple = (), nn_outputs: tuple[str, ...] = tuple(NN_METRICS)
) -> MetricsState:
    """The running metrics at ``t = 0`` (``None`` for those of an NN output the law lacks)."""
    b = tuple(batch_shape)
    z = jnp.zeros(b, dtype)
    nn = z if "f_hat" in nn_outputs else None
    return MetricsState(
        e_tail_max=z,
        exy_tail_max=z,
        z1_tail_max=z,
        e_peak=z,
        settle_time=z,
        hull_dist_tail_max=jnp.zeros((n_followers,) + b, dtype),
        inside_count=jnp.zeros(b, jnp.int32),
        nn_err_transient_max=nn,
        nn_err_tail_sq=nn,
        w_dot_sq=z if "w_step_sq" in nn_outputs else None,
        tau_peak=jnp.zeros((3,) + b, dtype),
        tau_energy=z,
        diverged=jnp.zeros(b, bool),
        diverged_at=jnp.full(b, jnp.nan, dtype),
        obs_err_tail_max=z if observer else None,
        eta_obs_err_tail_max=z if observer else None,
    )


def _gated(active: Array, always: bool, never: bool, update, old):
    """``update(old)`` where the window is ``active``, else ``old``.

    The windows are static, so a window that covers every step (or none) costs no test; in
    between, on CPU, ``lax.cond`` on the shared step index skips the window's work outside it
    (elsewhere a select).
    """
    if always:
        return update(old)
    if never:
        return old
    if not on_cpu():
        return jax.tree.map(lambda new, o: jnp.where(active, new, o), update(old), old)
    return lax.cond(active, update, lambda o: o, old)


def update_metrics(ms: MetricsState, s: Sample, k: Array, w: Windows) -> MetricsState:
    """Fold the sample of step ``k`` into the running metrics.

    Skipped once every run at hand has diverged: their metrics are reported as NaN and
    ``diverged_at`` is already set. (On batch-minor arrays this ``lax.cond`` also makes XLA
    store the sample once, instead of recomputing it inside every metric's reduction.)
    """
    if not on_cpu():
        return _update(ms, s, k, w)
    live = jnp.any(~ms.diverged)
    return lax.cond(live, partial(_update, w=w), lambda ms, s, k: ms, ms, s, k)


def sample_diverged(s: Sample, e_norm: Array | None = None) -> Array:
    """docs/model.md §11 divergence of the sample at ``t_k``: a non-finite state, control or NN output,
    ``max_i ||nu_i|| > 1e3`` or ``max_i ||e_i|| > 1e6`` (``e_norm``: that max, if already at hand)."""
    e_norm = _fleet_max_norm(s.e) if e_norm is None else e_norm
    return (
        ~_all_finite(s.eta)
        | ~_all_finite(s.nu)
        | ~_all_finite(s.tau)
        | (~_all_finite(s.f_hat) if s.f_hat is not None else False)
        | (_fleet_max_norm(s.nu) > NU_LIMIT)
        | (e_norm > E_LIMIT)
    )


def _update(ms: MetricsState, s: Sample, k: Array, w: Windows) -> MetricsState:
    e_norm = _fleet_max_norm(s.e)
    nn_err = _norm(s.f_hat - s.f) if s.f_hat is not None else None
    bad = sample_diverged(s, e_norm)
    first = bad & ~ms.diverged

    def tail_update(old: tuple) -> tuple:
        e_tail, exy_tail, z1_tail, hull_tail, inside, nn_sq, obs, eta_obs = old
        hull = hull_distance(s.eta[:, :2], s.leader_pos[:, :2])
        if s.nu_obs_err is not None:
            obs = jnp.maximum(obs, _fleet_max_norm(s.nu_obs_err))
            eta_obs = jnp.maximum(eta_obs, _fleet_max_norm(s.eta_obs_err))
        return (
            jnp.maximum(e_tail, e_norm),
            jnp.maximum(exy_tail, _fleet_max_norm(s.e[:, :2])),
            jnp.maximum(z1_tail, _fleet_max_norm(s.z1)),
            jnp.maximum(hull_tail, hull),
            inside + reduce_leading(hull == 0.0, 1, "all").astype(jnp.int32),
            nn_sq + reduce_leading(nn_err * nn_err, 1) if nn_err is not None else None,
            obs,
            eta_obs,
        )

    tail_old = (
        ms.e_tail_max,
        ms.exy_tail_max,
        ms.z1_tail_max,
        ms.hull_dist_tail_max,
        ms.inside_count,
        ms.nn_err_tail_sq,
        ms.obs_err_tail_max,
        ms.eta_obs_err_tail_max,
    )
    tail = _gated(k >= w.tail_start, w.tail_start <= 0, w.tail_start >= w.n_steps, tail_update, tail_old)
    nn_transient = None
    if nn_err is not None:
        nn_transient = _gated(
            k <= w.transient_end,
            w.transient_end >= w.n_steps - 1,
            w.transient_end < 0,
            lambda old: jnp.maximum(old, reduce_leading(nn_err, 1, "max")),
            ms.nn_err_transient_max,
        )
    e_tail, exy_tail, z1_tail, hull_tail, inside, nn_sq, obs, eta_obs = tail
    return MetricsState(
        e_tail_max=e_tail,
        exy_tail_max=exy_tail,
        z1_tail_max=z1_tail,
        e_peak=jnp.maximum(ms.e_peak, e_norm),
        settle_time=jnp.where(e_norm > w.settle_eps, s.t, ms.settle_time),
        hull_dist_tail_max=hull_tail,
        inside_count=inside,
        nn_err_transient_max=nn_transient,
        nn_err_tail_sq=nn_sq,
        w_dot_sq=ms.w_dot_sq + jnp.where(k > 0, s.w_step_sq, 0.0) if s.w_step_sq is not None else None,
        tau_peak=jnp.maximum(ms.tau_peak, reduce_leading(jnp.abs(s.tau), 1, "max")),
        tau_energy=ms.tau_energy + w.dt * reduce_leading(s.tau * s.tau, 2),
        diverged=ms.diverged | bad,
        diverged_at=jnp.where(first, s.t, ms.diverged_at),
        obs_err_tail_max=obs,
        eta_obs_err_tail_max=eta_obs,
    )


def finalize_metrics(ms: MetricsState, w: Windows, n_followers: int) -> dict[str, Array]:
    """The reported metrics of docs/model.md §11 (NaN where the run diverged)."""
    n_tail = w.n_steps - w.tail_start
    out = {
        "e_tail_max": ms.e_tail_max,
        "exy_tail_max": ms.exy_tail_max,
        "z1_tail_max": ms.z1_tail_max,
        "e_peak": ms.e_peak,
        "settle_time": ms.settle_time,
        "hull_dist_tail_max": jnp.max(ms.hull_dist_tail_max, axis=0),
        "hull_dist_tail_max_per_follower": ms.hull_dist_tail_max,
        "inside_hull_frac": ms.inside_count.astype(ms.e_peak.dtype) / max(n_tail, 1),
        "nn_err_transient_max": ms.nn_err_transient_max,
        "nn_err_tail_rms": None
        if ms.nn_err_tail_sq is None
        else jnp.sqrt(ms.nn_err_tail_sq / max(n_tail * n_followers, 1)),
        "w_dot_l2": None if ms.w_dot_sq is None else jnp.sqrt(ms.w_dot_sq / w.dt),
        "tau_peak": ms.tau_peak,
        "tau_energy": ms.tau_energy,
    }
    out = {k: v for k, v in out.items() if v is not None}  # the metrics of an NN output the law lacks
    if ms.obs_err_tail_max is not None:
        out["obs_err_tail_max"] = ms.obs_err_tail_max
        out["eta_obs_err_tail_max"] = ms.eta_obs_err_tail_max
    out = {k: jnp.where(ms.diverged, jnp.nan, v) for k, v in out.items()}
    out["diverged"] = ms.diverged
    out["diverged_at"] = ms.diverged_at
    return out
