"""Robust gain tuning: minibatches of seeds from a pool, CVaR / worst-case objectives over a
perturbation set (gains and model coefficients), the plateau stopping rule, paired intervals
of the held-out validation, and the identity of old configs.

Horizons are short (0.3 s) and batches of 2 runs, the shapes of ``tests/test_tune.py``, so the
compiled gradient is shared with it.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_tune import DURATION, TAIL, _config  # the same small tuning problem

from auvjax.tune import ConfigError, config_from_dict, tune
from auvjax.tune.cost import reduce_costs
from auvjax.tune.loop import plateau
from auvjax.tune.problem import draw_seeds, make_problem, seed_keys


def _pooled(**stop) -> dict:
    raw = _config(minibatch=2, draw_seed=3, iterations=6)
    del raw["train"]["seeds"]
    raw["train"]["pool"] = 8
    raw["validation"]["seeds"] = {"first": 100, "count": 2}
    raw["stop"] = {"patience": 2, "min_improvement": 0.5, "every": 1, "seeds": [50, 51], **stop}
    return raw


def test_minibatch_draws_are_fresh_and_reproducible() -> None:
    problem = make_problem(config_from_dict(_pooled()))
    assert problem.batch_size == 2 and len(problem.pool) == 8
    draws = [problem.seeds_at(i) for i in range(6)]
    for i, d in enumerate(draws):
        assert len(set(d.tolist())) == 2 and set(d.tolist()) <= set(range(8))
        rng = np.random.default_rng([3, i])
        np.testing.assert_array_equal(d, np.sort(rng.choice(8, 2, replace=False)))
        np.testing.assert_array_equal(d, make_problem(config_from_dict(_pooled())).seeds_at(i))  # from the config alone
    assert len({tuple(d.tolist()) for d in draws}) > 1  # fresh draws
    np.testing.assert_array_equal(np.asarray(problem.keys_at(4)), np.asarray(seed_keys(draws[4])))
    np.testing.assert_array_equal(np.asarray(problem.keys), np.asarray(problem.keys_at(0)))
    assert any(
        not np.array_equal(draw_seeds(np.arange(8), 2, 4, i), draws[i]) for i in range(6)
    )  # the draw seed counts


def test_objectives_reduce_the_runs_and_mask_diverged_ones() -> None:
    costs = jnp.asarray([1.0, 5.0, 2.0, 3.0, jnp.nan, 4.0])
    dead = jnp.asarray([False, False, False, False, True, False])
    mean, ok = reduce_costs(costs, dead, ("mean",))
    assert float(mean) == pytest.approx(3.0) and np.asarray(ok).tolist() == [True] * 4 + [False, True]
    cvar, _ = reduce_costs(costs, dead, ("cvar", 0.5))  # the worst ceil(0.5 * 6) = 3 runs: 5, 4, 3
    assert float(cvar) == pytest.approx(4.0)
    worst, _ = reduce_costs(costs, dead, ("worst", 2))  # groups (1, 5), (2, 3), (-, 4): 5, 3, 4
    assert float(worst) == pytest.approx(4.0)
    worst3, _ = reduce_costs(costs, dead, ("worst", 3))  # (1, 5, 2), (3, -, 4)
    assert float(worst3) == pytest.approx(4.5)
    for objective, expect in ((("cvar", 0.5), [0, 1, 0, 1, 0, 1]), (("worst", 2), [0, 1, 0, 1, 0, 1])):
        g = jax.grad(lambda c, o=objective: reduce_costs(c, dead, o)[0])(costs)
        np.testing.assert_allclose(np.asarray(g), np.asarray(expect) / 3.0)
    with pytest.raises(ValueError, match="unknown objective"):
        reduce_costs(costs, dead, ("median",))


def test_plateau_rule() -> None:
    h = lambda *ms: [{"monitor_cost": m} for m in ms]
    assert not plateau(h(1.0, 0.9, 0.8), 2, 0.05)
    assert plateau(h(1.0, 0.99, 0.98), 2, 0.05)  # two evaluations under 5 % below the reference
    assert not plateau(h(1.0, 0.99, 0.9), 2, 0.05)  # the last one improves by 10 %
    assert not plateau(h(1.0, 0.99, 0.98), 0, 0.05)  # patience 0: no rule
    assert plateau([{"monitor_cost": 1.0}, {"monitor_cost": 0.5, "monitor_diverged": 1}, {}], 1, 0.05)
    assert not plateau([{"monitor_cost": 1.0}, {"iteration": 1}], 1, 0.0)  # iterations without a monitor


def test_old_config_keeps_its_identity() -> None:
    raw = _config()
    plain = config_from_dict(raw).canonical()
    for key in ("pool", "minibatch", "draw_seed", "objective", "alpha", "stop"):
        assert f'"{key}"' not in plain, key
    raw["train"].update({"minibatch": 0, "objective": "mean", "alpha": 0.2})
    raw["stop"] = {"patience": 0}
    assert config_from_dict(raw).canonical() == plain
    raw["train"]["objective"] = "cvar"
    assert config_from_dict(raw).canonical() != plain


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"train": {"pool": 8}}, "seeds or pool, not both"),
        ({"train": {"minibatch": 3}}, r"minibatch \(3\) is larger than the training pool"),
        ({"train": {"objective": "median"}}, "objective must be one of"),
        ({"train": {"objective": "cvar", "alpha": 0.0}}, "alpha must be a number in"),
        ({"train": {"objective": "worst"}}, "needs a perturb set"),
        ({"train": {"perturb": {"mass": [1.0, 2.0]}}}, "model coefficient"),
        ({"stop": {"patience": 2}}, r"\[stop\] patience > 0 needs seeds"),
        ({"stop": {"patience": 2, "seeds": [1, 50]}}, r"\[stop\] seeds must differ"),
        ({"stop": {"every": 0}}, r"\[stop\] every must be"),
        ({"validation": {"seeds": {"first": 0, "count": 4}}}, "held out"),
        ({"validation": {"seeds": {"first": 10}}}, "or a range"),
    ],
)
def test_robust_config_errors(change, message) -> None:
    raw = _config()
    for section, values in change.items():
        raw[section] = {**raw.get(section, {}), **values}
    with pytest.raises(ConfigError, match=message):
        config_from_dict(raw)


def test_model_perturbation_and_worst_objective() -> None:
    from auvjax.tune.objective import evaluate

    raw = _config(seeds=[0], perturb={"model.mass": [1.0, 1.3], "Gamma": [1.0, 1.5]}, objective="worst")
    problem = make_problem(config_from_dict(raw))
    assert problem.batch_size == 4 and problem.objective == ("worst", 4)
    np.testing.assert_array_equal(np.asarray(problem.multipliers["model.mass"]), [1, 1, 1.3, 1.3])
    theta = {k: jnp.asarray(v) for k, v in problem.theta0.items()}
    coef = jnp.asarray([1.0, 0.0, 0.0])
    args = (theta, problem.params, problem.keys, problem.adjacency, problem.multipliers, coef)
    static = {"cfg": problem.cfg, "spec": problem.spec, "chunk": None}
    mean, aux = evaluate(*args, **static)
    worst, _ = evaluate(*args, **static, objective=problem.objective)
    costs = np.asarray(aux["cost"])
    assert float(worst) == pytest.approx(costs.max(), rel=1e-14) and float(mean) == pytest.approx(costs.mean())
    assert np.ptp(costs) > 0  # the heavier vehicle and the larger Gamma change the cost
    bad = _config(perturb={"model.inertia": [1.0, 2.0]})
    with pytest.raises(ConfigError, match="not coefficients of the vehicle model"):
        make_problem(config_from_dict(bad))


def test_minibatch_tuning_stops_at_a_plateau_and_resumes_exactly(tmp_path) -> None:
    config = config_from_dict(_pooled())
    whole = tune(config, tmp_path / "a", log=lambda _: None)
    assert whole.finished and whole.stopped["by"] == "plateau"
    n = len(whole.history)
    assert 3 <= n < 6  # stopped before the cap: 2 evaluations without a 50 % improvement
    assert all("monitor_cost" in h and len(h["seeds"]) == 2 for h in whole.history)
    assert len({tuple(h["seeds"]) for h in whole.history}) > 1
    stored = json.loads((tmp_path / "a" / "history.json").read_text())
    assert stored["stopped"]["by"] == "plateau"
    part = tune(config, tmp_path / "b", stop_after=2, validate=False, log=lambda _: None)
    assert not part.finished
    rest = tune(config, tmp_path / "b", resume=True, validate=False, log=lambda _: None)
    strip = lambda hs: [{k: v for k, v in h.items() if k != "wall_s"} for h in hs]
    assert strip(rest.history) == strip(whole.history)
    # The held-out validation: paired intervals, and the claim stated with its interval.
    val = whole.validation
    assert len(val["seeds"]) == 2 and val["paired"]["cost"]["n"] == 2
    r = val["paired"]["cost"]["ratio"]
    assert r["lo"] <= r["value"] <= r["hi"]
    report = (tmp_path / "a" / "report.md").read_text()
    assert "geometric-mean cost ratio tuned / paper" in report and "plateau rule" in report
    assert "drawn afresh each iteration from a pool of 8" in report


def _gradient_problem():
    """The paper's six fleet gains, float64, two seeds: ``(cfg, spec, params, theta, keys, coef, args)``."""
    import dataclasses

    import auvjax
    from auvjax.params import params_from_scenario
    from auvjax.simulation import make_config
    from auvjax.tune.cost import CostSpec, coefficients
    from auvjax.tune.gains import initial_theta

    data = auvjax.paper_scenario()
    cfg = dataclasses.replace(make_config(data, duration=DURATION), tail_window=TAIL)
    spec = CostSpec(tail_window=TAIL, transient_power=4.0)
    params = params_from_scenario(data, jnp.float64)
    gains = ("k1", "k2", "xi_gain", "Gamma", "kappa", "gamma_filter")
    theta = {k: jnp.asarray(v) for k, v in initial_theta(params, gains, "fleet").items()}
    keys = seed_keys(np.array([0, 7]))
    adjacency = jnp.broadcast_to(params.adjacency, (2,) + params.adjacency.shape)
    coef = coefficients((1.0, 0.3, 0.2), (8.7, 9.6e10, 7.2))
    args = (theta, params, keys, adjacency, {}, coef)
    return cfg, spec, params, theta, keys, coef, args


