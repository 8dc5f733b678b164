"""Gain tuning (``auvjax.tune``): gradients, checkpointing, divergence masking, the loop,
resume, the config and the CLI.

Horizons are short (0.3 s, 300 steps of the paper's dt) and everything is float64 (from
conftest). The tuning runs use the static structure and batch shape of the ``setup`` fixture, so
the compiled gradient and cost are shared between tests (jit and the AOT cache).
"""

from __future__ import annotations

import dataclasses
import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_central_differences

import auvjax
from auvjax.cli import main
from auvjax.params import params_from_scenario, replace_fields
from auvjax.simulation import make_config
from auvjax.tune import ConfigError, config_from_dict, tune
from auvjax.tune.checkpoint import latest_checkpoint
from auvjax.tune.cost import CostSpec, coefficients
from auvjax.tune.gains import apply_theta, gains_from_theta, initial_theta
from auvjax.tune.objective import batch_cost, compile_value_and_grad, evaluate
from auvjax.tune.problem import seed_keys

DURATION = 0.3
TAIL = 0.1
CHUNK = 17  # 300 = 17 * 17 + 11: full chunks and a remainder
GAINS = ("k1", "k2", "xi_gain", "Gamma", "kappa", "gamma_filter")


@pytest.fixture(scope="module")
def setup():
    data = auvjax.paper_scenario()
    cfg = dataclasses.replace(make_config(data, duration=DURATION), tail_window=TAIL)
    spec = CostSpec(tail_window=TAIL, transient_power=4.0)
    params = params_from_scenario(data, jnp.float64)
    theta = {k: jnp.asarray(v) for k, v in initial_theta(params, GAINS, "fleet").items()}
    keys = seed_keys(np.array([0, 7]))
    adjacency = jnp.broadcast_to(params.adjacency, (2,) + params.adjacency.shape)
    coef = coefficients((1.0, 0.3, 0.2), (8.7, 9.6e10, 7.2))
    return cfg, spec, params, theta, keys, adjacency, coef


def _grad(setup, chunk):
    cfg, spec, params, theta, keys, adjacency, coef = setup
    compiled = compile_value_and_grad(theta, params, keys, adjacency, {}, coef, cfg=cfg, spec=spec, chunk=chunk)
    return compiled(theta, params, keys, adjacency, {}, coef)


def test_gradient_matches_central_differences(setup) -> None:
    cfg, spec, params, theta, keys, adjacency, coef = setup
    (value, _), grad = _grad(setup, CHUNK)

    def cost(th):
        return float(evaluate(th, params, keys, adjacency, {}, coef, cfg=cfg, spec=spec, chunk=None)[0])

    assert cost(theta) == pytest.approx(float(value), rel=1e-13)
    assert_central_differences(cost, theta, grad)
    # The test must be able to fail: the gradient is not trivially zero.
    assert float(np.abs(np.asarray(grad["k1"])).max()) > 1e-3


def test_checkpointed_gradient_equals_plain(setup) -> None:
    (v1, aux1), g1 = _grad(setup, CHUNK)
    (v2, aux2), g2 = _grad(setup, None)
    assert float(v1) == pytest.approx(float(v2), rel=1e-14)
    for name in g1:
        np.testing.assert_allclose(np.asarray(g1[name]), np.asarray(g2[name]), rtol=1e-11, atol=0, err_msg=name)
    for a, b in zip(aux1["parts"], aux2["parts"], strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-14)


def test_differentiable_rollout_matches_engine(setup) -> None:
    cfg, spec, params, theta, keys, adjacency, coef = setup
    _, aux = evaluate(theta, params, keys, adjacency, {}, coef, cfg=cfg, spec=spec, chunk=None)
    scenario = auvjax.apply_overrides(auvjax.paper_scenario(), [f"time.tail_window={TAIL}"])
    res = auvjax.simulate_batch(scenario, None, keys=keys, x64=True, duration=DURATION)
    for name in ("tau_energy", "e_tail_max", "e_peak", "nn_err_tail_rms"):
        np.testing.assert_allclose(np.asarray(aux["metrics"][name]), res.metrics[name], rtol=1e-12, err_msg=name)
    np.testing.assert_allclose(np.asarray(aux["parts"].energy), res.metrics["tau_energy"], rtol=1e-12)


