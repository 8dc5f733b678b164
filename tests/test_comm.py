"""The communication channel (docs/model.md §15) against the independent NumPy reference, its defaults
bit for bit, its loss statistics, and its independence from the disturbance.

float64, the paper scenario, 300 steps at dt = 1e-3, disturbance off for the reference runs.
Every trajectory matches the reference to 1e-8 relative; the channel's metrics and the age
of every held message match it exactly (they are counts and whole steps).
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_bit_identical_to_paper, rel_err
from reference import reference_comm_metrics, reference_simulate

import auvjax
from auvjax.comm import STREAM
from auvjax.core import init_state, run_graph, step
from auvjax.disturbance import run_key, stream_uniforms

N, DT = 300, 1e-3
M, NN = 5, 8
RTOL = 1e-8
COMM_METRICS = ("msg_rate", "delivered_frac", "info_age_max", "min_inter_event", "mode_switches", "delay_clipped")


def _leaders_only() -> list:
    """A second topology: every follower hears the three leaders (H = 1/3 each)."""
    a = np.zeros((NN, NN))
    a[:M, M:] = 1.0
    return a.tolist()


def _delays() -> list:
    rng = np.random.default_rng(3)
    return rng.integers(0, 9, size=(NN, NN)).tolist()


CASES = {
    "delay": {"comm": {"delay_steps": _delays(), "max_delay_steps": 8}},
    "period": {"comm": {"period_steps": [1, 2, 3, 4, 5, 3, 7, 2], "delay_steps": 3, "max_delay_steps": 3}},
    "trigger": {"comm": {"period_steps": 2, "trigger": {"c0": 0.3, "c1": 1.0, "c2": 20.0}}},
    "acoustic": {
        "comm": {"acoustic": {"sound_speed": 1500.0, "base_delay_s": 0.0025}, "max_delay_steps": 30, "period_steps": 4}
    },
    "acoustic_clipped": {
        "comm": {"acoustic": {"sound_speed": 1500.0, "base_delay_s": 0.0025}, "max_delay_steps": 12, "period_steps": 3}
    },
    "switching": {
        "switching": {"modes": None, "dwell_s": [0.03, 0.02], "kind": "periodic"},
        "comm": {"delay_steps": 2, "max_delay_steps": 2},
    },
}


def _scenario(case: str) -> dict:
    sc = auvjax.paper_scenario()
    for key, table in CASES[case].items():
        table = dict(table)
        if key == "switching":
            table["modes"] = [sc["adjacency"], _leaders_only()]
        sc[key] = table
    return sc


def _engine(sc: dict, law: str, feedback: str, seed: int = 0, disturbance: bool = False) -> auvjax.Result:
    return auvjax.simulate(
        sc,
        law=law,
        feedback=feedback,
        x64=True,
        duration=N * DT,
        dt=DT,
        save_every=1,
        disturbance=disturbance,
        seed=seed,
    )


def _check(res: auvjax.Result, ref: dict, feedback: str) -> None:
    names = ("eta", "nu", "e", "z1", "f_hat", "tau", "nu_hat") + (("eta_hat",) if feedback == "output" else ())
    errors = {k: rel_err(res.records[k], ref[k]) for k in names}
    assert all(v < RTOL for v in errors.values()), errors
    edges = ref["graph_edges"]  # off the graph no copy is used, and the engine records age 0
    np.testing.assert_allclose(res.records["msg_age"][:, edges], ref["held_age"][:, edges], rtol=0, atol=1e-12)
    assert np.all(res.records["msg_age"][:, ~edges] == 0)
    expected = reference_comm_metrics(ref, DT, M)
    for name in COMM_METRICS:
        np.testing.assert_allclose(res.metrics[name], expected[name], rtol=1e-12, err_msg=name)


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("feedback", ["state", "output"])
def test_channel_matches_reference(case: str, feedback: str) -> None:
    sc = _scenario(case)
    ref = reference_simulate(sc, feedback=feedback, n_steps=N, dt=DT)
    _check(_engine(sc, "pndsc", feedback), ref, feedback)


def test_ndsc_with_delays_matches_reference() -> None:
    sc = _scenario("delay")
    _check(_engine(sc, "ndsc", "state"), reference_simulate(sc, law="ndsc", n_steps=N, dt=DT), "state")


@jax.jit
def _loss_draws(seed) -> jax.Array:
    """The channel stream's uniforms of every step of run ``run_key(0, seed)``: ``(N, 2 + 2 M NN)``
    (one compiled program for every seed)."""
    key = run_key(0, seed)
    return jax.vmap(lambda k: stream_uniforms(key, STREAM, k, 2 + 2 * M * NN, jnp.float64))(
        jnp.arange(N, dtype=jnp.int32)
    )


def _engine_losses(seed: int, p_or_chain) -> np.ndarray:
    """The engine's loss decisions, replayed from its documented random stream: ``(N, M, NN)``."""
    draws = np.asarray(_loss_draws(jnp.uint32(seed)))
    first = draws[:, 2 : 2 + M * NN].reshape(N, M, NN)
    if not isinstance(p_or_chain, dict):
        return first < p_or_chain
    c = p_or_chain  # Gilbert-Elliott, advanced once per transmission (every step here: period 1)
    move = draws[:, 2 + M * NN :].reshape(N, M, NN)
    bad = np.zeros((M, NN), bool)
    lost = np.zeros((N, M, NN), bool)
    for k in range(N):
        lost[k] = first[k] < np.where(bad, c["loss_bad"], c["loss_good"])
        bad = np.where(bad, move[k] >= c["p_bg"], move[k] < c["p_gb"])
    return lost