def test_forward_mode_gradient_equals_reverse() -> None:
    from auvjax.tune.objective import compile_value_and_grad

    cfg, spec, *_, args = _gradient_problem()
    static = {"cfg": cfg, "spec": spec, "chunk": 17}
    (v_r, aux_r), g_r = compile_value_and_grad(*args, **static)(*args)
    (v_f, aux_f), g_f = compile_value_and_grad(*args, **static, mode="forward")(*args)
    assert float(v_f) == pytest.approx(float(v_r), rel=1e-13)
    for name in g_r:
        np.testing.assert_allclose(np.asarray(g_f[name]), np.asarray(g_r[name]), rtol=1e-10, atol=0, err_msg=name)
    assert float(jnp.abs(g_f["k1"]).max()) > 1e-3
    np.testing.assert_array_equal(
        np.asarray(aux_f["metrics"]["e_tail_max"]), np.asarray(aux_r["metrics"]["e_tail_max"])
    )


def test_batch_engine_gradient_equals_the_per_run_gradients() -> None:
    from auvjax.tune.cost import run_cost
    from auvjax.tune.diffrollout import run_sums
    from auvjax.tune.gains import apply_theta
    from auvjax.tune.objective import compile_value_and_grad

    cfg, spec, params, theta, keys, coef, args = _gradient_problem()
    (value, _), grad = compile_value_and_grad(*args, cfg=cfg, spec=spec, chunk=17)(*args)

    @jax.jit
    def per_run(th, key):
        return run_cost(run_sums(cfg, spec, apply_theta(params, th), key, 17).parts, coef)

    runs = [jax.value_and_grad(per_run)(theta, keys[i]) for i in range(2)]
    assert float(value) == pytest.approx(np.mean([float(v) for v, _ in runs]), rel=1e-12)
    for name in grad:
        expect = np.mean([np.asarray(g[name]) for _, g in runs], axis=0)
        np.testing.assert_allclose(np.asarray(grad[name]), expect, rtol=1e-10, atol=0, err_msg=name)


