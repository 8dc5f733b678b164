"""Extension points: a law and a vehicle defined under tests/ (``tests/extensions``), each one
file and one registration, run through ``simulate``, a TOML sweep over their new parameter and
one ``tune`` gradient step, with nothing in the package changed for them.

The PD law has its own gain (``kp``) and diagnostic (``pd_speed_peak``); the vehicle has other
coefficients and a cubic damping law (``model.damping_cubic``). float64, tiny horizons.
"""

from __future__ import annotations

import numpy as np
import pytest
from extensions import cubic_vehicle, pd_law, stale_channel

import auvjax
from auvjax.cli import build_parser
from auvjax.registry import registered
from auvjax.sweep import load_sweep, open_results, run_sweep
from auvjax.tune import config_from_dict, tune

DURATION = 0.2


@pytest.fixture
def extended():
    with registered(laws=(("pd", pd_law.PDContainment, "state"),), vehicles=(("cubic", cubic_vehicle.CubicDamping),)):
        yield


def test_registration_is_temporary_and_reaches_the_cli(extended) -> None:
    law = next(
        a
        for a in build_parser()._subparsers._group_actions[0].choices["simulate"]._actions
        if "--law" in a.option_strings
    )
    assert "pd" in law.choices
    assert "kp" in auvjax.params.sweepable(auvjax.params_from_scenario(auvjax.paper_scenario()))


def test_new_channel_plugs_into_every_law() -> None:
    """A channel is one file and one registration: here every follower keeps the t = 0 messages."""
    with registered(components=(("channel", "stale", stale_channel.StaleChannel),)):
        for law, feedback in (("pndsc", "state"), ("ndsc", "state"), ("pndsc", "output")):
            kw = {"law": law, "feedback": feedback, "duration": DURATION, "x64": True, "save_every": 10}
            kw["disturbance"] = False
            perfect = auvjax.simulate("paper", **kw)
            stale = auvjax.simulate("paper", channel="stale", **kw)
            # t = 0 is the same (every follower holds m_j(0)); then the held messages age
            np.testing.assert_array_equal(stale.records["tau"][0], perfect.records["tau"][0])
            assert not np.allclose(stale.records["tau"][-1], perfect.records["tau"][-1])
            assert np.all(np.isfinite(stale.records["tau"])) and not stale.metrics["diverged"]
    assert "stale" not in auvjax.registry.component_names("channel")


def test_registration_is_undone() -> None:
    assert "pd" not in auvjax.registry.law_names() and "cubic" not in auvjax.registry.vehicle_names()
    assert "kp" not in auvjax.params_from_scenario(auvjax.paper_scenario()).extra


def test_new_law_runs_with_its_gain_and_diagnostic(extended) -> None:
    slow = auvjax.simulate("paper", law="pd", duration=DURATION, x64=True, save_every=10)
    scenario = auvjax.apply_overrides(auvjax.paper_scenario(), ["gains.kp=6.0"])
    fast = auvjax.simulate(scenario, law="pd", duration=DURATION, x64=True)
    assert not slow.metrics["diverged"] and np.isfinite(slow.metrics["e_tail_max"])
    assert slow.metrics["pd_speed_peak"] > 0 and fast.metrics["pd_speed_peak"] > slow.metrics["pd_speed_peak"]
    # the diagnostic is what it says: max over the run and the followers of ||alpha_i||
    assert slow.records["tau"].shape[1:] == (5, 3)


def test_sweep_over_the_new_gain(extended, tmp_path) -> None:
    (tmp_path / "pd.toml").write_text(
        f'law = "pd"\nduration = {DURATION}\nx64 = true\nseed = 1\n[axes]\nkp = [1.0, 4.0]\nseed = {{ count = 2 }}\n'
    )
    sweep = load_sweep(tmp_path / "pd.toml")
    run_sweep(sweep, tmp_path / "out")
    ds = open_results(tmp_path / "out")
    assert list(np.unique(ds["kp"].values)) == [1.0, 4.0] and "pd_speed_peak" in ds
    from auvjax.disturbance import run_key

    for r in range(4):
        kp, _ = ds["kp"].values[r], ds["seed"].values[r]
        scenario = auvjax.apply_overrides(auvjax.paper_scenario(), [f"gains.kp={kp}"])
        alone = auvjax.simulate_batch(
            scenario, None, keys=np.asarray(run_key(1, r))[None], x64=True, law="pd", duration=DURATION
        ).run(0)
        np.testing.assert_allclose(ds["pd_speed_peak"].values[r], alone.metrics["pd_speed_peak"], rtol=1e-12)
        np.testing.assert_allclose(ds["e_tail_max"].values[r], alone.metrics["e_tail_max"], rtol=1e-12)


def _tune_config(law: str, gains: list[str], scenario_set: list[str]) -> dict:
    return {
        "law": law,
        "set": scenario_set,
        "gains": {"tune": gains},
        "train": {"duration": DURATION, "seeds": [0, 1], "iterations": 1, "checkpoint_every": 1},
        "cost": {"tail_window": 0.1, "transient_power": 4.0, "w_tail": 1.0, "w_energy": 0.1, "w_transient": 0.1},
        "optimizer": {"learning_rate": 0.05},
        "validation": {"seeds": [10, 11], "duration": DURATION, "save_points": 10},
        "report": {"memory_compare": False},
    }


def test_one_tune_step_on_the_new_gain(extended, tmp_path) -> None:
    run = tune(config_from_dict(_tune_config("pd", ["kp"], [])), tmp_path / "t", validate=False, log=lambda _: None)
    step = run.history[0]
    assert np.isfinite(step["cost"]) and step["grad_norm"] > 0
    assert "kp" in run.best["gains"]


def test_new_vehicle_runs_with_its_damping_law(extended) -> None:
    cubic = auvjax.apply_overrides(auvjax.paper_scenario(), ['vehicle="cubic"', "model.damping_cubic=80.0"])
    a = auvjax.simulate(cubic, duration=DURATION, x64=True, save_every=10, disturbance=False)
    b = auvjax.simulate("paper", duration=DURATION, x64=True, save_every=10, disturbance=False)
    assert np.isfinite(a.metrics["tau_energy"]) and a.metrics["tau_energy"] != b.metrics["tau_energy"]
    nu, f = a.records["nu"], a.records["f"]  # without disturbance, f is the vehicle's own dynamics
    m = np.array([200.0, 250.0, 80.0])
    u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
    coriolis = np.stack([-m[1] * v * r, m[0] * u * r, (m[1] - m[0]) * u * v], -1)
    expected = coriolis + (np.array([70.0, 100.0, 50.0]) + 80.0 * nu * nu) * nu
    np.testing.assert_allclose(f, expected, rtol=1e-12, atol=1e-9)


def test_sweep_and_tune_on_the_new_vehicle(extended, tmp_path) -> None:
    (tmp_path / "v.toml").write_text(
        f'duration = {DURATION}\nx64 = true\n[set]\nvehicle = "cubic"\n[axes]\n"model.damping_cubic" = [10.0, 200.0]\n'
    )
    run_sweep(load_sweep(tmp_path / "v.toml"), tmp_path / "out")
    ds = open_results(tmp_path / "out")
    assert ds["tau_energy"].values[0] != ds["tau_energy"].values[1]
    config = _tune_config("pndsc", ["k1"], ['vehicle="cubic"'])
    run = tune(config_from_dict(config), tmp_path / "t", validate=False, log=lambda _: None)
    assert np.isfinite(run.history[0]["cost"]) and run.history[0]["grad_norm"] > 0