@pytest.mark.parametrize("feedback", ["state", "output"])
def test_bernoulli_loss_matches_reference_on_the_engines_draws(feedback: str) -> None:
    sc = auvjax.paper_scenario()
    sc["comm"] = {"loss": {"model": "bernoulli", "p": 0.4}, "delay_steps": 1, "max_delay_steps": 1}
    ref = reference_simulate(sc, feedback=feedback, n_steps=N, dt=DT, lost=_engine_losses(5, 0.4))
    _check(_engine(sc, "pndsc", feedback, seed=5), ref, feedback)


def test_gilbert_elliott_matches_reference_on_the_engines_draws() -> None:
    chain = {"model": "gilbert_elliott", "p_gb": 0.1, "p_bg": 0.3, "loss_good": 0.05, "loss_bad": 0.9}
    sc = auvjax.paper_scenario()
    sc["comm"] = {"loss": chain}
    ref = reference_simulate(sc, n_steps=N, dt=DT, lost=_engine_losses(2, chain))
    _check(_engine(sc, "pndsc", "state", seed=2), ref, "state")


def test_defaults_are_bit_identical() -> None:
    """A comm table with the defaults runs the channel of docs/model.md §15 and gives exactly docs/model.md §7-10."""
    sc = auvjax.apply_overrides(auvjax.paper_scenario(), ["comm.period_steps=1", "comm.delay_steps=0"])
    for _, comm in assert_bit_identical_to_paper(sc):
        assert type(comm.config.channel).__name__ == "CommChannel"
        assert comm.metrics["delivered_frac"] == 1.0 and comm.metrics["info_age_max"] == 0.0


def test_loss_statistics() -> None:
    """Bernoulli: the delivered fraction lies in the binomial interval; Gilbert-Elliott: loss bursts
    (runs of a growing message age with no delay, period 1, loss_good = 0, loss_bad = 1) are
    geometric with mean 1 / p_bg, and the long-run loss is the chain's stationary bad fraction."""
    sc = auvjax.paper_scenario()
    sc["comm"] = {"loss": {"model": "bernoulli", "p": 0.3}}
    res = auvjax.simulate_batch(sc, seeds=np.arange(8), duration=0.2, disturbance=False, x64=True)
    sent = 8 * 10 * 200  # runs x graph edges x steps
    frac = float(np.mean(res.metrics["delivered_frac"]))
    assert abs(frac - 0.7) < 4 * np.sqrt(0.7 * 0.3 / sent), frac

    p_gb, p_bg = 0.05, 0.25
    sc["comm"] = {"loss": {"model": "gilbert_elliott", "p_gb": p_gb, "p_bg": p_bg, "loss_good": 0.0, "loss_bad": 1.0}}
    res = auvjax.simulate_batch(sc, seeds=np.arange(4), duration=1.0, disturbance=False, x64=True, save_every=1)
    adjacency = np.asarray(sc["adjacency"])[:M] > 0
    bursts = []
    for run in range(4):
        age = np.rint(res.records["msg_age"][run] / 1e-3).astype(int)[:, adjacency]  # (T, edges)
        for e in range(age.shape[1]):
            a = age[:, e]
            ends = np.flatnonzero((a[:-1] > 0) & (a[1:] == 0))  # a burst ends where the age resets
            bursts += a[ends].tolist()
    bursts = np.asarray(bursts)
    assert bursts.size > 200
    assert abs(bursts.mean() - 1 / p_bg) < 4 * np.sqrt((1 - p_bg) / p_bg**2 / bursts.size), bursts.mean()
    assert np.all(bursts >= 1)
    lost = 1 - float(np.mean(res.metrics["delivered_frac"]))
    stationary = p_gb / (p_gb + p_bg)
    assert abs(lost - stationary) < 0.05, (lost, stationary)