@pytest.mark.slow
def test_throughput_harness_times_gradients_against_the_forward_engine(tmp_path) -> None:
    import subprocess
    import sys

    from conftest import REPO_ROOT

    out = tmp_path / "g.json"
    cmd = [sys.executable, "-m", "benchmarks.throughput", "--configs", "grad-fwd-state-f64", "--steps", "20"]
    cmd += ["--batches", "8", "--repeats", "1", "--devices", "1", "--no-baselines", "--json", str(out)]
    proc = subprocess.run(cmd, cwd=REPO_ROOT, capture_output=True, text=True, timeout=900, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (row,) = json.loads(out.read_text())["engine"]["grad-fwd-state-f64"]
    assert row["mode"] == "forward" and row["batch"] == 8 and row["steps"] == 20
    assert 0 < row["grad_over_forward"] < 10 and row["forward_run_steps_per_s"] > 0
    assert len(row["run_s_repeats"]) == 1 and len(row["forward_run_s_repeats"]) == 2


def test_tuned_beats_paper_needs_an_interval_below_one_on_enough_seeds() -> None:
    from auvjax.tune.validate import beats, paired

    rng = np.random.default_rng(1)
    paper = rng.uniform(1.0, 2.0, 120)
    better = paired(paper, paper * rng.uniform(0.85, 0.95, 120))
    assert beats(better) and better["ratio"]["hi"] < 1 and better["n"] == 120
    same = paired(paper, paper * np.exp(0.05 * (-1.0) ** np.arange(120)))  # a mean log ratio of exactly 0
    assert not beats(same) and same["ratio"]["lo"] < 1 < same["ratio"]["hi"]
    few = paired(paper[:2], 0.9 * paper[:2])
    assert few["ratio"]["hi"] < 1 and not beats(few)  # two seeds: no claim, however narrow the interval
    diverged = paper * 0.9
    diverged[:5] = np.nan
    assert paired(paper, diverged)["n_dropped"] == 5
    assert paired(paper[:1], paper[:1]) is None
