"""The random initial-state family and the predictor start (auvjax.initial): reproducible per
seed, within its bounds, the default bit for bit unchanged; the laws study's profile reducer."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import auvjax
from auvjax.core import init_state, run_graph
from auvjax.disturbance import run_key
from auvjax.layout import mix
from auvjax.leaders import leader_states
from auvjax.params import params_from_scenario
from auvjax.scenario import ScenarioError, apply_overrides, paper_scenario, validate
from auvjax.simulation import simulate_batch

RANDOM = [
    "initial.random.position_radius=2.0",
    "initial.random.heading=0.3",
    "initial.random.velocity=[0.5,0.2,0.1]",
]


def _scenario(*sets: str) -> dict:
    return apply_overrides(paper_scenario(), list(sets))


#: Every initial state is drawn for this many keys (one compiled program per scenario kind);
#: a test that wants ``n`` of them takes the first ``n`` (run ``i`` is row ``i`` of the vmap).
K = 1000


@partial(jax.jit, static_argnums=0)
def _init_states(cfg, params, seed):
    """``init_state`` for the keys ``run_key(seed, i)``, ``i < K``, and the hull target at ``t = 0``."""
    keys = jax.vmap(run_key)(jnp.full(K, seed, jnp.uint32), jnp.arange(K, dtype=jnp.uint32))
    states = jax.vmap(lambda k: init_state(cfg, params, k))(keys)
    pos, _ = leader_states(jnp.zeros((), jnp.float64), params.leader_offsets)
    return states, mix(run_graph(params).hull_weights, pos)


def _states(data: dict, n: int, seed: int = 0):
    """``init_state`` of ``data`` for the keys ``run_key(seed, i)``, ``i < n``, and the hull target."""
    assert n <= K
    cfg = auvjax.make_config(data, duration=0.01)
    states, target = _init_states(cfg, params_from_scenario(data, jnp.float64), jnp.uint32(seed))
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[:n], states), np.asarray(target)


def _start(data: dict, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(eta(0), nu(0), hull target)`` for the keys ``run_key(seed, i)``, ``i < n``, ``(n, M, 3)``, from ``init_state``."""
    states, target = _states(data, n, seed)
    return states.eta, states.nu, target


def test_default_unchanged_bit_for_bit() -> None:
    base = paper_scenario()
    named = _scenario("initial.offset_scale=1.0", "initial.predictor_blend=0.0", "initial.random.position_radius=0")
    seeds = np.arange(3)
    a = simulate_batch(base, seeds=seeds, duration=0.05).metrics
    b = simulate_batch(named, seeds=seeds, duration=0.05).metrics
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)
    eta, nu, _ = _start(named, 3)
    np.testing.assert_array_equal(eta, np.broadcast_to(np.asarray(base["initial"]["eta"]), eta.shape))
    np.testing.assert_array_equal(nu, np.broadcast_to(np.asarray(base["initial"]["nu"]), nu.shape))
    assert params_from_scenario(base).initial == ()  # nothing named: nothing drawn


def test_reproducible_per_seed_and_batch_equals_per_run() -> None:
    data = _scenario(*RANDOM)
    e1, n1, _ = _start(data, 4)
    e2, n2, _ = _start(data, 4)
    np.testing.assert_array_equal(e1, e2)
    np.testing.assert_array_equal(n1, n2)
    assert not np.allclose(e1[0], e1[1])  # another seed, another state
    e3, _, _ = _start(data, 4, seed=7)
    assert not np.allclose(e1, e3)
    # the batch-minor engine draws the same state as the per-run init (float64, first record)
    with jax.enable_x64(True):
        rec = simulate_batch(data, seeds=np.arange(4), duration=0.002, save_every=1, x64=True).records
    np.testing.assert_allclose(np.asarray(rec["eta"])[:, 0], e1, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(rec["nu"])[:, 0], n1, rtol=0, atol=1e-12)


def test_within_bounds_and_uniform() -> None:
    r, h, v = 2.0, 0.3, np.array([0.5, 0.2, 0.1])
    data = _scenario(*RANDOM)
    eta, nu, _ = _start(data, 1000)
    eta0, nu0 = np.asarray(data["initial"]["eta"]), np.asarray(data["initial"]["nu"])
    d = eta - eta0
    rho = np.hypot(d[..., 0], d[..., 1])
    assert rho.max() <= r and np.abs(d[..., 2]).max() <= h
    assert np.all(np.abs(nu - nu0) <= v)
    # uniform in the disc: E rho^2 = r^2 / 2; heading and velocities uniform: E x^2 = b^2 / 3
    assert abs(np.mean(rho**2) / (r * r / 2) - 1) < 0.05
    assert abs(np.mean(d[..., 2] ** 2) / (h * h / 3) - 1) < 0.05
    np.testing.assert_allclose(np.mean((nu - nu0) ** 2, axis=(0, 1)) / (v * v / 3), 1, atol=0.06)
    assert rho.max() > 0.95 * r and np.abs(d[..., 2]).max() > 0.95 * h  # the bounds are reached


@pytest.mark.parametrize("scale", [0.0, 0.5, 2.0])
def test_offset_scale_scales_the_initial_containment_error(scale: float) -> None:
    data = _scenario(f"initial.offset_scale={scale}")
    eta, _, target = _start(data, 2)
    e0 = np.asarray(data["initial"]["eta"]) - target
    np.testing.assert_allclose(eta - target, np.broadcast_to(scale * e0, eta.shape), atol=1e-12)


