"""A ``dt`` perturbation of ``auvjax tune`` (``[train] perturb = { dt = [...] }``): the config's
checks, the objective as the combination of one batch per step, its gradient, and a tuning
run through the CLI whose validation and report cover the perturbed step.

Tiny and float64: 0.05 s horizons (50 steps of 1 ms, 25 of 2 ms), two seeds, the Euler plant
and the plain scan (the cheapest compiles). The tests share one problem (the same static
structure and shapes), so the compiled cost and gradient are reused, down to the CLI run.
"""

from __future__ import annotations

import json
import tomllib

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_central_differences

from auvjax.cli import main
from auvjax.tune import ConfigError, config_from_dict
from auvjax.tune.cost import coefficients
from auvjax.tune.loop import _batch, _static
from auvjax.tune.objective import compile_value_and_grad, evaluate
from auvjax.tune.problem import dt_config, make_problem, seed_keys

CONFIG = """
integrator = "euler"

[train]
duration = 0.05
seeds = [0, 1]
iterations = 2
checkpoint_every = 2
chunk = -1
objective = "worst"
perturb = { Gamma = [0.8, 1.0], dt = [1.0, 2.0] }  # Gamma x 1.2 at 2 ms diverges

[cost]
tail_window = 0.02
transient_power = 4.0
w_tail = 1.0
w_energy = 0.1
w_transient = 0.1

[optimizer]
learning_rate = 0.05

[validation]
seeds = [10, 11]
duration = 0.05
save_points = 10
min_cost_improvement = -1.0
max_energy_ratio = 100.0

[report]
memory_compare = false
"""

COEF = coefficients((1.0, 0.1, 0.1), (17.0, 1.2e10, 8.5))  # about the parts of the paper gains


def _raw() -> dict:
    return tomllib.loads(CONFIG)


@pytest.fixture(scope="module")
def problem():
    return make_problem(config_from_dict(_raw()))


def _theta(problem) -> dict:
    return {k: jnp.asarray(v) for k, v in problem.theta0.items()}


def test_dt_config_and_batch_layout(problem) -> None:
    assert config_from_dict({**_raw(), "train": {**_raw()["train"], "perturb": {"dt": [1.0, 2.0]}}})
    # Seed major x (Gamma, dt) in C order; dt is no traced multiplier but a split of the batch.
    assert problem.batch_size == 8 and problem.n_groups == 4 and problem.objective == ("worst", 4)
    assert set(problem.multipliers) == {"Gamma"}
    np.testing.assert_array_equal(np.asarray(problem.multipliers["Gamma"]), [0.8, 0.8, 1, 1] * 2)
    split = problem.dt_split
    assert split.factors == (1.0, 2.0) and split.pattern == (0, 1, 0, 1)
    assert [c.n_steps for c in split.cfgs] == [50, 25] and split.cfgs[1].dt == pytest.approx(0.002, rel=1e-15)
    assert split.cfgs[0] == problem.cfg and split.cfgs[1].tail_window == problem.cfg.tail_window
    assert problem.seeds.tolist() == [0, 0, 0, 0, 1, 1, 1, 1]
    plain = {**_raw()["train"], "perturb": {"Gamma": [0.8, 1.0]}}
    assert make_problem(config_from_dict({**_raw(), "train": plain})).dt_split is None


@pytest.mark.parametrize(
    ("factors", "message"),
    [
        ([2.0], r"perturb\.dt must contain 1\.0"),
        ([1.0, 2.0, 2.0], r"perturb\.dt must contain 1\.0 .* no repeats"),
        ([1.0, -2.0], r"perturb\.dt must be a list of factors > 0"),
        ([1.0, "2"], r"perturb\.dt must be a list of factors > 0"),
        ([1.0, 1.5], r"perturb\.dt factor 1\.5 .*\[train\] duration 0\.05 s is 33\.3333 steps, not a whole number"),
        ([1.0, 4.0], r"perturb\.dt factor 4 .*\[validation\] duration 0\.05 s is 12\.5 steps"),
    ],
)
def test_bad_dt_factors_are_one_line_errors(factors, message) -> None:
    raw = _raw()
    raw["train"]["perturb"] = {"dt": factors}
    with pytest.raises(ConfigError, match=message) as err:
        config_from_dict(raw)
    assert "\n" not in str(err.value)


def test_dt_factor_must_keep_the_tail_window_whole() -> None:
    raw = _raw()
    raw["train"]["duration"] = raw["validation"]["duration"] = 0.06
    raw["train"]["perturb"] = {"dt": [1.0, 2.0]}
    raw["cost"]["tail_window"] = 0.025  # 25 steps of 1 ms, 12.5 of 2 ms
    with pytest.raises(ConfigError, match=r"perturb\.dt factor 2 .*\[cost\] tail_window 0\.025 s is 12\.5 steps"):
        config_from_dict(raw)
    raw["cost"]["tail_window"] = 0.024
    assert config_from_dict(raw)["train"]["perturb"] == {"dt": [1.0, 2.0]}


