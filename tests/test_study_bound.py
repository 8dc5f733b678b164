"""Theorem 1 bound (37): a hand-computed case, the optimiser against brute force, the conditions."""

from __future__ import annotations

import math

import numpy as np
import pytest

import auvjax
from auvjax.study import bound as tb


def _one(**kw) -> tb.BoundInputs:
    base = {
        "k1": np.full((1, 3), 3.0),
        "k2": np.full((1, 3), 10.0),
        "xi": np.full((1, 3), 4.0),
        "mass": np.full((1, 3), 2.0),
        "Gamma": np.array([1.0]),
        "kappa": np.array([0.5]),
        "degree": np.array([1.0]),
        "sigma_min_l1": 1.0,
        "qbar": np.array([1.0]),
        "wbar": 1.0,
        "td": 1.0,
    }
    base.update(kw)
    return tb.BoundInputs(**base)


def test_hand_computed_case() -> None:
    # rho = rho0 = rho1 = 1: mu = 2, q = 1/(Gamma mu) = 0.5
    # h11 = 3 - 1.5 = 1.5, h12 = 10 - 0.5 - 4/2 = 7.5, h13 = 14 - 4/2 = 12, h14 = q rho = 0.5,
    # h15 = q (1 - (mu + rho0) kappa^2) = 0.5 (1 - 3 * 0.25) = 0.125
    # theta1 = 1/1.5 + 2/7.5 + 2/12 + q td / h14 = 2/3 + 4/15 + 1/6 + 1 = 2.1
    # P = W (1 + kappa) = 1.5; eps1 = d q^2/2 + q (mu + mu^2/rho0) P^2 = 0.5 + 0.5 * 6 * 2.25 = 7.25
    t = tb.theorem1_terms(_one(), 1.0, 1.0, 1.0)
    np.testing.assert_allclose(t.h[:, 0], [1.5, 7.5, 12.0, 0.5, 0.125], rtol=1e-14)
    assert t.theta1 == pytest.approx(2.1, rel=1e-14)
    assert t.eps1 == pytest.approx(7.25, rel=1e-14)
    assert t.bound == pytest.approx(math.sqrt(2.1 * 7.25), rel=1e-14)
    assert t.feasible
    # sigma_min(L1) divides the bound; the axiswise form equals the scalar one for isotropic gains.
    assert tb.theorem1_terms(_one(sigma_min_l1=0.5), 1.0, 1.0, 1.0).bound == pytest.approx(2 * t.bound)
    assert tb.theorem1_terms(_one(), 1.0, 1.0, np.ones((1, 3)), form="axiswise").bound == pytest.approx(t.bound)


def test_one_dimensional_search_meets_its_tolerance() -> None:
    # exp(x) - 2x has its minimum at ln 2; the search stops within 2 (sqrt(eps) |x| + xatol / 3).
    x = tb._argmin_1d(lambda v: math.exp(v) - 2 * v, -40.0, 40.0)
    assert abs(x - math.log(2)) <= 2 * (1.5e-8 * math.log(2) + 1e-11)
    # A bracket that ends in infeasible (infinite) values is fine.
    y = tb._argmin_1d(lambda v: (v - 0.9) ** 2 if v < 0.95 else math.inf, 0.0, 1.0)
    assert y == pytest.approx(0.9, abs=1e-7)


def test_conditions_reported_when_they_fail() -> None:
    t = tb.theorem1_terms(_one(k1=np.full((1, 3), 1.0)), 1.0, 1.0, 1.0)  # h11 = 1 - 1.5 < 0
    assert not t.feasible and math.isnan(t.bound)
    assert any(f.startswith("h_i11") for f in t.failed)
    t = tb.theorem1_terms(_one(), 1.0, 3.0, 1.0)  # h15: (2 + 3) * 0.25 > 1
    assert any(f.startswith("h_i15") for f in t.failed)