def _grad_k2(setup, keys, k2):
    """The gradient program of training (:func:`_grad`) with a ``k2`` multiplier per run: one
    compile (the multipliers are traced) for every call of this test file."""
    cfg, spec, params, theta, _, adjacency, coef = setup
    args = (theta, params, keys, adjacency, {"k2": jnp.asarray(k2)}, coef)
    return compile_value_and_grad(*args, cfg=cfg, spec=spec, chunk=CHUNK)(*args)


def test_diverged_run_is_masked_with_finite_gradient(setup) -> None:
    keys = setup[4]
    # Run 1 has k2 x 1e4: k2 dt / m >> 2, the sampled-data loop blows up within steps.
    (value, aux), grad = _grad_k2(setup, keys, [1.0, 1e4])
    np.testing.assert_array_equal(np.asarray(aux["ok"]), [True, False])
    assert int(aux["n_diverged"]) == 1 and bool(aux["metrics"]["diverged"][1])
    assert np.isnan(aux["metrics"]["e_tail_max"][1]) and np.isfinite(aux["metrics"]["e_tail_max"][0])
    for g in grad.values():
        assert bool(np.all(np.isfinite(np.asarray(g))))
    # The masked mean and its gradient are those of the healthy run alone.
    both0 = jnp.stack([keys[0], keys[0]])
    (v0, aux0), g0 = _grad_k2(setup, both0, [1.0, 1.0])
    assert int(aux0["n_diverged"]) == 0
    assert float(value) == pytest.approx(float(v0), rel=1e-13)
    for name in grad:
        np.testing.assert_allclose(np.asarray(grad[name]), np.asarray(g0[name]), rtol=1e-12, err_msg=name)


def test_parameterisation_round_trip(setup) -> None:
    _, _, params, theta, *_ = setup
    gains = gains_from_theta(theta)
    assert float(gains["kappa"]) == pytest.approx(0.01, rel=1e-14)
    np.testing.assert_allclose(np.asarray(gains["k2"]), [2000.0, 2500.0, 800.0], rtol=1e-14)
    tuned = apply_theta(params, theta)
    np.testing.assert_allclose(np.asarray(tuned.k2), np.asarray(params.gains.k2), rtol=1e-14)
    assert tuned.Gamma.shape == params.gains.Gamma.shape
    with pytest.raises(ValueError, match="share"):
        initial_theta(replace_fields(params, k1=params.gains.k1.at[0, 0].set(4.0)), ["k1"], "fleet")


def _config(**train) -> dict:
    return {
        "train": {"duration": DURATION, "seeds": [0, 1], "iterations": 4, "checkpoint_every": 2, **train},
        "cost": {"tail_window": TAIL, "transient_power": 4.0, "w_tail": 1.0, "w_energy": 0.1, "w_transient": 0.1},
        "optimizer": {"learning_rate": 0.05},
        "validation": {
            "seeds": [10, 11],
            "duration": DURATION,
            "save_points": 30,
            "min_cost_improvement": 0.01,
            "max_energy_ratio": 2.0,
        },
        "report": {"memory_compare": False},
    }


