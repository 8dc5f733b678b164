"""Extension points: a law and a vehicle defined under tests/ (``tests/extensions``), each one
file and one registration, run through ``simulate``, a TOML sweep over their new parameter and
one ``tune`` gradient step, with nothing in the package changed for them.

The PD law has its own gain (``kp``) and diagnostic (``pd_speed_peak``) and no NN outputs;
the observer law's followers exchange their estimates instead of their states (a message
pytree of its own, through the perfect and the acoustic channel); a law written to the
protocol of auvjax 0.2.0 (a bare velocity message, no ``thrust``) still runs; the vehicle has
other coefficients and a cubic damping law (``model.damping_cubic``). float64, tiny horizons.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from extensions import cubic_vehicle, observer_law, pd_law, stale_channel

import auvjax
from auvjax.cli import build_parser
from auvjax.laws import LawOutput
from auvjax.laws._common import surface_error, virtual_control
from auvjax.registry import Diagnostic, registered
from auvjax.sweep import load_sweep, open_results, run_sweep
from auvjax.tune import config_from_dict, tune
from auvjax.vehicle import rotate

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
    # no NN outputs: no NN-error metrics, stored or expected (a rerun finds every chunk intact)
    assert "nn_err_transient_max" not in ds and "w_dot_l2" not in ds and "e_tail_max" in ds
    assert run_sweep(sweep, tmp_path / "out").chunks_run == 0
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


@dataclasses.dataclass(frozen=True)
class HeldCheck(observer_law.ObserverPD):
    """The observer law, reporting how far the channel's held copies weighted by ``a_ij`` are from its sums."""

    name = "held_check"
    DIAGNOSTICS = (Diagnostic("held_gap", "max"),)

    def step(self, params, graph, ctrl, eta, nu, neighbours, k, dt, thrust=None):
        tau, new, out = super().step(params, graph, ctrl, eta, nu, neighbours, k, dt, thrust)
        gap = jnp.zeros(eta.shape[:1] + eta.shape[2:], eta.dtype)
        for held, total in zip(neighbours.held, neighbours.ff):  # leaf by leaf: chi, then w
            weighted = jnp.sum(graph.a_ff[:, :, None] * held, axis=1)
            gap = jnp.maximum(gap, jnp.max(jnp.abs(weighted - total), axis=1))
        return tau, new, out._replace(diagnostics={"held_gap": gap})


def test_a_law_may_send_its_neighbours_its_estimates() -> None:
    """Messages are the law's pytree: the observer's ``(chi, w)`` pass the perfect and the acoustic
    channel (the latter with no delay gives the former bit for bit), the held copies come with the
    sums, the followers settle into the hull, and a law without NN outputs has no NN metrics."""
    paper = auvjax.paper_scenario()
    scenarios = {
        "perfect": paper,
        "zero": auvjax.apply_overrides(paper, ["comm.period_steps=1", "comm.delay_steps=0"]),
        "delayed": auvjax.apply_overrides(paper, ["comm.delay_steps=3", "comm.max_delay_steps=3"]),
    }
    with registered(laws=(("held_check", HeldCheck, "state"),)):
        kw = {"law": "held_check", "duration": 3.0, "x64": True, "disturbance": False, "save_every": 500}
        res = {name: auvjax.simulate(sc, **kw) for name, sc in scenarios.items()}
    perfect = res["perfect"]
    assert perfect.metrics["settle_time"] < 2.0 and not perfect.metrics["diverged"]
    for name in ("nn_err_transient_max", "nn_err_tail_rms", "w_dot_l2"):
        assert name not in perfect.metrics
    assert "f_hat" not in perfect.records and "tau" in perfect.records
    for k, v in perfect.records.items():
        np.testing.assert_array_equal(res["zero"].records[k], v, err_msg=k)
    assert res["delayed"].metrics["tau_energy"] != perfect.metrics["tau_energy"]
    assert res["delayed"].metrics["settle_time"] < 2.5
    for r in res.values():
        assert r.metrics["held_gap"] < 1e-9


@dataclasses.dataclass(frozen=True)
class LegacyPD:
    """The PD law as written for auvjax 0.2.0: a bare velocity message, a step without
    ``thrust``, zeros for the NN outputs it has not (and no ``NN_OUTPUTS``)."""

    buffer_capacity: int = 1
    name = "legacy_pd"
    feedback = "state"
    observes = False
    PARAMS = pd_law.PDContainment.PARAMS

    def message(self, ctrl, eta, nu):
        return rotate(eta[:, 2], nu, axis=1)

    def init(self, params, graph, eta, nu, view):
        return ()

    def step(self, params, graph, ctrl, eta, nu, neighbours, k, dt):
        z1 = surface_error(graph, eta, neighbours)
        alpha = virtual_control(params.gains.extra["kp"], graph, eta[:, 2], z1, neighbours)
        zero = jnp.zeros(eta.shape[2:], eta.dtype)
        return -params.gains.k2 * (nu - alpha), ctrl, LawOutput(jnp.zeros_like(nu), nu, None, z1, zero)


def test_thrust_is_part_of_the_protocol_and_old_laws_still_run() -> None:
    """On the thrust-limited scenario the PD law (``thrust=None`` in its step) and the same law
    written to the old protocol give the same controls; the old one reports its zero NN outputs."""
    laws = (("pd", pd_law.PDContainment, "state"), ("legacy_pd", LegacyPD, "state"))
    with registered(laws=laws):
        kw = {"duration": 0.05, "x64": True, "save_every": 10}
        new = auvjax.simulate("thrust_limited", law="pd", **kw)
        old = auvjax.simulate("thrust_limited", law="legacy_pd", **kw)
    np.testing.assert_array_equal(new.records["tau"], old.records["tau"])
    assert "sat_frac" in new.metrics and "w_dot_l2" not in new.metrics and old.metrics["w_dot_l2"] == 0.0


def test_nn_outputs_that_disagree_with_the_declaration_are_refused() -> None:
    @dataclasses.dataclass(frozen=True)
    class Liar(LegacyPD):
        name = "liar"
        NN_OUTPUTS = ()

    with registered(laws=(("liar", Liar, "state"),)), pytest.raises(ValueError, match=r"law 'liar' returns the NN"):
        auvjax.simulate("paper", law="liar", duration=0.01)


def test_a_gain_belongs_to_the_laws_that_declare_it(extended, tmp_path) -> None:
    """A sweep axis or a tuned gain that the chosen law ignores (another law's ``PARAMS``) is refused
    in one line before anything runs: its runs would all be the same."""
    from auvjax.sweep import SweepError
    from auvjax.tune.config import ConfigError

    for head in (
        'law = "pndsc"',
        '[[controllers]]\nlaw = "pd"\nfeedback = "state"\n[[controllers]]\nlaw = "ndsc"\nfeedback = "state"',
    ):
        (tmp_path / "s.toml").write_text(f"duration = 0.1\n{head}\n[axes]\nkp = [1.0, 4.0]\n")
        with pytest.raises(
            SweepError, match=r"axes\.kp.*'kp' is a gain of law pd/state only: law \w+/state ignores it"
        ) as exc:
            load_sweep(tmp_path / "s.toml")
        assert "\n" not in str(exc.value)
    with pytest.raises(
        ConfigError, match=r"\[gains\] tune: 'kp' is a gain of law pd/state only: law pndsc/state ignores it"
    ):
        config_from_dict(_tune_config("pndsc", ["kp"], []))