def test_predictor_blend() -> None:
    base = _scenario("initial.predictor_blend=1.0")
    a = simulate_batch(base, seeds=np.arange(2), duration=0.03).metrics
    b = simulate_batch(paper_scenario(), seeds=np.arange(2), duration=0.03, law_options={"predictor_init": "nu_d"})
    for k in a:  # blend 1 is predictor_init = "nu_d", bit for bit
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b.metrics[k]), err_msg=k)
    data = _scenario("initial.predictor_blend=0.25")
    states, _ = _states(data, 1)  # run_key(0, 0)
    nu = np.asarray(data["initial"]["nu"], float)
    np.testing.assert_allclose(states.ctrl.nu_hat[0], 0.75 * nu + 0.25 * states.ctrl.nu_d[0], atol=1e-12)


def test_bad_values_in_one_message() -> None:
    data = _scenario("initial.random.heading=9", "initial.predictor_blend=2", "initial.offset_scale=-1")
    data["initial"]["random"]["typo"] = 1
    with pytest.raises(ScenarioError) as info:
        validate(data)
    msg = str(info.value)
    for part in ("initial.random.heading", "initial.predictor_blend", "initial.offset_scale", "typo"):
        assert part in msg
    assert "\n" not in msg


def test_sweep_axes() -> None:
    from auvjax.sweep import SweepError, sweep_from_dict

    d = {
        "name": "x",
        "duration": 0.1,
        "set": {"initial.random.position_radius": 1.0},
        "axes": {"initial.offset_scale": [0.5, 2.0], "initial.predictor_blend": [0, 1], "seed": {"count": 2}},
    }
    assert sweep_from_dict(d).n_runs == 8
    with pytest.raises(SweepError, match=r"initial.predictor_blend must lie in \[0, 1\]"):
        sweep_from_dict({**d, "axes": {"initial.predictor_blend": [1.5]}})
    with pytest.raises(SweepError, match="random initial state is off"):
        sweep_from_dict({**d, "set": {}})


def test_nn_error_profile_matches_every_step_records() -> None:
    from auvjax.study.laws import NNErrorProfile, profile_starts

    data = paper_scenario()
    res = simulate_batch(data, seeds=np.arange(2), duration=0.25, save_every=1, reducers=(NNErrorProfile(),))
    rec = res.records
    err = np.sqrt(np.sum((np.asarray(rec["f_hat"]) - np.asarray(rec["f"])) ** 2, axis=-1)).max(-1)  # (B, T)
    starts = profile_starts(250)
    assert starts[0] == 0 and starts[1] == 1 and starts[-1] < 250
    bins = np.searchsorted(starts, np.arange(250), side="right") - 1
    want = np.stack([[err[b, bins == j].max() for j in range(starts.size)] for b in range(2)])
    np.testing.assert_allclose(np.asarray(res.metrics["nn_err_profile"]), want, rtol=1e-6)


def test_laws_study_file_loads() -> None:
    from pathlib import Path

    from auvjax.study.config import StudyError
    from auvjax.study.stress import load_stress, stress_from_dict

    root = Path(__file__).resolve().parents[1]
    st = load_stress(root / "sweeps/study/laws.toml", "laws")
    assert st.seeds >= 100 and {"scale", "Gamma", "k1", "predictor", "delay", "thrust"} <= set(st.stresses)
    assert "nn_err_max_after_100ms" in st.report_metrics
    bad = {"study": "laws", "stress": {"s": {"axis": "k1", "values": [1, 2]}}}
    with pytest.raises(StudyError, match="time.transient_deltas"):
        stress_from_dict(bad, "laws")


@pytest.mark.slow
def test_laws_study_end_to_end(tmp_path, capsys) -> None:
    import json

    from auvjax.cli import main

    path = tmp_path / "laws.toml"
    path.write_text(
        'kind = "study"\nstudy = "laws"\nduration = 0.06\nseeds = 3\n'
        "[set]\ntime.transient_end = 0.05\ntime.transient_deltas = [0.01]\n"
        "initial.random = { position_radius = 1.0 }\n"
        '[stress.scale]\naxis = "initial.offset_scale"\nvalues = [0.5, 1.0]\n'
        '[stress.predictor]\naxis = "initial.predictor_blend"\nvalues = [0.0, 1.0]\n'
        "[stats]\nn_boot = 200\n"
    )
    out = tmp_path / "out"
    assert main(["study", "laws", str(path), "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    assert report.splitlines()[2] == "## The paper's claim against measurement"
    assert "nn_err_max_after_10ms" in report and "Crossover" in report
    summary = json.loads((out / "summary.json").read_text())
    ratio = summary["stresses"]["scale"]["ratios"]["nn_err_transient_max"][1]
    assert ratio["ratio"] > 1  # NDSC's update at t = 0 dominates the whole-window maximum
    capsys.readouterr()
    assert main(["study", "laws", str(path), "--out", str(out)]) == 0
    assert "already complete" in capsys.readouterr().out


def test_batch_values_out_of_bounds_are_refused() -> None:
    from auvjax.params import batch_params

    params = params_from_scenario(_scenario("initial.offset_scale=1"))
    with pytest.raises(ValueError, match=r"initial.random.heading must lie in \[0, π\]"):
        batch_params(params, {"initial.random.heading": np.array([0.1, 4.0])})
    _, axes, n = batch_params(params, {"initial.predictor_blend": np.array([0.0, 0.5, 1.0])})
    assert n == 3 and axes.initial.predictor_blend == 0