def test_tuning_lowers_cost_and_validates(tmp_path) -> None:
    config = config_from_dict(_config())
    run = tune(config, tmp_path / "run", log=lambda _: None)
    costs = [h["cost"] for h in run.history]
    assert len(costs) == 4 and all(np.isfinite(costs))
    assert run.best["cost"] < 0.97 * costs[0]
    assert costs[-1] < costs[0]
    val = run.validation
    assert set(val["seeds"]).isdisjoint(config["train"]["seeds"])
    assert val["summary"]["tuned"]["cost"]["mean"] < val["summary"]["paper"]["cost"]["mean"]
    assert val["energy_crosscheck_rel"] < 1e-10
    for name in (
        "report.md",
        "validation.json",
        "tune_history.png",
        "tune_validation.png",
        "tuned_gains.json",
        "tuned_scenario.json",
    ):
        assert (tmp_path / "run" / name).is_file(), name
    tuned = auvjax.load_scenario(tmp_path / "run" / "tuned_scenario.json")
    auvjax.validate(tuned)
    assert tuned["gains"]["k1"] == run.best["gains"]["k1"]
    assert "PASS" in (tmp_path / "run" / "report.md").read_text()


def test_resume_continues_exactly(tmp_path) -> None:
    config = config_from_dict(_config(iterations=5))
    whole = tune(config, tmp_path / "a", validate=False, log=lambda _: None)
    part = tune(config, tmp_path / "b", stop_after=3, validate=False, log=lambda _: None)
    assert not part.finished and len(part.history) == 3
    assert latest_checkpoint(tmp_path / "b" / "checkpoints").name == "iter_000003"
    rest = tune(config, tmp_path / "b", resume=True, validate=False, log=lambda _: None)
    assert rest.finished
    strip = lambda hs: [{k: v for k, v in h.items() if k != "wall_s"} for h in hs]
    assert strip(rest.history) == strip(whole.history)  # theta and gains of every iteration, bit for bit
    for name in whole.theta:
        np.testing.assert_array_equal(rest.theta[name], whole.theta[name])
    # A finished folder refuses a fresh start; a changed config refuses to resume.
    with pytest.raises(ConfigError, match="--resume"):
        tune(config, tmp_path / "b", log=lambda _: None)
    with pytest.raises(ConfigError, match="differs"):
        tune(config_from_dict(_config(iterations=6)), tmp_path / "b", resume=True, log=lambda _: None)


def test_few_held_out_seeds_give_no_interval_and_pass_means_what_it_says() -> None:
    """Issue 33: 4 held-out seeds printed "PASS" beside "tuned does not beat paper" (ratio 0.9496
    [0.9496, 0.9496]). Too few seeds give the ratio alone and a verdict on the means, said so; on
    enough seeds a stated improvement needs the interval, so PASS never contradicts the claim."""
    from auvjax.tune.report import _paired_lines
    from auvjax.tune.validate import BASIS_TEXT, beats, paired, paired_line, passes, verdict_basis

    paper = np.random.default_rng(3).uniform(1.0, 2.0, 20)
    few = paired(paper[:4], 0.9496 * paper[:4])
    line = paired_line(few)
    assert "0.9496 on 4 held-out seeds: too few for an interval or a claim either way" in line, line
    assert "[" not in line.split("either way")[0] and "beat" not in line
    assert verdict_basis(few, 0.01) == "means" and "on the means alone" in BASIS_TEXT["means"]
    text = "\n".join(_paired_lines({"paired": {"cost": few}, "tuned_beats_paper": beats(few)}))
    assert "Too few held-out seeds for an interval or a claim" in text and "(no interval)" in text
    assert "[0.9496" not in text
    val = {"min_cost_improvement": 0.01, "max_energy_ratio": 2.0}
    assert passes(0.05, 1.0, 0, val, few)  # the means pass; no interval is asked of 4 seeds
    flat = paired(paper, paper * np.exp(0.05 * (-1.0) ** np.arange(20)))  # a mean log ratio of 0: no claim
    assert verdict_basis(flat, 0.01) == "means and interval" and not beats(flat)
    assert "does not beat paper" in paired_line(flat)
    assert not passes(0.05, 1.0, 0, val, flat)  # a stated improvement the interval does not back: FAIL
    assert passes(0.05, 1.0, 0, val | {"min_cost_improvement": 0.0}, flat)  # none stated: the means
    better = paired(paper, 0.9 * paper)
    assert beats(better) and passes(0.1, 1.0, 0, val, better) and not passes(0.1, 1.0, 1, val, better)


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """One finished, validated tuning run (4 iterations, checkpoints at 2 and 4): the reference of
    the recovery tests below, which damage copies of it."""
    root = tmp_path_factory.mktemp("tuned")
    config = config_from_dict(_config())
    return config, tune(config, root / "run", log=lambda _: None)