def test_disturbance_is_unchanged_by_the_channel() -> None:
    """The channel draws from its own stream: switching loss on leaves every step's tau_w as it was."""
    sc = auvjax.paper_scenario()
    sc["comm"] = {"loss": {"model": "bernoulli", "p": 0.5}}
    taus = []
    for data in (auvjax.paper_scenario(), sc):
        cfg = auvjax.make_config(data, duration=0.05)
        params = auvjax.params_from_scenario(data, jnp.float64)

        @jax.jit
        def steps(params, cfg=cfg):
            """tau_w after each of 50 steps from run_key(0, 7): one compiled program per scenario."""

            graph = run_graph(params)

            def one(s, _):
                s = step(cfg, params, graph, s)[0]
                return s, s.tau_w

            return jax.lax.scan(one, init_state(cfg, params, run_key(0, 7)), None, length=50)[1]

        taus.append(np.asarray(steps(params)))
    np.testing.assert_array_equal(taus[0], taus[1])


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (
            ["comm.delay_steps=5", "comm.max_delay_steps=3"],
            r"comm\.delay_steps must lie in \[0, comm\.max_delay_steps = 3\]",
        ),
        (["comm.delay_steps=-1"], r"comm\.delay_steps must be >= 0 steps \(got \[-1\]\)"),
        (
            [f"comm.delay_steps={json.dumps([[0] * 8] * 7 + [[0] * 7 + [9]])}", "comm.max_delay_steps=3"],
            r"comm\.delay_steps must lie in \[0, comm\.max_delay_steps = 3\] \(got \[9\]\)",
        ),
        (
            [f'comm.loss={{"model": "bernoulli", "p": {json.dumps([[0.1] * 8] * 7 + [[0.1] * 7 + [1.5]])}}}'],
            r"comm\.loss\.p must be probabilities in \[0, 1\] \(got \[1\.5\]\)",
        ),
        (["comm.period_steps=0"], r"comm\.period_steps must be >= 1"),
        (["comm.period_steps=1.5"], r"comm\.period_steps must be integers"),
        (['comm.loss={"model": "bernoulli", "p": 1.5}'], r"comm\.loss\.p must be probabilities in \[0, 1\]"),
        (['comm.loss={"model": "coin"}'], r"comm\.loss\.model must be one of"),
        (
            ['comm.loss={"model": "gilbert_elliott", "p_gb": 0.1}'],
            (
                r"comm\.loss\.model = 'gilbert_elliott' needs p_gb, p_bg, loss_good, loss_bad \(missing p_bg, loss_good, "
                r"loss_bad\): give every one"
            ),
        ),
        (['comm.loss={"model": "bernoulli"}'], r"comm\.loss\.model = 'bernoulli' needs p \(missing p\)"),
        (
            ['comm.loss={"model": "bernoulli", "p": 0.1, "p_gb": 0.2}'],
            r"comm\.loss: \['p_gb'\] are not parameters of the 'bernoulli' model",
        ),
        (['comm.acoustic={"sound_speed": 1500}'], r"comm\.acoustic needs comm\.max_delay_steps"),
        (['comm.acoustic={"sound_speed": -1}', "comm.max_delay_steps=9"], r"comm\.acoustic\.sound_speed must be > 0"),
        (['comm.trigger={"c0": -0.1}'], r"comm\.trigger\.c0 must be >= 0"),
        (["comm.delay_steps=[1, 2]"], r"comm\.delay_steps has shape \(2,\); expected one of"),
        (['switching={"modes": [], "dwell_s": 1}'], r"switching\.modes must be a non-empty list"),
        (['switching={"modes": [[[0]]], "dwell_s": 1}'], r"switching mode 1 must be a \(8, 8\) adjacency"),
        (['switching={"modes": "MODES", "dwell_s": [1, 0], "kind": "periodic"}'], r"switching\.dwell_s must be > 0"),
        (
            ['switching={"modes": "MODES", "dwell_s": 1, "kind": "random"}'],
            r"switching\.kind must be 'periodic' or 'markov'",
        ),
        (['switching={"modes": "BAD", "dwell_s": 1}'], r"switching mode 2: Assumption 1 violated: followers F4, F5"),
        # thruster limits (docs/model.md §16)
        (["actuators.tau_max=-1"], r"actuators\.tau_max must be > 0 \(null: unlimited\)"),
        (["actuators.tau_max=[1, 2]"], r"actuators\.tau_max has shape \(2,\)"),
        (["actuators.rate_max=0"], r"actuators\.rate_max must be > 0"),
        (["actuators.time_constant=-0.1"], r"actuators\.time_constant must be finite and >= 0"),
        (['actuators.predictor_input="both"'], r"actuators\.predictor_input must be 'applied' or 'commanded'"),
        (['gains.anti_windup={"K_zeta": 0}'], r"gains\.anti_windup\.K_zeta must be > 0"),
        (["gains.anti_windup=5"], r"gains\.anti_windup must be a table"),
        (['actuators={"tau_max": 1, "limit": 2}'], r"actuators has unknown keys \['limit'\]"),
    ],
)
def test_bad_channel_and_thruster_settings_are_refused_in_one_line(sets: list, message: str) -> None:
    import json

    a = auvjax.paper_scenario()["adjacency"]
    bad = np.array(a)
    bad[4] = 0.0
    bad[4, 3] = 1.0  # F5 <- F4 only, and F4 <- F5 in the other mode below: no path from a leader
    bad[3] = 0.0
    bad[3, 4] = 1.0
    sets = [s.replace('"MODES"', json.dumps([a, a])).replace('"BAD"', json.dumps([a, bad.tolist()])) for s in sets]
    with pytest.raises(auvjax.ScenarioError, match=message) as info:
        auvjax.validate(auvjax.apply_overrides(auvjax.paper_scenario(), sets))
    assert "\n" not in str(info.value)


