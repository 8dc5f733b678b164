"""Theorem 1's ultimate bound, eq. (37), with its free constants optimised (docs/model.md §14).

The bound on the stacked containment error is

    ‖e‖ ≤ √(ϑ1 ε1) / σ_min(L1)                                               (37)
    ϑ1 = Σ_i [1/h_i11 + λmax(M_i)/h_i12 + λmax(M_i)/h_i13 + q_i t_d / h_i14]
    ε1 = Σ_i [d_i q̄_i1² / 2 + q_i (μ_i + μ_i²/ϱ_i0) P̄²],   q_i μ_i = 1/Γ_i,  μ_i = 1 + ϱ_i
    h_i11 = λmin(k_i1) − 3 d_i / 2
    h_i12 = λmin(k_i2) − d_i / 2 − λmax(ξ_i) ϱ_i1 / 2
    h_i13 = λmin(k_i2 + ξ_i) − λmax(ξ_i) / (2 ϱ_i1)
    h_i14 = q_i ϱ_i,   h_i15 = q_i λmin[I − (μ_i + ϱ_i0) κ_iᵀ κ_i],   all > 0,

with ``P̄ = W̄ (1 + ‖κ_i‖)``. The extraction of (30)-(37) is damaged; this is the structure
docs/model.md §14 reconstructs. Since ``max_i ‖e_i‖ ≤ ‖e‖``, the bound also bounds the measured
``e_tail_max``.

Free constants ϱ_i, ϱ_i0, ϱ_i1 > 0 (one set per follower) are chosen to minimise ϑ1 ε1:

- ϱ_i1 enters only ``λmax(M)(1/h_i12 + 1/h_i13)``: a 1-D convex problem per follower on
  ``λmax(ξ)/(2 λmin(k2+ξ)) < ϱ_i1 < (2 λmin(k2) − d_i)/λmax(ξ)``; if that interval is
  empty the h_i12/h_i13 conditions cannot both hold (reported as a failed condition).
- ϱ_i0 enters only ε1, which decreases in it, so it sits at the h_i15 boundary shrunk by a
  relative ``margin``: ``ϱ_i + ϱ_i0 = (1 − margin) S_i``, ``S_i = 1/λmax(κᵀκ) − 1``.
- the ϱ_i couple through the product; coordinate descent with bounded 1-D searches
  (:func:`scipy.optimize.minimize_scalar`) in ``u_i``, ``ϱ_i = S_i sigmoid(u_i)`` (the
  objective is smooth and unimodal per coordinate), minimises it.

``form="axiswise"`` is a **[choice]** tightening for diagonal gains: the Young inequality
behind h_i12/h_i13 is applied per axis with its own ϱ_i1a, and h_i12, h_i13 are the minima
over axes of ``k2_a − d_i/2 − ξ_a ϱ_i1a/2`` and ``k2_a + ξ_a − ξ_a/(2 ϱ_i1a)``. The literal
form (``"scalar"``, the default) mixes axes through λmin/λmax and fails at the paper's own
gains (λmax(ξ)² = 2500² > 4 (λmin(k2) − d/2) λmin(k2 + ξ) = 4·799·1600).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import optimize

#: Relative margin kept from the open h_i15 boundary.
MARGIN = 1e-6
#: Stand-in for ``S_i`` when κ = 0 (h_i15 puts no limit on ϱ_i + ϱ_i0).
S_CAP = 1e12


@dataclasses.dataclass(frozen=True)
class BoundInputs:
    """What Theorem 1 needs for one run (``M`` followers); NumPy arrays.

    Attributes:
      k1, k2, xi: ``(M, 3)`` diagonal gains.
      mass: ``(M, 3)`` diagonal of ``M_i``.
      Gamma: ``(M,)``; kappa: ``(M,)`` scalar forgetting factors (or ``(M, s, s)`` matrices).
      degree: ``(M,)`` in-degrees d_i.
      sigma_min_l1: smallest singular value of L1.
      qbar: ``(M,)`` bound on the filter error ``‖ν_id − α_i1‖``.
      wbar: bound on ``‖W_i(t)‖_F`` (one for the fleet).
      td: update-law delay t_d in seconds.
    """

    k1: np.ndarray
    k2: np.ndarray
    xi: np.ndarray
    mass: np.ndarray
    Gamma: np.ndarray
    kappa: np.ndarray
    degree: np.ndarray
    sigma_min_l1: float
    qbar: np.ndarray
    wbar: float
    td: float

    @property
    def n(self) -> int:
        return int(np.shape(self.degree)[0])

    def kappa_norm(self) -> np.ndarray:
        """``‖κ_i‖`` (spectral norm) and ``λmax(κ_iᵀκ_i) = ‖κ_i‖²``, per follower."""
        k = np.asarray(self.kappa, float)
        if k.ndim == 1:
            return np.abs(k)
        return np.linalg.norm(k, ord=2, axis=(-2, -1))

    def p_bar(self) -> np.ndarray:
        """``P̄_i = W̄ (1 + ‖κ_i‖)``."""
        return self.wbar * (1.0 + self.kappa_norm())


@dataclasses.dataclass(frozen=True)
class BoundTerms:
    """Theorem 1 evaluated at one choice of free constants.

    ``h`` holds ``h_i11 .. h_i15`` as ``(5, M)``; ``failed`` names every condition that does
    not hold (empty when the theorem applies); ``bound`` is NaN when it does not.
    """

    rho: np.ndarray
    rho0: np.ndarray
    rho1: np.ndarray
    h: np.ndarray
    theta1: float
    eps1: float
    bound: float
    failed: tuple[str, ...]
    form: str = "scalar"

    @property
    def feasible(self) -> bool:
        return not self.failed

    def as_dict(self) -> dict[str, Any]:
        return {
            "bound": self.bound,
            "theta1": self.theta1,
            "eps1": self.eps1,
            "feasible": self.feasible,
            "failed": list(self.failed),
            "form": self.form,
            "rho": self.rho.tolist(),
            "rho0": self.rho0.tolist(),
            "rho1": self.rho1.tolist(),
            **{f"h{j + 11}": self.h[j].tolist() for j in range(5)},
        }


def _h12_h13(inp: BoundInputs, rho1: np.ndarray, form: str) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(inp.degree, float)
    k2, xi = np.asarray(inp.k2, float), np.asarray(inp.xi, float)
    if form == "scalar":
        r = np.asarray(rho1, float).reshape(-1)
        h12 = k2.min(1) - d / 2 - xi.max(1) * r / 2
        h13 = (k2 + xi).min(1) - xi.max(1) / (2 * r)
    elif form == "axiswise":
        r = np.broadcast_to(np.asarray(rho1, float).reshape(inp.n, -1), k2.shape)
        h12 = (k2 - d[:, None] / 2 - xi * r / 2).min(1)
        h13 = (k2 + xi - xi / (2 * r)).min(1)
    else:
        raise ValueError(f"form must be 'scalar' or 'axiswise', got {form!r}")
    return h12, h13


def theorem1_terms(inp: BoundInputs, rho: Any, rho0: Any, rho1: Any, form: str = "scalar") -> BoundTerms:
    """Theorem 1 at given free constants: every h, ϑ1, ε1 and the bound (37).

    ``rho``, ``rho0``: ``(M,)``; ``rho1``: ``(M,)`` (scalar form) or ``(M, 3)`` (axiswise).
    """
    m = inp.n
    rho = np.broadcast_to(np.asarray(rho, float), (m,)).copy()
    rho0 = np.broadcast_to(np.asarray(rho0, float), (m,)).copy()
    rho1 = np.array(rho1, float)
    d = np.asarray(inp.degree, float)
    gamma = np.broadcast_to(np.asarray(inp.Gamma, float), (m,))
    mu = 1.0 + rho
    q = 1.0 / (gamma * mu)
    lam_m = np.asarray(inp.mass, float).max(1)
    kk = inp.kappa_norm() ** 2  # λmax(κᵀκ)
    h11 = np.asarray(inp.k1, float).min(1) - 1.5 * d
    h12, h13 = _h12_h13(inp, rho1, form)
    h14 = q * rho
    h15 = q * (1.0 - (mu + rho0) * kk)
    h = np.stack([h11, h12, h13, h14, h15])
    failed = []
    names = ("h_i11", "h_i12", "h_i13", "h_i14", "h_i15")
    for j, name in enumerate(names):
        bad = np.nonzero(~(h[j] > 0))[0]
        if bad.size:
            failed.append(f"{name} <= 0 for " + ", ".join(f"F{i + 1}" for i in bad))
    if not (np.all(np.isfinite(np.asarray(inp.qbar, float))) and np.isfinite(inp.wbar)):
        failed.append("q̄_i1 or W̄ not finite (the runs diverged)")
    for label, arr in (("rho", rho), ("rho0", rho0), ("rho1", rho1)):
        if not np.all(arr > 0):
            failed.append(f"{label} must be > 0")
    with np.errstate(divide="ignore", invalid="ignore"):
        theta1 = float(np.sum(1 / h11 + lam_m / h12 + lam_m / h13 + q * inp.td / h14))
        pbar = inp.p_bar()
        eps1 = float(np.sum(d * np.asarray(inp.qbar, float) ** 2 / 2 + q * (mu + mu**2 / rho0) * pbar**2))
    bound = math.sqrt(theta1 * eps1) / inp.sigma_min_l1 if not failed else float("nan")
    return BoundTerms(rho, rho0, rho1, h, theta1, eps1, bound, tuple(failed), form)


def _argmin_1d(f: Callable[[float], float], lo: float, hi: float, n_grid: int = 64, tol: float = 1e-12) -> float:
    """Minimiser of ``f`` on ``(lo, hi)``: a grid to bracket, then a bounded 1-D search.

    The search is :func:`scipy.optimize.minimize_scalar` (``method="bounded"``: Brent's golden
    section with parabolic steps) between the grid neighbours of the best grid point; it stops
    when the minimiser is known to ``1.5e-8 |x| + tol max(1, |a| + |b|) / 3`` (SciPy's relative
    tolerance, √eps, plus ours).
    """
    xs = np.linspace(lo, hi, n_grid + 2)[1:-1]
    vals = np.array([f(x) for x in xs])
    j = int(np.nanargmin(vals))
    a = xs[j - 1] if j > 0 else lo
    b = xs[j + 1] if j < len(xs) - 1 else hi
    xatol = tol * max(1.0, abs(a) + abs(b))
    with np.errstate(invalid="ignore", over="ignore"):  # parabolic steps through infeasible (inf) values
        res = optimize.minimize_scalar(f, bounds=(a, b), method="bounded", options={"xatol": xatol, "maxiter": 500})
    return float(res.x)


def _best_rho1(inp: BoundInputs, i: int, form: str) -> np.ndarray | float:
    """ϱ_i1 minimising ``1/h_i12 + 1/h_i13`` (NaN when no ϱ_i1 makes both positive)."""
    d = float(inp.degree[i])
    k2, xi = np.asarray(inp.k2, float)[i], np.asarray(inp.xi, float)[i]
    if form == "scalar":
        lo = xi.max() / (2 * (k2 + xi).min())
        hi = (2 * k2.min() - d) / xi.max()
        if not lo < hi:
            return float("nan")

        def cost(logr: float) -> float:
            r = math.exp(logr)
            return 1 / (k2.min() - d / 2 - xi.max() * r / 2) + 1 / ((k2 + xi).min() - xi.max() / (2 * r))

        return math.exp(_argmin_1d(cost, math.log(lo), math.log(hi)))
    # Axiswise: for a target H = h_i12, each axis takes the largest ϱ_i1a with h12_a >= H,
    # which maximises its h13_a; that leaves a 1-D problem in H.
    cap = (k2 - d / 2).min()
    if not cap > 0:
        return np.full(3, np.nan)

    def rho_for(big_h: float) -> np.ndarray:
        return 2 * (k2 - d / 2 - big_h) / xi

    def h13_for(big_h: float) -> float:
        return float((k2 + xi - xi / (2 * rho_for(big_h))).min())

    def cost_h(frac: float) -> float:
        big_h = frac * cap
        h13 = h13_for(big_h)
        return 1 / big_h + 1 / h13 if h13 > 0 else np.inf

    frac = _argmin_1d(cost_h, 0.0, 1.0)
    if not h13_for(frac * cap) > 0:
        return np.full(3, np.nan)
    return rho_for(frac * cap)


def optimal_terms(
    inp: BoundInputs, form: str = "scalar", margin: float = MARGIN, sweeps: int = 60, tol: float = 1e-12
) -> BoundTerms:
    """Theorem 1 with ϱ, ϱ0, ϱ1 chosen to make the bound as small as the conditions allow.

    When some condition cannot hold for any choice (h_i11, or h_i12/h_i13 together), the
    returned terms list it in ``failed`` and ``bound`` is NaN; the other constants are
    still optimised so ϑ1, ε1 stay informative where finite.
    """
    m = inp.n
    rho1 = np.stack([np.broadcast_to(_best_rho1(inp, i, form), (3,) if form == "axiswise" else ()) for i in range(m)])
    big_s = np.where(inp.kappa_norm() > 0, 1.0 / np.maximum(inp.kappa_norm() ** 2, 1e-300) - 1.0, S_CAP)
    big_s = np.minimum(big_s, S_CAP) * (1 - margin)
    if not np.all(big_s > 0):
        bad = ", ".join(f"F{i + 1}" for i in np.nonzero(~(big_s > 0))[0])
        raise ValueError(f"h_i15 cannot hold: ‖κ‖ >= 1 for {bad}")
    rho1_eval = np.where(np.isfinite(rho1), rho1, 1.0)
    base = theorem1_terms(inp, np.ones(m), np.ones(m), rho1_eval, form)
    h11, h12, h13 = base.h[0], base.h[1], base.h[2]
    lam_m = np.asarray(inp.mass, float).max(1)
    d = np.asarray(inp.degree, float)
    gamma = np.broadcast_to(np.asarray(inp.Gamma, float), (m,))
    c = inp.p_bar() ** 2 / gamma  # q μ P̄² = P̄²/Γ
    a_const = float(np.sum(1 / h11 + lam_m / h12 + lam_m / h13))
    b_const = float(np.sum(d * np.asarray(inp.qbar, float) ** 2 / 2 + c))

    def log_obj(rho: np.ndarray) -> float:
        with np.errstate(divide="ignore", invalid="ignore"):
            theta = a_const + np.sum(inp.td / rho)
            eps = b_const + np.sum(c * (1 + rho) / (big_s - rho))
            value = math.log(theta) + math.log(eps) if theta > 0 and eps > 0 else math.inf
        return value if math.isfinite(value) else math.inf

    u = np.full(m, -1.0)  # ϱ_i = S_i · sigmoid(u_i)
    sig = lambda v: 1 / (1 + np.exp(-v))
    prev = log_obj(big_s * sig(u))
    for _ in range(sweeps):
        for i in range(m):

            def f(v: float, i: int = i) -> float:
                w = u.copy()
                w[i] = v
                return log_obj(big_s * sig(w))

            u[i] = _argmin_1d(f, -40.0, 40.0)
        cur = log_obj(big_s * sig(u))
        if abs(prev - cur) <= tol * max(1.0, abs(cur)):
            break
        prev = cur
    rho = big_s * sig(u)
    rho0 = big_s - rho
    terms = theorem1_terms(inp, rho, rho0, rho1_eval, form)
    if np.any(~np.isfinite(rho1)):
        bad = ", ".join(f"F{i + 1}" for i in np.nonzero(~np.all(np.isfinite(rho1.reshape(m, -1)), 1))[0])
        extra = (f"h_i12 and h_i13 cannot both be > 0 for any rho_i1 ({bad})",)
        failed = tuple(f for f in terms.failed if not f.startswith(("h_i12", "h_i13"))) + extra
        terms = dataclasses.replace(terms, failed=failed, bound=float("nan"), rho1=rho1)
    return terms


def bound_inputs(params: Any, n_followers: int, *, qbar: np.ndarray, wbar: float, dt: float) -> BoundInputs:
    """:class:`BoundInputs` of one run from its :class:`~auvjax.params.Params` (unbatched)."""
    from ..graph import make_graph

    a = np.asarray(params.adjacency, float)
    m = n_followers
    graph = make_graph(a, m)
    degree = np.asarray(graph.degree, float)
    l1 = np.diag(degree) - a[:m, :m]
    return BoundInputs(
        k1=np.asarray(params.gains.k1, float),
        k2=np.asarray(params.gains.k2, float),
        xi=np.asarray(params.gains.xi_gain, float),
        mass=np.asarray(params.model.mass, float),
        Gamma=np.asarray(params.gains.Gamma, float),
        kappa=np.asarray(params.gains.kappa, float),
        degree=degree,
        sigma_min_l1=float(np.linalg.svd(l1, compute_uv=False).min()),
        qbar=np.asarray(qbar, float),
        wbar=float(wbar),
        td=float(np.asarray(params.gains.td_steps)) * dt,
    )