def _outputs(out) -> dict[str, bytes]:
    """What a finished run's numbers are, byte for byte (``report.md`` aside: it states timings)."""
    names = ("tuned_gains.json", "tuned_scenario.json", "validation.json")
    history = json.loads((out / "history.json").read_bytes())
    strip = [{k: v for k, v in h.items() if k != "wall_s"} for h in history["history"]]
    return {n: (out / n).read_bytes() for n in names} | {"history": json.dumps([strip, history["final"]]).encode()}


def test_damaged_checkpoint_and_pointer_fall_back_to_the_newest_intact(finished, tmp_path) -> None:
    """A truncated ``arrays.npz`` of the newest checkpoint and a garbage ``latest.json``: ``--resume``
    says so, resumes from the checkpoint before, and ends bit for bit as the uninterrupted run."""
    config, whole = finished
    out = tmp_path / "part"
    tune(config, out, stop_after=3, validate=False, log=lambda _: None)  # checkpoints at 2 and 3
    arrays = out / "checkpoints" / "iter_000003" / "arrays.npz"
    arrays.write_bytes(arrays.read_bytes()[: arrays.stat().st_size // 2])
    (out / "checkpoints" / "latest.json").write_text("{not json")
    lines: list[str] = []
    rest = tune(config, out, resume=True, validate=False, log=lines.append)
    text = "\n".join(lines)
    assert "latest.json is damaged" in text and "iter_000003 has a damaged arrays.npz (BadZipFile)" in text
    assert "resumed from" in text and "iter_000002" in text
    assert rest.finished
    strip = lambda hs: [{k: v for k, v in h.items() if k != "wall_s"} for h in hs]
    assert strip(rest.history) == strip(whole.history)
    for name in whole.theta:
        np.testing.assert_array_equal(rest.theta[name], whole.theta[name])
    assert latest_checkpoint(out / "checkpoints").name == "iter_000004"


def test_every_checkpoint_damaged_is_one_line(finished, tmp_path) -> None:
    config, whole = finished
    out = tmp_path / "run"
    shutil.copytree(whole.out, out)
    for arrays in (out / "checkpoints").glob("iter_*/arrays.npz"):
        arrays.write_bytes(b"")
    with pytest.raises(ConfigError, match="no intact checkpoint .*; run without --resume to start afresh"):
        tune(config, out, resume=True, log=lambda _: None)


def test_finished_folder_rebuilds_what_is_lost(finished, tmp_path) -> None:
    """A finished folder with its gains truncated, its scenario and report deleted, a plot cut
    short, a garbage ``tune.json`` and no ``latest.json``: ``--resume`` rebuilds them from the last checkpoint (its
    validation sweeps are stored), equal byte for byte, and marks the folder complete again."""
    config, whole = finished
    out = tmp_path / "run"
    shutil.copytree(whole.out, out)
    before = _outputs(out)
    gains = out / "tuned_gains.json"
    gains.write_bytes(gains.read_bytes()[:40])
    (out / "tuned_scenario.json").unlink()
    (out / "report.md").unlink()
    png = out / "tune_history.png"
    png.write_bytes(png.read_bytes()[:100])
    (out / "tune.json").write_bytes(b"\x00garbage")
    (out / "checkpoints" / "latest.json").unlink()
    lines: list[str] = []
    run = tune(config, out, resume=True, log=lines.append)
    text = "\n".join(lines)
    assert "already complete" not in text and "rebuilt" in text, text
    assert run.finished and run.validation is not None
    assert _outputs(out) == before
    assert "## Verdict" in (out / "report.md").read_text()
    assert png.read_bytes().endswith(b"IEND\xaeB`\x82")
    assert json.loads((out / "tune.json").read_bytes())["status"] == "complete"
    assert (out / "checkpoints" / "latest.json").is_file()
    lines.clear()
    again = tune(config, out, resume=True, log=lines.append)  # now whole: read, nothing rewritten
    assert "already complete" in "\n".join(lines) and again.best["iteration"] == run.best["iteration"]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"train": {"seeds": [0, 1], "bogus": 1}}, "unknown key"),
        ({"validation": {"seeds": [1, 2]}}, "held out"),
        ({"gains": {"tune": ["k9"]}}, "unknown gain"),
        ({"optimizer": {"name": "nosuch"}}, "not an optax optimizer"),
        ({"cost": {"w_tail": 0.0}}, "at least one"),
    ],
)
def test_config_errors(change, message) -> None:
    raw = {"train": {"seeds": [0, 1]}, "validation": {"seeds": [5]}}
    for section, values in change.items():
        raw[section] = {**raw.get(section, {}), **values}
    with pytest.raises(ConfigError, match=message):
        config_from_dict(raw)


