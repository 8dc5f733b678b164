"""The batch objective: mean cost over runs (seeds x topologies), its value and gradient.

::

    batch_cost(theta, params, keys, adjacency, multipliers, coef, *, cfg, spec, chunk) -> (J, aux)
    value_and_grad(...)  # jitted jax.value_and_grad of batch_cost, has_aux

``theta`` is the unconstrained gains (:mod:`auvjax.tune.gains`), ``params`` one run's
:class:`~auvjax.params.Params`, ``keys`` ``(B, 2)`` disturbance keys and ``adjacency``
``(B, N, N)`` the topology of each run, ``multipliers`` a dict ``gain -> (B,)`` of factors
applied to the tuned gains of each run (robust tuning: the same gains must also work
with, say, ``Gamma`` x 1.5; ``{}`` for none); the runs are one call of the batch-minor
engine, :func:`~auvjax.tune.diffrollout.batch_sums`. ``coef`` ``(3,)`` are the cost coefficients
(traced, so changing weights or scales does not recompile). ``J`` is the mean of the
per-run cost over the runs that did not diverge (or, with ``objective`` set, the CVaR or
the worst case over each seed's perturbation set: :func:`~auvjax.tune.cost.reduce_costs`); ``aux`` holds the per-run parts, costs,
divergence flags and engine metrics, and ``n_diverged``.

A ``dt`` perturbation (static ``dt``, a :class:`DtSplit`) cannot be a traced multiplier: the
step is baked into the compiled loop. The batch is then split by step factor, each
sub-batch one call of the engine with its own run config (same horizon in seconds), all
inside the one traced function, and the per-run costs, put back in the batch's order, are
reduced together: the value and the gradient (reverse or forward) are those of one batch.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
from jax import Array

from .. import executables
from ..core import RunConfig
from ..engine import _compiler_options as compiler_options
from ..engine import _PerPlatform
from ..layout import on_cpu
from ..params import Params, get_field, replace_fields
from .cost import CostSpec, reduce_costs, run_cost
from .diffrollout import batch_sums
from .gains import apply_theta


@dataclasses.dataclass(frozen=True)
class DtSplit:
    """A ``dt`` perturbation of the batch (``[train] perturb = { dt = [...] }``), static.

    The step is a static of the compiled loop, so the runs of each ``dt`` factor are one
    sub-batch of their own, run with their own :class:`~auvjax.core.RunConfig` (``cfgs[i]``:
    step ``factors[i] dt``, the same horizon in seconds). ``pattern`` is the factor index of each
    run of a seed's group (``n_groups`` runs: topologies x perturbation combinations, the
    batch's seed-major layout), so the split holds for a batch of any number of seeds.
    """

    factors: tuple[float, ...]
    cfgs: tuple[RunConfig, ...]
    pattern: tuple[int, ...]

    def indices(self, batch: int) -> list[np.ndarray]:
        """The runs of each factor in a batch of ``batch`` runs (ascending)."""
        if batch % len(self.pattern):
            raise ValueError(f"a batch of {batch} runs is not whole groups of {len(self.pattern)} (the dt split)")
        of_run = np.tile(np.asarray(self.pattern), batch // len(self.pattern))
        return [np.nonzero(of_run == i)[0] for i in range(len(self.factors))]


def _run_costs(theta, params, keys, adjacency, multipliers, coef, cfg, spec, chunk):
    """The per-run costs ``(B,)`` of one batch (one step ``cfg.dt``) and the engine's :class:`RunOut`."""
    tuned = apply_theta(params, theta)
    batch = keys.shape[0]

    def scaled(value: Array, m: Array) -> Array:
        return value * m.astype(value.dtype).reshape((batch,) + (1,) * value.ndim)

    per_run = {name: scaled(get_field(tuned, name), m) for name, m in multipliers.items()}
    per_run["adjacency"] = adjacency
    # The tuned gains get a batch axis too, so their cotangents are summed by the broadcast's
    # transpose, outside the sharded engine; the other leaves are shared.
    for name in theta:
        if name not in per_run:
            value = get_field(tuned, name)
            per_run[name] = jnp.broadcast_to(value, (batch,) + value.shape)
    in_axes = replace_fields(jax.tree.map(lambda _: None, tuned), **{name: 0 for name in per_run})
    out = batch_sums(cfg, spec, replace_fields(tuned, **per_run), in_axes, keys, chunk)
    return run_cost(out.parts, coef), out