def test_batch_over_channel_parameters_checks_and_runs() -> None:
    sc = auvjax.apply_overrides(auvjax.paper_scenario(), ["comm.max_delay_steps=20"])
    res = auvjax.simulate_batch(
        sc, {"comm.delay_steps": np.array([0, 5, 20]), "comm.period_steps": np.array([1, 2, 4])}, duration=0.1
    )
    assert res.config.channel.capacity == 20 // 1 + 1
    np.testing.assert_allclose(res.metrics["msg_rate"], [1000, 500, 250])
    assert res.metrics["info_age_max"][0] == 0 and res.metrics["info_age_max"][2] > res.metrics["info_age_max"][1]
    with pytest.raises(auvjax.ScenarioError, match=r"comm\.delay_steps must lie in \[0, comm\.max_delay_steps = 20\]"):
        auvjax.simulate_batch(sc, {"comm.delay_steps": np.array([0, 21])}, duration=0.1)
    with pytest.raises(auvjax.ScenarioError, match="needs the channel of docs/model.md §15"):
        auvjax.simulate_batch("paper", {"comm.delay_steps": np.array([0, 1])}, duration=0.1)


def test_information_age_figure_and_animation(tmp_path) -> None:
    """--plot adds the information-age figure with the channel; --animate writes a GIF of any run."""
    from auvjax.animation import animate_run
    from auvjax.plotting import plot_run

    sc = auvjax.apply_overrides(
        auvjax.paper_scenario(), ["comm.period_steps=20", "comm.delay_steps=10", "comm.max_delay_steps=10"]
    )
    res = auvjax.simulate(sc, duration=0.2, save_every=10)
    paths = plot_run(res.records, tmp_path / "plots")
    assert [p.name for p in paths][-1] == "comm_age.png" and all(p.stat().st_size > 0 for p in paths)
    plain = auvjax.simulate("paper", duration=0.1, save_every=10).records  # one program for the plot and the GIF
    assert "comm_age.png" not in [p.name for p in plot_run(plain, tmp_path)]
    for records in (res.records, plain):
        gif = animate_run(records, np.asarray(sc["adjacency"]), tmp_path / "run.gif", fps=10)
        assert gif.read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_animate_mp4_needs_ffmpeg(tmp_path) -> None:
    import shutil

    from auvjax.animation import writer_problem

    assert writer_problem(tmp_path / "a.gif") is None
    if shutil.which("ffmpeg") is None:
        assert "MP4 needs ffmpeg" in writer_problem(tmp_path / "a.mp4")
    assert "must end in .gif or .mp4" in writer_problem(tmp_path / "a.webm")
