"""The laws of docs/model.md §17: DSC (no network), MBDSC (the follower's own model) and DOPNDSC
(a distributed hull-target observer whose estimates the followers exchange, + PNDSC).

- every one of them against the independent NumPy reference (tests/reference.py §17) in
  float64, on the paper scenario and on a generated fleet, with and without a delayed and
  event-triggered channel and thruster limits (1e-8 relative on every trajectory);
- the observer's conditions are refused before anything runs: a gain it diverges with (the
  spectral radius of its step, with the largest stable gain named) and a rate limit at or
  below the leaders' peak speed;
- their metrics mean what §17 says (no ``w_dot_l2`` without weights; DSC's NN error is
  ``||f||``; MBDSC's is the disturbance when its model is exact);
- (slow) §17's oracle figures on the paper scenario.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from conftest import rel_err
from reference import reference_simulate

import auvjax
from auvjax.laws.dopndsc import largest_stable_gain, observer_radius

NEW_LAWS = ("dsc", "mbdsc", "dopndsc")
N, DT, RTOL = 300, 1e-3, 1e-8
#: The "hard" conditions: a delayed, periodic, event-triggered channel and the shipped thruster
#: limits with anti-windup; MBDSC with a model error, DOPNDSC rate-limited.
HARD = {
    "comm": {"period_steps": 2, "delay_steps": 3, "max_delay_steps": 3, "trigger": {"c0": 0.01, "c1": 0.1, "c2": 1.0}},
    "actuators": {"tau_max": [540.0, 300.0, 150.0], "rate_max": [1080.0, 600.0, 300.0], "time_constant": 0.1},
}
HARD_GAINS = {"anti_windup": {"K_zeta": 2.0}, "model_error": -0.2, "obs_rate_max": [2.0, 2.0, 1.0]}


def _paper(*assignments: str) -> dict:
    return auvjax.apply_overrides(auvjax.paper_scenario(), list(assignments))


def test_observer_radius_of_the_paper_graph() -> None:
    """docs/model.md §17: the paper graph at c = 20, dt = 1e-3 has rho(G) = 0.9799."""
    sc = auvjax.paper_scenario()
    assert observer_radius(sc["adjacency"], 5, 20.0, 1e-3) == pytest.approx(0.9799, abs=5e-5)
    c_max = largest_stable_gain(sc["adjacency"], 5, 1e-3)
    assert (
        observer_radius(sc["adjacency"], 5, 0.99 * c_max, 1e-3)
        < 1.0
        <= observer_radius(sc["adjacency"], 5, 1.01 * c_max, 1e-3)
    )


@pytest.mark.parametrize(
    ("assignments", "pattern"),
    [
        (
            ["gains.c_obs=100000"],
            (
                r"gains\.c_obs = 100000: DOPNDSC's observer diverges on the scenario's graph \(spectral radius [\d.]+ >= 1 "
                r"at dt = 0\.001\); the largest stable c there is \d+"
            ),
        ),
        (["gains.c_obs=[20, 20, 1e6]"], r"gains\.c_obs = 1e\+06: DOPNDSC's observer diverges"),
        (["gains.obs_rate_max=[2, 0.6, 1]"], r"gains\.obs_rate_max = 0\.6 on the sway \(y\) axis is at or below"),
        (["gains.obs_rate_max=0.05"], r"on the surge \(x\) axis is at or below the leaders' peak speed 0\.1"),
    ],
)
def test_observer_conditions_are_refused_before_running(assignments, pattern) -> None:
    with pytest.raises(auvjax.ScenarioError, match=pattern) as exc:
        auvjax.simulate(_paper(*assignments), law="dopndsc", duration=0.01)
    assert "\n" not in str(exc.value)


def test_a_batch_and_a_switching_mode_are_checked_too() -> None:
    with pytest.raises(auvjax.ScenarioError, match=r"diverges on the scenario's graph"):
        auvjax.simulate_batch("paper", {"c_obs": np.array([20.0, 1e5])}, law="dopndsc", duration=0.01)
    sc = _paper()
    leaders_only = np.zeros((8, 8))
    leaders_only[:5, 5:] = 1.0  # every follower hears the leaders: stable up to c ~ 5000, the paper graph to ~ 1918
    paper_graph, sc["adjacency"] = sc["adjacency"], leaders_only.tolist()
    sc["switching"] = {"modes": [sc["adjacency"], paper_graph], "dwell_s": 1.0, "kind": "periodic"}
    sc["gains"]["c_obs"] = 3000.0
    with pytest.raises(
        auvjax.ScenarioError, match=r"diverges on switching mode 2 .*the largest stable c there is 19\d\d"
    ):
        auvjax.simulate(sc, law="dopndsc", duration=0.01)


def _case(base: str, hard: bool) -> dict:
    sc = copy.deepcopy(auvjax.paper_scenario() if base == "paper" else auvjax.load_scenario(base))
    sc["time"]["tail_window"] = 0.1
    if hard:
        sc.update(copy.deepcopy(HARD))
        sc["gains"].update(copy.deepcopy(HARD_GAINS))
    return sc


@pytest.mark.parametrize("law", NEW_LAWS)
@pytest.mark.parametrize(("base", "hard"), [("paper", False), ("paper", True), ("fleet:12", False), ("fleet:12", True)])
def test_matches_reference(law: str, base: str, hard: bool) -> None:
    """float64, 0.3 s: every trajectory (and DOPNDSC's estimates and target error) to 1e-8."""
    sc = _case(base, hard)
    ref = reference_simulate(sc, law=law, n_steps=N, dt=DT, tail_window=0.1)
    res = auvjax.simulate(sc, law=law, x64=True, duration=N * DT, dt=DT, save_every=1, disturbance=False)
    names = ("eta", "nu", "e", "z1", "f", "f_hat", "tau") + (("nu_hat", "chi") if law == "dopndsc" else ())
    errors = {k: rel_err(res.records[k], ref[k]) for k in names}
    assert all(v < RTOL for v in errors.values()), errors
    assert not res.metrics["diverged"] and ("w_dot_l2" in res.metrics) == (law == "dopndsc")
    if law == "dopndsc":
        assert rel_err(res.metrics["obs_err_target_tail_max"], ref["obs_err_target_tail_max"]) < RTOL
    if hard:  # the conditions acted: limited thrust, messages not sent every step
        assert np.max(np.abs(res.records["tau"][:, :, 0])) <= 540.0 + 1e-9 and res.metrics["msg_rate"] < 1000.0


@pytest.mark.slow
def test_oracle_figures_of_the_paper_scenario() -> None:
    """docs/model.md §17's figures (no disturbance, float64): tail [10, 20] s maxima for PNDSC and
    DOPNDSC; for DSC and MBDSC the error at the end of the run."""
    sc = _paper("time.tail_window=10")
    kw = {"duration": 20.0, "x64": True, "disturbance": False}
    pndsc = auvjax.simulate(sc, **kw).metrics
    assert pndsc["e_tail_max"] == pytest.approx(7.14e-3, rel=2e-3) and pndsc["settle_time"] == pytest.approx(1.156)
    dop = auvjax.simulate(sc, law="dopndsc", **kw).metrics
    assert dop["e_tail_max"] == pytest.approx(1.78e-3, rel=5e-3) and dop["settle_time"] == pytest.approx(1.21, abs=6e-3)
    assert np.max(dop["tau_peak"]) == pytest.approx(2.7e6, rel=0.02)
    limited = auvjax.simulate(_paper("time.tail_window=10", "gains.obs_rate_max=[2, 2, 1]"), law="dopndsc", **kw)
    assert limited.metrics["settle_time"] == pytest.approx(10.5, abs=0.05)
    assert np.max(limited.metrics["tau_peak"]) == pytest.approx(1.1e4, rel=0.05)

    def final_error(law: str, duration: float, *assignments: str) -> float:
        res = auvjax.simulate(_paper(*assignments), law=law, save_every=10, **{**kw, "duration": duration})
        return float(np.linalg.norm(res.records["e"][-1], axis=-1).max())

    assert final_error("dsc", 20.0) == pytest.approx(14e-3, rel=0.04)
    assert final_error("mbdsc", 20.0) == pytest.approx(1.25e-3, rel=0.01)
    assert final_error("mbdsc", 6.0, "gains.model_error=-0.3") == pytest.approx(8.8e-3, rel=0.01)
    assert final_error("mbdsc", 6.0, "gains.model_error=0.1") == pytest.approx(3.8e-3, rel=0.01)
    over = auvjax.simulate(_paper("gains.model_error=0.25"), law="mbdsc", **{**kw, "duration": 1.0}).metrics
    assert over["diverged"] and over["diverged_at"] < 0.3


def test_a_sweep_is_refused_at_load(tmp_path) -> None:
    """The observer's conditions over a sweep's axes are checked when the file is read, not mid-sweep."""
    from auvjax.sweep import SweepError, load_sweep

    (tmp_path / "s.toml").write_text('law = "dopndsc"\nduration = 0.1\n[axes]\nc_obs = [20.0, 1e5]\n')
    with pytest.raises(SweepError, match=r"axes.*gains\.c_obs = 100000: DOPNDSC's observer diverges") as exc:
        load_sweep(tmp_path / "s.toml")
    assert "\n" not in str(exc.value)
    (tmp_path / "s.toml").write_text('law = "pndsc"\nduration = 0.1\n[axes]\nc_obs = [20.0, 40.0]\n')
    with pytest.raises(SweepError, match=r"'c_obs' is a gain of law dopndsc/state only: law pndsc/state ignores it"):
        load_sweep(tmp_path / "s.toml")


def test_a_predictor_start_set_twice_is_refused(tmp_path, capsys) -> None:
    """``--predictor-init nu_d`` with ``initial.predictor_blend`` (which it would ignore) is one line,
    exit 2, from the CLI, a Python batch and a sweep file."""
    from auvjax.cli import main
    from auvjax.sweep import SweepError, load_sweep

    out = tmp_path / "out"
    argv = ["simulate", "--predictor-init", "nu_d", "--set", "initial.predictor_blend=0.5", "--duration", "0.01"]
    assert main([*argv, "--plot", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "would ignore it" in err and not out.exists()
    with pytest.raises(auvjax.ScenarioError, match=r"predictor_init = 'nu_d' \(--predictor-init nu_d\) would ignore"):
        auvjax.simulate_batch(
            "paper", {"initial.predictor_blend": np.array([0.0, 1.0])}, law_options={"predictor_init": "nu_d"}
        )
    (tmp_path / "s.toml").write_text(
        'duration = 0.1\n[set]\n"initial.offset_scale" = 1.0\n[[controllers]]\nlaw = "pndsc"\nfeedback = "state"\n'
        'predictor_init = "nu_d"\n[axes]\n"initial.predictor_blend" = [0.0, 1.0]\n'
    )
    with pytest.raises(SweepError, match=r"would ignore it"):
        load_sweep(tmp_path / "s.toml")