def _split_costs(theta, params, keys, adjacency, multipliers, coef, spec, chunk, dt: DtSplit):
    """:func:`_run_costs` of each ``dt`` factor's sub-batch, put back in the batch's order."""
    index = dt.indices(keys.shape[0])
    pick = lambda x, i: jnp.take(x, i, axis=0)
    subs = [
        _run_costs(
            theta,
            params,
            pick(keys, i),
            pick(adjacency, i),
            {n: pick(m, i) for n, m in multipliers.items()},
            coef,
            cfg,
            spec,
            chunk,
        )
        for cfg, i in zip(dt.cfgs, index, strict=True)
    ]
    back = np.argsort(np.concatenate(index), kind="stable")  # sub-batch order -> batch order
    join = lambda *xs: jnp.take(jnp.concatenate(xs, axis=0), back, axis=0)
    costs = join(*(c for c, _ in subs))
    outs = [o for _, o in subs]
    parts = jax.tree.map(join, *(o.parts for o in outs))
    metrics = jax.tree.map(join, *(o.metrics for o in outs))
    return costs, join(*(o.dead for o in outs)), parts, metrics


def batch_cost(
    theta: dict[str, Array],
    params: Params,
    keys: Array,
    adjacency: Array,
    multipliers: dict[str, Array],
    coef: Array,
    *,
    cfg: RunConfig,
    spec: CostSpec,
    chunk: int | None,
    objective: tuple = ("mean",),
    dt: DtSplit | None = None,
) -> tuple[Array, dict]:
    """Masked mean cost of the batch and its diagnostics (see the module docstring).

    With ``dt`` (a :class:`DtSplit`) the runs of each step factor are a sub-batch of their own
    (``cfg`` is then the nominal one, unused); the per-run costs of all sub-batches, in the
    batch's order, are reduced by ``objective`` together, as one batch.
    """
    if dt is None:
        costs, out = _run_costs(theta, params, keys, adjacency, multipliers, coef, cfg, spec, chunk)
        dead, parts, metrics = out.dead, out.parts, out.metrics
    else:
        costs, dead, parts, metrics = _split_costs(theta, params, keys, adjacency, multipliers, coef, spec, chunk, dt)
    mean, ok = reduce_costs(costs, dead, objective)
    aux = {
        "cost": costs,
        "parts": parts,
        "ok": ok,
        "n_diverged": jnp.sum(~ok),
        "metrics": metrics,
    }
    return mean, aux


_STATIC = ("cfg", "spec", "chunk", "objective", "dt")


#: Jitted value of :func:`batch_cost` (no gradient), e.g. for validation: compiled with the
#: engine's CPU options, its programs also kept by :mod:`auvjax.executables` (a second process
#: loads them instead of tracing), as :data:`auvjax.engine.run_batch`.
evaluate = _PerPlatform(batch_cost, _STATIC)


def _reverse_value_and_grad(
    theta, params, keys, adjacency, multipliers, coef, *, cfg, spec, chunk, objective=("mean",), dt=None
):
    """``((J, aux), grad_theta)`` of :func:`batch_cost` in reverse mode."""
    return jax.value_and_grad(batch_cost, has_aux=True)(
        theta, params, keys, adjacency, multipliers, coef, cfg=cfg, spec=spec, chunk=chunk, objective=objective, dt=dt
    )


