"""Thruster limits (docs/model.md §16) against the independent NumPy reference, their defaults bit for
bit, and their refusals.

float64, the paper scenario, 300 steps at dt = 1e-3, disturbance off: every trajectory
(``tau`` is the applied thrust, ``tau_cmd`` the law's command) matches the reference to 1e-8
relative, and so do ``tau_cmd_peak``, ``sat_frac``, ``tau_peak`` and ``tau_energy``. Their
refusals are tested with the channel's (``tests/test_comm.py``).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_bit_identical_to_paper, rel_err
from reference import reference_actuator_metrics, reference_simulate

import auvjax

N, DT = 300, 1e-3
RTOL = 1e-8

CASES = {
    "saturation": {"actuators": {"tau_max": [800.0, 600.0, 300.0]}},
    "per_follower": {"actuators": {"tau_max": [[900.0, 700.0, 300.0]] * 4 + [[500.0, 500.0, 200.0]]}},
    "rate": {"actuators": {"tau_max": [2000.0, 2000.0, 800.0], "rate_max": 2e5}},
    "lag": {"actuators": {"time_constant": 0.05}},
    "chain": {"actuators": {"tau_max": 1500.0, "rate_max": 5e5, "time_constant": 0.02}},
    "commanded": {"actuators": {"tau_max": 1000.0, "predictor_input": "commanded"}},
    "anti_windup": {"actuators": {"tau_max": [800.0, 600.0, 300.0]}, "anti_windup": {"K_zeta": [5.0, 5.0, 2.0]}},
}


def _scenario(case: str) -> dict:
    sc = auvjax.paper_scenario()
    sc["actuators"] = dict(CASES[case]["actuators"])
    if "anti_windup" in CASES[case]:
        sc["gains"]["anti_windup"] = dict(CASES[case]["anti_windup"])
    return sc


#: Every case for PNDSC with state and output feedback; NDSC (PNDSC's code but for its update
#: law, which anti-windup changes) with saturation and anti-windup.
COMBINATIONS = [(c, "pndsc", fb) for c in CASES for fb in ("state", "output")] + [
    ("saturation", "ndsc", "state"),
    ("anti_windup", "ndsc", "state"),
]


@pytest.mark.parametrize(("case", "law", "feedback"), COMBINATIONS)
def test_actuator_chain_matches_reference(case: str, law: str, feedback: str) -> None:
    sc = _scenario(case)
    ref = reference_simulate(sc, law=law, feedback=feedback, n_steps=N, dt=DT)
    res = auvjax.simulate(
        sc, law=law, feedback=feedback, x64=True, duration=N * DT, dt=DT, save_every=1, disturbance=False
    )
    names = ("eta", "nu", "e", "z1", "f_hat", "tau", "tau_cmd", "nu_hat") + (
        ("eta_hat",) if feedback == "output" else ()
    )
    errors = {k: rel_err(res.records[k], ref[k]) for k in names}
    assert all(v < RTOL for v in errors.values()), errors
    assert np.max(np.abs(ref["tau_cmd"] - ref["tau"])) > 1.0  # the limits really acted
    expected = reference_actuator_metrics(ref, DT)
    for name in ("tau_cmd_peak", "sat_frac", "tau_peak", "tau_energy"):
        np.testing.assert_allclose(res.metrics[name], expected[name], rtol=1e-10, err_msg=name)


def test_unlimited_thrusters_are_bit_identical() -> None:
    """An actuators table of nulls runs the chain of docs/model.md §16 and gives exactly docs/model.md §7-10."""
    sc = auvjax.paper_scenario()
    sc["actuators"] = {"tau_max": None, "rate_max": None, "time_constant": 0.0}
    for plain, limited in assert_bit_identical_to_paper(sc):
        assert type(limited.config.actuator).__name__ == "Thrusters"
        np.testing.assert_array_equal(limited.records["tau_cmd"], plain.records["tau"])
        assert limited.metrics["sat_frac"] == 0.0


def test_batch_over_limits_checks_and_runs() -> None:
    sc = auvjax.apply_overrides(auvjax.paper_scenario(), ["actuators.tau_max=1000"])
    res = auvjax.simulate_batch(sc, {"actuators.tau_max": np.array([200.0, 1000.0, 1e9])}, duration=0.1)
    assert np.all(res.metrics["tau_peak"][0] <= 200.0 + 1e-3) and res.metrics["sat_frac"][2] == 0.0
    assert res.metrics["sat_frac"][0] >= res.metrics["sat_frac"][1] > 0
    with pytest.raises(auvjax.ScenarioError, match=r"actuators\.tau_max must be > 0"):
        auvjax.simulate_batch(sc, {"actuators.tau_max": np.array([0.0, 1.0])}, duration=0.1)
    with pytest.raises(auvjax.ScenarioError, match="needs the thruster limits of docs/model.md §16"):
        auvjax.simulate_batch("paper", {"actuators.tau_max": np.array([1.0, 2.0])}, duration=0.1)