def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[train]\nseeds = [0]\n[validation]\nseeds = [0]\n")
    assert main(["tune", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "held out" in err
    good = tmp_path / "good.toml"
    good.write_text("[train]\nseeds = [0]\n[validation]\nseeds = [3]\n")
    assert main(["tune", str(good), "--out", str(tmp_path / "o"), "--resume"]) == 2
    assert "nothing to resume" in capsys.readouterr().err
    assert main(["tune", str(tmp_path / "missing.toml")]) == 2
    (tmp_path / "syntax.toml").write_text("[train\n")
    assert main(["tune", str(tmp_path / "syntax.toml")]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_shipped_config_is_valid() -> None:
    from conftest import REPO_ROOT

    from auvjax.tune import load_config
    from auvjax.tune.problem import make_problem

    config = load_config(REPO_ROOT / "sweeps" / "tune" / "paper.toml")
    problem = make_problem(config)
    assert set(config["validation"]["seeds"]).isdisjoint(config.pool_seeds())
    assert problem.chunk is not None and problem.chunk**2 <= 2 * problem.cfg.n_steps
    json.dumps(json.loads(config.canonical()))
    # Tuning over distributions: >= 64 fresh seeds per iteration, >= 100 held-out seeds, a stopping rule.
    assert problem.minibatch >= 64 and len(problem.pool) >= 1000 and len(config["validation"]["seeds"]) >= 100
    assert config["stop"]["patience"] > 0 and set(config["stop"]["seeds"]).isdisjoint(config.pool_seeds())
    delay = load_config(REPO_ROOT / "sweeps" / "tune" / "delay.toml")
    assert make_problem(delay).minibatch >= 64 and "comm.delay_steps=200" in delay[""]["set"]


def test_tuning_over_topologies(tmp_path) -> None:
    other = np.zeros((8, 8))  # F1 <- L6, F2 <- L7, F3 <- L8, F4 <- F1, L6, F5 <- F2, F3
    for i, js in {0: [5], 1: [6], 2: [7], 3: [0, 5], 4: [1, 2]}.items():
        other[i, js] = 1.0
    raw = _config(seeds=[0], iterations=2)
    raw["train"]["topologies"] = [auvjax.paper_scenario()["adjacency"], other.tolist()]
    run = tune(config_from_dict(raw), tmp_path / "topo", validate=False, log=lambda _: None)
    assert run.finished and all(np.isfinite(h["cost"]) for h in run.history)
    assert run.history[1]["cost"] < run.history[0]["cost"]
    bad = _config()
    bad["train"]["topologies"] = [np.zeros((8, 8)).tolist()]
    from auvjax.scenario import ScenarioError

    with pytest.raises(ScenarioError, match="Assumption 1|no neighbour"):
        tune(config_from_dict(bad), tmp_path / "bad", log=lambda _: None)


def test_perturbed_batch_layout() -> None:
    from auvjax.tune.problem import make_problem

    raw = _config()
    raw["train"]["perturb"] = {"Gamma": [1.0, 1.5], "k1": [0.8, 1.0]}
    problem = make_problem(config_from_dict(raw))
    assert problem.batch_size == 8
    np.testing.assert_array_equal(problem.seeds, [0, 0, 0, 0, 1, 1, 1, 1])
    np.testing.assert_array_equal(np.asarray(problem.multipliers["Gamma"]), [1, 1, 1.5, 1.5] * 2)
    np.testing.assert_array_equal(np.asarray(problem.multipliers["k1"]), [0.8, 1.0] * 4)
    np.testing.assert_array_equal(np.asarray(problem.keys[0]), np.asarray(problem.keys[3]))
    raw["train"]["perturb"] = {"Gamma": [1.5]}
    with pytest.raises(ConfigError, match="must contain 1.0"):
        config_from_dict(raw)


@pytest.mark.slow
def test_checkpointed_memory_grows_sublinearly() -> None:
    from auvjax.tune.diffrollout import default_chunk
    from auvjax.tune.memory import grad_memory

    small, large = 1000, 16000
    ck = [grad_memory(n, default_chunk(n))["temp_bytes"] for n in (small, large)]
    plain = [grad_memory(n, None)["temp_bytes"] for n in (small, large)]
    assert plain[1] / plain[0] > 12  # linear: ~16x
    assert ck[1] / ck[0] < 6  # ~sqrt: ~4x
    assert ck[1] < plain[1] / 20


# -- thruster limits (docs/model.md §16): the thrust_limited scenario, anti-windup on, K_zeta tuned -----

AW_ON = 'gains.anti_windup={"K_zeta": 2, "on": 1}'
K_ZETA = "gains.anti_windup.K_zeta"


def _limited_config(smooth: bool) -> dict:
    raw = _config(iterations=2)
    raw["scenario"] = "thrust_limited"
    raw["set"] = [AW_ON]
    raw["train"]["smooth_limits"] = smooth
    raw["gains"] = {"tune": ["k1", "k2", "Gamma", K_ZETA]}
    return raw


def test_tuning_under_thruster_limits(tmp_path) -> None:
    from auvjax.thrusters import Thrusters
    from auvjax.tune.problem import make_problem
    from auvjax.tune.smooth import SmoothThrusters

    config = config_from_dict(_limited_config(smooth=True))
    assert config[""]["scenario"] == "thrust_limited"  # a shipped name stays a name (not a path)
    run = tune(config, tmp_path / "run", log=lambda _: None)
    assert run.finished and all(np.isfinite(h["cost"]) and h["n_diverged"] == 0 for h in run.history)
    assert run.history[1]["cost"] != run.history[0]["cost"]
    # Validation runs the exact limits for both gain sets, and they saturate.
    val = run.validation
    for label in ("paper", "tuned"):
        assert val["summary"][label]["sat_frac"]["mean"] > 0.5, label
    report = (tmp_path / "run" / "report.md").read_text()
    assert (
        "Thruster limits (docs/model.md §16) on" in report and "smooth surrogate" in report and "| sat_frac |" in report
    )
    tuned = auvjax.load_scenario(tmp_path / "run" / "tuned_scenario.json")
    auvjax.validate(tuned)
    assert tuned["gains"]["anti_windup"]["K_zeta"] == run.best["gains"][K_ZETA]
    assert tuned["actuators"]["tau_max"] == [540.0, 300.0, 150.0]

    # The gradient through the limits (saturation, rate limit, lag, anti-windup), exact and smoothed:
    # finite, nonzero for every tuned gain while every run saturates; the exact one is central
    # differences' (the validation compiled the exact cost for this batch).
    exact = make_problem(config_from_dict(_limited_config(smooth=False)))
    smooth = make_problem(config)
    assert type(exact.cfg.actuator) is Thrusters and isinstance(smooth.cfg.actuator, SmoothThrusters)
    coef = coefficients((1.0, 0.1, 0.1), tuple(run.scales))
    theta = {k: jnp.asarray(v) for k, v in exact.theta0.items()}
    grads = {}
    for name, problem in (("exact", exact), ("smooth", smooth)):
        args = (theta, problem.params, problem.keys, problem.adjacency, problem.multipliers, coef)
        static = {"cfg": problem.cfg, "spec": problem.spec, "chunk": problem.chunk}
        (value, aux), grads[name] = compile_value_and_grad(*args, **static)(*args)
        assert np.isfinite(float(value)) and int(aux["n_diverged"]) == 0
        assert np.all(np.asarray(aux["metrics"]["sat_frac"]) == 1.0), name  # saturated at every step
        for gain, g in grads[name].items():
            g = np.asarray(g)
            assert np.all(np.isfinite(g)) and np.any(g != 0.0), (name, gain, g)

    def cost(th):
        args = (th, exact.params, exact.keys, exact.adjacency, exact.multipliers, coef)
        return float(evaluate(*args, cfg=exact.cfg, spec=exact.spec, chunk=None)[0])

    h = 1e-6  # agree to ~1e-4 (Gamma) and ~1e-6 (k1, K_zeta) on this batch
    for gain in ("k1", "Gamma", K_ZETA):
        up, down = dict(theta), dict(theta)
        up[gain], down[gain] = theta[gain] + h, theta[gain] - h
        fd = (cost(up) - cost(down)) / (2 * h)
        g = float(jnp.sum(grads["exact"][gain]))
        assert abs(g - fd) <= 1e-3 * abs(fd), (gain, g, fd)


def test_thruster_limit_options_are_checked() -> None:
    from auvjax.tune.problem import make_problem
    from auvjax.tune.smooth import soft_clip

    raw = _config()
    raw["train"]["smooth_limits"] = True
    with pytest.raises(ConfigError, match="smooth_limits"):
        make_problem(config_from_dict(raw))  # the paper scenario has no limits
    raw = _config()
    raw["gains"] = {"tune": ["k1", K_ZETA]}
    for scenario, sets in (
        ("paper", []),
        ("thrust_limited", []),
        ("thrust_limited", [AW_ON.replace('"on": 1', '"on": 0')]),
    ):
        with pytest.raises(ConfigError, match="anti-windup on"):
            make_problem(config_from_dict({**raw, "scenario": scenario, "set": sets}))
    raw["train"]["smooth_limits"] = 1
    with pytest.raises(ConfigError, match="smooth_limits must be true or false"):
        config_from_dict(raw)
    # The key is left out of the canonical text at its default: folders of older runs still resume.
    assert "smooth_limits" not in json.loads(config_from_dict(_config()).canonical())["train"]
    x = jnp.asarray([-1e6, -10.0, 0.0, 1.0, 1e6])
    np.testing.assert_array_equal(np.asarray(soft_clip(x, jnp.inf)), np.asarray(x))
    y = np.asarray(soft_clip(x, jnp.asarray(100.0)))
    assert np.all(np.abs(y) <= 100.0) and y[3] == pytest.approx(1.0, rel=1e-4)
    g = jax.grad(lambda v: soft_clip(v, jnp.asarray([jnp.inf, 5.0])).sum())(jnp.asarray([3.0, 3.0]))
    assert np.all(np.isfinite(np.asarray(g))) and float(g[0]) == 1.0


def test_saturated_config_is_valid() -> None:
    from conftest import REPO_ROOT

    from auvjax.tune import load_config
    from auvjax.tune.problem import make_problem
    from auvjax.tune.smooth import SmoothThrusters

    config = load_config(REPO_ROOT / "sweeps" / "tune" / "saturated.toml")
    assert config[""]["scenario"] == "thrust_limited"
    problem = make_problem(config)  # checked, not run
    assert isinstance(problem.cfg.actuator, SmoothThrusters) and problem.cfg.actuator.anti_windup
    assert K_ZETA in problem.theta0
    assert set(config["validation"]["seeds"]).isdisjoint(config.pool_seeds())
    assert problem.chunk is not None and problem.chunk**2 <= 2 * problem.cfg.n_steps
    json.dumps(json.loads(config.canonical()))


# Last in the file: it clears JAX's caches (no later test may reuse a trace made with the lowered width).
@pytest.mark.skipif(jax.default_backend() != "cpu", reason="the rematerialised steps are a CPU form")
def test_rematerialised_steps_give_the_stored_gradient(setup, monkeypatch) -> None:
    """Chunks of ``core.REMAT_WIDTH`` runs or more recompute each step in the backward pass
    (from its stored carry and ``dead`` flag) instead of storing its intermediates: the same
    value and gradient, a diverged run still masked with finite cotangents. The width is
    lowered to 1 here so that the 2-run batch takes that path; healthy, and with one run diverging.

    The stored gradient is that of training (:func:`_grad`, :func:`_grad_k2`: the 2-run batch
    is under the default width, so its steps are not rematerialised), compiled once for the
    file; the rematerialised one is traced afresh and compiled with the same options."""
    from auvjax import core
    from auvjax.engine import _compiler_options
    from auvjax.tune.objective import _reverse_value_and_grad

    cfg, spec, params, theta, keys, adjacency, coef = setup
    static = {"cfg": cfg, "spec": spec, "chunk": CHUNK}
    cases = {"healthy": {}, "one run diverges": {"k2": jnp.array([1.0, 1e4])}}
    assert core.REMAT_WIDTH > keys.shape[0]  # the stored gradient's steps are not rematerialised
    stored = {"healthy": _grad(setup, CHUNK), "one run diverges": _grad_k2(setup, keys, [1.0, 1e4])}

    def marks(jaxpr) -> tuple[int, int]:
        text = str(jaxpr)
        return text.count("name=dead"), text.count("SaveOnlyTheseNames")

    marks1 = {
        case: marks(
            jax.make_jaxpr(lambda *a: _reverse_value_and_grad(*a, **static))(theta, params, keys, adjacency, m, coef)
        )
        for case, m in cases.items()
    }
    try:
        jax.clear_caches()  # traced afresh (the engine's jit would reuse its trace)
        monkeypatch.setattr(core, "REMAT_WIDTH", 1)
        remat = {}
        for case, m in cases.items():
            f = jax.value_and_grad(lambda *a, **k: batch_cost(*a, **k), has_aux=True)
            jitted = jax.jit(f, static_argnames=("cfg", "spec", "chunk"), compiler_options=_compiler_options())
            traced = jitted.trace(theta, params, keys, adjacency, m, coef, **static)
            remat[case] = (traced.lower().compile()(theta, params, keys, adjacency, m, coef), marks(traced.jaxpr))
    finally:
        jax.clear_caches()  # no later test reuses a trace made with the lowered width
    for case, m in cases.items():
        diverge = bool(m)
        (v1, _), g1 = stored[case]
        ((v2, aux2), g2), marks2 = remat[case]
        assert marks1[case] == (0, 0) and min(marks2) > 0, case  # the second call rematerialised its steps
        np.testing.assert_array_equal(np.asarray(aux2["ok"]), [True, not diverge])
        assert float(v2) == pytest.approx(float(v1), rel=1e-14), case
        for name in g1:
            assert bool(np.all(np.isfinite(np.asarray(g2[name])))), (case, name)
            np.testing.assert_allclose(
                np.asarray(g2[name]), np.asarray(g1[name]), rtol=1e-12, atol=0, err_msg=f"{case}: {name}"
            )
        assert float(np.abs(np.asarray(g2["k1"])).max()) > 1e-3, case