#: Jitted ``((J, aux), grad_theta)`` of :func:`batch_cost` (reverse mode).
value_and_grad = jax.jit(_reverse_value_and_grad, static_argnames=_STATIC)


def _forward_value_and_grad(
    theta, params, keys, adjacency, multipliers, coef, *, cfg, spec, chunk, objective=("mean",), dt=None
):
    """``((J, aux), grad_theta)`` of :func:`batch_cost` in forward mode: one ``jvp`` per entry of
    ``theta`` (a dozen for the paper's six fleet gains), vectorised together (``vmap``), so the
    rollout runs once with a dozen tangents per value, no residuals stored (memory O(1) in
    ``T``; ``chunk`` is ignored). Equal to reverse mode to rounding."""
    flat, unravel = jax.flatten_util.ravel_pytree(theta)

    def cost(x):
        return batch_cost(
            unravel(x),
            params,
            keys,
            adjacency,
            multipliers,
            coef,
            cfg=cfg,
            spec=spec,
            chunk=None,
            objective=objective,
            dt=dt,
        )

    def tangent(v):
        value, dvalue, aux = jax.jvp(cost, (flat,), (v,), has_aux=True)
        return value, dvalue, aux

    basis = jnp.eye(flat.shape[0], dtype=flat.dtype)
    value, dvalue, aux = jax.vmap(tangent, out_axes=(None, 0, None))(basis)
    return (value, aux), unravel(dvalue)


#: Jitted forward-mode ``((J, aux), grad_theta)`` of :func:`batch_cost` (:func:`_forward_value_and_grad`).
forward_value_and_grad = jax.jit(_forward_value_and_grad, static_argnames=_STATIC)


_COMPILED: dict = {}
_CACHE_SIZE = 8


def compile_value_and_grad(
    theta, params, keys, adjacency, multipliers, coef, *, cfg, spec, chunk, objective=("mean",), mode="reverse", dt=None
):
    """Ahead-of-time compiled :data:`value_and_grad` for these shapes (``.memory_analysis()``).

    Kept in a small cache keyed by the static arguments and the argument shapes and dtypes,
    so a second tuning run in the same process (a resume, a test) does not compile again;
    with the program store on (:mod:`auvjax.executables`, ``--compile-cache``), a second
    process loads it instead of tracing. Called with the dynamic arguments only.
    """
    args = (theta, params, keys, adjacency, multipliers, coef)
    leaves, tree = jax.tree_util.tree_flatten(args)
    sig = (cfg, spec, chunk, objective, mode, tree, tuple((jnp.shape(x), jnp.result_type(x)) for x in leaves))
    if dt is not None:  # a dt perturbation (DtSplit): one sub-batch per step factor
        sig += (dt,)
    if sig not in _COMPILED:
        if len(_COMPILED) >= _CACHE_SIZE:
            _COMPILED.pop(next(iter(_COMPILED)))
        options = compiler_options() if on_cpu() else {}  # the engine's CPU tuning (auvjax.engine.XLA_TUNING)
        static = (
            {"cfg": cfg, "spec": spec, "chunk": chunk}
            | ({"objective": objective} if objective != ("mean",) else {})
            | ({"dt": dt} if dt is not None else {})
        )
        jitted, fn = (
            (value_and_grad, _reverse_value_and_grad)
            if mode == "reverse"
            else (forward_value_and_grad, _forward_value_and_grad)
        )
        program = executables.executable(jitted, fn, _STATIC, options, args, static, compile_options=options)
        _COMPILED[sig] = jitted.lower(*args, **static).compile(options) if program is None else program
    return _COMPILED[sig]


def grad_norm(grad: dict[str, Array]) -> Array:
    """Global 2-norm of a gradient pytree."""
    return jnp.sqrt(sum(jnp.sum(g * g) for g in jax.tree_util.tree_leaves(grad)))


__all__ = ["DtSplit", "batch_cost", "compile_value_and_grad", "evaluate", "grad_norm", "value_and_grad"]