def test_optimiser_matches_brute_force_one_follower() -> None:
    inp = _one()
    opt = tb.optimal_terms(inp)
    assert opt.feasible
    # rho1 minimises 1/h12 + 1/h13 on (xi/(2(k2+xi)), (2 k2 - d)/xi) = (1/7, 4.75)
    grid1 = np.linspace(1 / 7 + 1e-6, 4.75 - 1e-6, 200001)
    cost = 1 / (9.5 - 2 * grid1) + 1 / (14 - 2 / grid1)
    assert float(opt.rho1[0]) == pytest.approx(grid1[np.argmin(cost)], abs=1e-4)
    big_s = (1 / 0.25 - 1) * (1 - tb.MARGIN)
    assert opt.rho[0] + opt.rho0[0] == pytest.approx(big_s)
    best = min(tb.theorem1_terms(inp, r, big_s - r, opt.rho1).bound for r in np.linspace(1e-3, big_s - 1e-3, 20001))
    assert opt.bound <= best * (1 + 1e-9)
    assert opt.bound == pytest.approx(best, rel=1e-6)
    # No feasible choice does better: random feasible constants never beat the optimum.
    rng = np.random.default_rng(0)
    for _ in range(200):
        r, r0 = rng.uniform(0.01, 2.9, size=2)
        if r + r0 >= 3:
            continue
        t = tb.theorem1_terms(inp, r, r0, rng.uniform(0.15, 4.7))
        if t.feasible:
            assert t.bound >= opt.bound * (1 - 1e-9)


def test_optimiser_two_followers_against_grid() -> None:
    inp = _one(
        k1=np.array([[3.0] * 3, [4.0] * 3]),
        k2=np.full((2, 3), 10.0),
        xi=np.full((2, 3), 4.0),
        mass=np.full((2, 3), 2.0),
        Gamma=np.array([1.0, 4.0]),
        kappa=np.array([0.5, 0.2]),
        degree=np.array([1.0, 2.0]),
        sigma_min_l1=0.7,
        qbar=np.array([1.0, 0.3]),
        wbar=2.0,
        td=0.5,
    )
    opt = tb.optimal_terms(inp)
    s = (1 / np.array([0.25, 0.04]) - 1) * (1 - tb.MARGIN)
    r = np.stack(np.meshgrid(np.geomspace(1e-3, s[0] * 0.999, 600), np.geomspace(1e-3, s[1] * 0.999, 600)), -1)
    # Independent vectorised evaluation of (37) on the grid, rho0 = S - rho, rho1 from the optimiser.
    d, gam, kap, qb, lam = inp.degree, inp.Gamma, inp.kappa, inp.qbar, 2.0
    r1 = opt.rho1
    h11 = inp.k1[:, 0] - 1.5 * d
    h12 = 10 - d / 2 - 4 * r1 / 2
    h13 = 14 - 4 / (2 * r1)
    mu = 1 + r
    q = 1 / (gam * mu)
    theta = np.sum(1 / h11 + lam / h12 + lam / h13 + q * inp.td / (q * r), -1)
    pbar = inp.wbar * (1 + kap)
    eps = np.sum(d * qb**2 / 2 + q * (mu + mu**2 / (s - r)) * pbar**2, -1)
    best = np.min(np.sqrt(theta * eps) / inp.sigma_min_l1)
    assert opt.bound <= best * (1 + 1e-9)
    assert opt.bound == pytest.approx(best, rel=1e-4)
    i, j = np.unravel_index(np.argmin(theta * eps), theta.shape)
    np.testing.assert_allclose(opt.rho, r[i, j], rtol=0.03)


def test_paper_gains_fail_the_literal_conditions_but_not_the_axiswise_ones() -> None:
    p = auvjax.params_from_scenario(auvjax.paper_scenario(), np.float64)
    inp = tb.bound_inputs(p, 5, qbar=np.full(5, 0.1), wbar=100.0, dt=1e-3)
    np.testing.assert_allclose(inp.degree, 2.0)
    assert inp.td == pytest.approx(1e-3)
    # lambda_max(xi)^2 = 2500^2 > 4 (lambda_min(k2) - d/2) lambda_min(k2 + xi) = 4 * 799 * 1600
    scalar = tb.optimal_terms(inp, form="scalar")
    assert not scalar.feasible and math.isnan(scalar.bound)
    assert any("h_i12 and h_i13" in f for f in scalar.failed)
    axis = tb.optimal_terms(inp, form="axiswise")
    assert axis.feasible and axis.bound > 0
    assert np.all(axis.h > 0)
    # The bound grows with the estimated suprema.
    bigger = tb.optimal_terms(tb.bound_inputs(p, 5, qbar=np.full(5, 0.2), wbar=200.0, dt=1e-3), form="axiswise")
    assert bigger.bound > axis.bound