def _separate(problem, theta, coef=COEF):
    """The existing batch cost run once per step (sub-batches of the same seeds and Gamma factors),
    its per-run costs put in the layout seed x (Gamma, dt)."""
    costs = np.empty(problem.batch_size)
    for d, factor in enumerate((1.0, 2.0)):
        rows = np.arange(d, problem.batch_size, 2)  # dt is the last (fastest) factor
        cfg = dt_config(problem.cfg, factor)
        gamma = jnp.asarray(problem.multipliers["Gamma"])[rows]
        args = (theta, problem.params, problem.keys[rows], problem.adjacency[rows], {"Gamma": gamma}, coef)
        _, aux = evaluate(*args, cfg=cfg, spec=problem.spec, chunk=None)
        costs[rows] = np.asarray(aux["cost"])
    return costs


def test_dt_objective_is_the_combination_of_one_batch_per_step(problem) -> None:
    theta = _theta(problem)
    args = _batch(problem, theta, COEF)
    worst, aux = evaluate(*args, **_static(problem, None))
    static = {k: v for k, v in _static(problem, None).items() if k != "objective"}
    mean, aux_mean = evaluate(*args, **static)
    expect = _separate(problem, theta)
    np.testing.assert_allclose(np.asarray(aux["cost"]), expect, rtol=1e-12, atol=0)
    np.testing.assert_allclose(np.asarray(aux_mean["cost"]), expect, rtol=1e-12, atol=0)
    assert float(mean) == pytest.approx(expect.mean(), rel=1e-12)
    assert float(worst) == pytest.approx(expect.reshape(2, 4).max(axis=1).mean(), rel=1e-12)
    by_dt = expect.reshape(2, 2, 2)  # seed, Gamma, dt
    assert np.all(np.abs(by_dt[..., 1] / by_dt[..., 0] - 1) > 1e-4)  # the 2 ms step changes every run's cost
    # The worst case is not that of the nominal step alone (the test tells the dt runs apart).
    assert float(worst) != pytest.approx(by_dt[..., 0].max(axis=1).mean(), rel=1e-6)
    assert int(aux["n_diverged"]) == 0 and np.asarray(aux["metrics"]["e_tail_max"]).shape == (8,)


def test_dt_gradient_is_exact(problem) -> None:
    theta = _theta(problem)
    args = _batch(problem, theta, COEF)
    (v_r, _), g_r = compile_value_and_grad(*args, **_static(problem, problem.chunk))(*args)
    (v_f, _), g_f = compile_value_and_grad(*args, **_static(problem, problem.chunk), mode="forward")(*args)
    assert float(v_f) == pytest.approx(float(v_r), rel=1e-13)
    for name in g_r:
        np.testing.assert_allclose(np.asarray(g_f[name]), np.asarray(g_r[name]), rtol=1e-10, atol=0, err_msg=name)

    def cost(th):
        return float(evaluate(*_batch(problem, th, COEF), **_static(problem, None))[0])

    assert cost(theta) == pytest.approx(float(v_r), rel=1e-13)
    assert_central_differences(cost, theta, g_r)
    assert float(jnp.abs(g_r["k1"]).max()) > 1e-3


def test_dt_tuning_through_the_cli(tmp_path, capsys, problem) -> None:
    path = tmp_path / "dt.toml"
    path.write_text(CONFIG)
    out = tmp_path / "run"
    assert main(["tune", str(path), "--out", str(out)]) == 0
    log = capsys.readouterr().out
    assert "dt x 1 (50 steps) / 2 (25 steps)" in log and "dt x 1 / 2, one sweep each" in log
    history = json.loads((out / "history.json").read_text())
    assert len(history["history"]) == 2 and all(np.isfinite(h["cost"]) for h in history["history"])
    assert history["history"][1]["cost"] != history["history"][0]["cost"]
    val = json.loads((out / "validation.json").read_text())
    assert val["dt_runs"] == [
        {"factor": 1.0, "dt": 0.001, "n_steps": 50},
        {"factor": 2.0, "dt": 0.002, "n_steps": 25},
    ]
    assert (out / "validation" / "paper-dt2").is_dir() and (out / "validation" / "tuned-dt2").is_dir()
    assert val["energy_crosscheck_rel"] < 1e-10  # each sweep ran the step of its cost batch
    factors = [r["factors"] for r in val["robustness"]]
    assert factors == [{"Gamma": g, "dt": d} for g in (1.0, 0.8) for d in (1.0, 2.0)]  # nominal first
    # The robustness entry of the 2 ms step is the cost of the held-out seeds at 2 ms.
    coef = coefficients((1.0, 0.1, 0.1), tuple(history["scales"]))
    keys = seed_keys(np.repeat(val["seeds"], 2))
    gamma = {"Gamma": jnp.asarray([1.0, 0.8, 1.0, 0.8])}
    adjacency = jnp.broadcast_to(problem.params.adjacency, (4,) + problem.params.adjacency.shape)
    _, aux = evaluate(
        _theta(problem),
        problem.params,
        keys,
        adjacency,
        gamma,
        coef,
        cfg=dt_config(problem.cfg, 2.0),
        spec=problem.spec,
        chunk=None,
    )
    at_2ms = float(np.asarray(aux["cost"])[[0, 2]].mean())
    assert val["robustness"][1]["paper"]["cost"] == pytest.approx(at_2ms, rel=1e-12)
    assert val["robustness"][1]["paper"]["cost"] != pytest.approx(val["robustness"][0]["paper"]["cost"], rel=1e-4)
    assert "worst_cost" in val["paired"]
    report = (out / "report.md").read_text()
    assert "| Gamma x 1, dt x 2 |" in report and "step perturbed (`perturb.dt`" in report
    assert "x 2: 0.002 s, 25 steps" in report
