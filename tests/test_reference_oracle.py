"""The NumPy oracle (tests/reference.py) against hand-derivable facts of docs/model.md §15 and §16.

No engine here: these tests pin the oracle itself, so that the engine can later be compared
with it. Runs are short (<= 300 steps at dt = 1e-3) on the paper scenario.

- Defaults: with no §15/§16 keys, and with every key set to its default value, the oracle
  gives exactly the §7-§10 results (bit for bit; and frozen fingerprints of the oracle as it
  was before §15/§16 were added).
- Channel: period P -> held age cycles 0..(P-1) dt; constant delay d -> age min(k, d) dt (the
  initial copy m_j(0) counts as sent at step 0, so the step-0 message arriving at step d is not
  newer, and from step d + 1 on the message of step k - d replaces it); lost -> copies stay
  m_j(0); acoustic delays recomputed from the recorded positions; the event trigger rule.
- Switching: identical modes = fixed topology; e uses the H of the mode in force.
- Actuators: huge limits = identity; saturation clips; rate limit; lag step response;
  predictor input; anti-windup auxiliary system and the compensated z2.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from conftest import REPO_ROOT
from reference import (
    actuator_step,
    containment_matrix,
    leaders_at,
    nn_basis,
    plant_step,
    reference_actuator_metrics,
    reference_comm_metrics,
    reference_simulate,
    rot,
)

DT = 1e-3
N = 200  # steps per run
M, L, NN = 5, 3, 8  # followers, leaders, nodes of the paper scenario
# two rows of names, not one name a line
PHYSICAL = (
    "t", "eta", "nu", "e", "z1", "z2", "alpha", "nu_d", "f", "f_hat", "tau", "tau_cmd", "zeta",
    "nu_hat", "W", "leaders", "tau_w", "eta_hat", "held", "held_age", "arrived", "transmitted",
)  # fmt: skip
OFF_DIAG = ~np.eye(M, NN, dtype=bool)  # (i, j) pairs with j != i
# Pairs off the graph (no a_ij > 0 in any mode) get an ideal channel in the oracle (no delay,
# no loss): their copies never enter the law, so delay and loss facts are checked on edges.


def _paper() -> dict:
    """The paper scenario as the shipped file holds it, read as plain JSON (no engine code)."""
    with open(REPO_ROOT / "auvjax" / "scenarios" / "paper.json") as fh:
        return json.load(fh)


@pytest.fixture(scope="module")
def paper() -> dict:
    return _paper()


def _with(sc: dict, **keys) -> dict:
    """A deep copy of ``sc`` with top-level keys set; ``anti_windup`` goes under gains."""
    out = copy.deepcopy(sc)
    if "anti_windup" in keys:
        out["gains"]["anti_windup"] = keys.pop("anti_windup")
    out.update(copy.deepcopy(keys))
    return out


def _assert_same(a: dict, b: dict, skip=()) -> None:
    """Every physical array and the final state bit for bit equal."""
    for key in PHYSICAL:
        if key in skip or (key not in a and key not in b):
            continue
        assert np.array_equal(a[key], b[key]), key
    for key in a["final"]:
        assert np.array_equal(a["final"][key], b["final"][key]), f"final/{key}"
    for key in ("sent_edges", "delivered_edges", "delay_clipped"):
        if key not in skip:
            assert a[key] == b[key], key


def _messages(out: dict, feedback: str = "state") -> np.ndarray:
    """m_j(k) rebuilt from the recorded trajectories, shape (N, nodes, 6) (§15)."""
    vel = out["nu_hat"] if feedback == "output" else out["nu"]
    n = out["t"].size
    msgs = np.zeros((n, NN, 6))
    for k in range(n):
        for j in range(M):
            msgs[k, j, :3] = out["eta"][k, j]
            msgs[k, j, 3:] = rot(out["eta"][k, j, 2]) @ vel[k, j]
        phi, phi_dot = leaders_at(out["t"][k], np.asarray(_paper()["leaders"]["offsets"], dtype=np.float64))
        msgs[k, M:, :3] = phi
        msgs[k, M:, 3:] = phi_dot
    return msgs


def _z1_from(out: dict, adj_seq, src_step) -> np.ndarray:
    """z1 rebuilt with neighbour positions taken at step src_step(k, i, j) (§7 with §15 copies)."""
    n = out["t"].size
    z1 = np.zeros((n, M, 3))
    for k in range(n):
        adj = adj_seq(k)
        for i in range(M):
            acc = np.zeros(3)
            for j in range(NN):
                if adj[i, j] != 0:
                    s = src_step(k, i, j)
                    p_j = out["eta"][s, j] if j < M else out["leaders"][s, j - M]
                    acc += adj[i, j] * (out["eta"][k, i] - p_j)
            z1[k, i] = rot(out["eta"][k, i, 2]).T @ acc
    return z1


# --------------------------------------------------------------------------------------
# defaults
# --------------------------------------------------------------------------------------

# (sum tau, sum |e|, sum nu_hat, sum W, sum final eta) of the oracle before §15/§16, 200 steps
FROZEN = {
    ("pndsc", "state"): (
        -18482722.494131066,
        18375.513325928616,
        10018.020027761153,
        31940502.515343897,
        -16.016378200119377,
    ),
    ("ndsc", "state"): (
        66387153.836222745,
        14218.71675747326,
        -71.56590161315012,
        73452390.09529823,
        2.0501328944109223,
    ),
    ("pndsc", "output"): (
        -18555220.026144836,
        19395.969222337135,
        4760.3628270498175,
        13355556.589332245,
        -19.3010918471414,
    ),
}


@pytest.mark.parametrize("law,feedback", list(FROZEN))
def test_defaults_match_the_pre_extension_oracle(paper, law, feedback):
    out = reference_simulate(paper, law=law, feedback=feedback, n_steps=N, dt=DT)
    got = (
        out["tau"].sum(),
        np.abs(out["e"]).sum(),
        out["nu_hat"].sum(),
        out["W"].sum(),
        out["final"]["eta"].sum(),
    )
    np.testing.assert_allclose(got, FROZEN[(law, feedback)], rtol=1e-11)


def _explicit_defaults(paper: dict) -> list[tuple[str, dict]]:
    adj = paper["adjacency"]
    return [
        ("comm-scalars", _with(paper, comm={"period_steps": 1, "delay_steps": 0})),
        (
            "comm-full",
            _with(
                paper,
                comm={
                    "period_steps": [1] * NN,
                    "delay_steps": [[0] * NN for _ in range(NN)],
                    "max_delay_steps": 4,
                    "trigger": None,
                    "loss": None,
                    "acoustic": None,
                },
            ),
        ),
        ("trigger-zero", _with(paper, comm={"trigger": {"c0": 0.0, "c1": 0.0, "c2": 0.0}})),
        ("switch-one", _with(paper, switching={"modes": [adj], "dwell_s": [1.0], "kind": "periodic"})),
        ("switch-two-same", _with(paper, switching={"modes": [adj, adj], "dwell_s": [0.05, 0.03], "kind": "periodic"})),
        (
            "actuators-default",
            _with(
                paper,
                actuators={"tau_max": None, "rate_max": None, "time_constant": 0, "predictor_input": "applied"},
                anti_windup=None,
            ),
        ),
        ("actuators-huge", _with(paper, actuators={"tau_max": [1e30] * 3, "rate_max": 1e30})),
        ("commanded-no-limits", _with(paper, actuators={"predictor_input": "commanded"})),
        ("anti-windup-no-limits", _with(paper, anti_windup={"K_zeta": [5.0, 5.0, 2.0]})),
    ]


@pytest.mark.parametrize(
    "law,feedback,disturbance",
    [("pndsc", "state", False), ("ndsc", "state", False), ("pndsc", "output", True)],
)
def test_explicit_defaults_are_bit_for_bit(paper, law, feedback, disturbance):
    noise = np.random.default_rng(3).standard_normal((N, M, 3)) if disturbance else None
    kw = {"law": law, "feedback": feedback, "n_steps": N, "dt": DT, "disturbance": disturbance, "noise": noise}
    base = reference_simulate(paper, **kw)
    for name, sc in _explicit_defaults(paper):
        out = reference_simulate(sc, **kw)
        try:
            _assert_same(base, out)
        except AssertionError as exc:
            raise AssertionError(f"{name}: {exc}") from exc
        assert out["delay_clipped"] == 0


@pytest.mark.parametrize("feedback", ["state", "output"])
def test_default_channel_facts(paper, feedback):
    out = reference_simulate(paper, feedback=feedback, n_steps=N, dt=DT)
    graph = np.asarray(paper["adjacency"], dtype=float)[:M] > 0
    assert np.array_equal(out["graph_edges"], graph)
    assert out["transmitted"].all()
    assert not out["arrived"][0].any()  # m_j(0) is already held, so nothing newer arrives at step 0
    assert np.array_equal(out["arrived"][1:], np.broadcast_to(OFF_DIAG, (N - 1, M, NN)))
    assert np.all(out["held_age"] == 0.0)
    msgs = _messages(out, feedback)
    for i in range(M):
        for j in range(NN):
            if j != i:
                assert np.array_equal(out["held"][:, i, j], msgs[:, j]), (i, j)
    assert out["sent_edges"] == out["delivered_edges"] == N * graph.sum()
    assert np.array_equal(out["tau"], out["tau_cmd"])
    assert np.all(out["zeta"] == 0.0) and np.all(out["mode"] == 0)
    cm = reference_comm_metrics(out, DT, M)
    assert cm["msg_rate"] == pytest.approx(1.0 / DT)
    assert cm["delivered_frac"] == 1.0 and cm["info_age_max"] == 0.0
    assert cm["min_inter_event"] == pytest.approx(DT)
    assert cm["mode_switches"] == 0 and cm["delay_clipped"] == 0
    am = reference_actuator_metrics(out, DT)
    assert am["sat_frac"] == 0.0
    assert np.array_equal(am["tau_peak"], am["tau_cmd_peak"])
    assert am["tau_energy"] == pytest.approx(DT * np.sum(out["tau"] ** 2), rel=1e-12)


# --------------------------------------------------------------------------------------
# §15 channel
# --------------------------------------------------------------------------------------


def test_period_zero_delay_age_cycles(paper):
    p = 4
    out = reference_simulate(_with(paper, comm={"period_steps": p}), n_steps=N, dt=DT)
    k = np.arange(N)
    assert np.array_equal(out["transmitted"], np.broadcast_to((k % p == 0)[:, None], (N, NN)))
    expected_age = (k % p) * DT
    for i in range(M):
        for j in range(NN):
            if j != i:
                np.testing.assert_array_equal(out["held_age"][:, i, j], expected_age)
    # the held copy of step k is the message of step p floor(k / p), and z1 uses it
    msgs = _messages(out)
    src = k - k % p
    assert np.array_equal(out["held"][:, 0, 1], msgs[src, 1])
    assert np.array_equal(out["held"][:, 0, 5], msgs[src, 5])
    adj = np.asarray(paper["adjacency"], dtype=float)
    z1 = _z1_from(out, lambda kk: adj, lambda kk, i, j: kk - kk % p)
    np.testing.assert_allclose(out["z1"], z1, rtol=1e-12, atol=1e-9)
    n_tx = -(-N // p)
    cm = reference_comm_metrics(out, DT, M)
    assert cm["msg_rate"] == pytest.approx(n_tx / (N * DT))
    assert cm["min_inter_event"] == pytest.approx(p * DT)
    assert cm["info_age_max"] == pytest.approx((p - 1) * DT)
    assert cm["delivered_frac"] == 1.0
    assert out["sent_edges"] == 10 * n_tx


def test_per_node_periods(paper):
    periods = [1, 2, 3, 4, 5, 2, 3, 7]
    out = reference_simulate(_with(paper, comm={"period_steps": periods}), n_steps=N, dt=DT)
    k = np.arange(N)
    for j, p in enumerate(periods):
        assert np.array_equal(out["transmitted"][:, j], k % p == 0)
        for i in range(M):
            if i != j:
                np.testing.assert_array_equal(out["held_age"][:, i, j], (k % p) * DT)
    cm = reference_comm_metrics(out, DT, M)
    n_tx = sum(-(-N // p) for p in periods[:M])
    assert cm["msg_rate"] == pytest.approx(n_tx / M / (N * DT))
    assert cm["min_inter_event"] == pytest.approx(DT)  # follower 1 has period 1


def test_constant_delay(paper):
    d = 3
    out = reference_simulate(_with(paper, comm={"delay_steps": d, "max_delay_steps": 5}), n_steps=N, dt=DT)
    k = np.arange(N)
    graph = np.asarray(paper["adjacency"], dtype=float)[:M] > 0
    for i in range(M):
        for j in range(NN):
            if graph[i, j]:
                # held: m_j(0) (sent at 0) until step d; from step d + 1 the message of k - d
                np.testing.assert_allclose(out["held_age"][:, i, j], np.minimum(k, d) * DT, rtol=0, atol=1e-15)
                assert np.array_equal(out["arrived"][:, i, j], k >= d + 1)
            elif j != i:  # off the graph: ideal channel
                assert np.all(out["held_age"][:, i, j] == 0.0)
    msgs = _messages(out)
    src = np.maximum(k - d, 0)
    assert np.array_equal(out["held"][:, 3, 0], msgs[src, 0])  # F4 <- F1
    assert np.array_equal(out["held"][:, 2, 7], msgs[src, 7])  # F3 <- L8
    adj = np.asarray(paper["adjacency"], dtype=float)
    z1 = _z1_from(out, lambda kk: adj, lambda kk, i, j: max(kk - d, 0))
    np.testing.assert_allclose(out["z1"], z1, rtol=1e-12, atol=1e-9)
    assert out["sent_edges"] == 10 * N
    assert out["delivered_edges"] == 10 * (N - d)  # the last d messages are still in flight
    cm = reference_comm_metrics(out, DT, M)
    assert cm["delivered_frac"] == pytest.approx((N - d) / N)
    assert cm["info_age_max"] == pytest.approx(d * DT)


def test_period_and_delay(paper):
    p, d = 3, 2
    out = reference_simulate(_with(paper, comm={"period_steps": p, "delay_steps": d}), n_steps=N, dt=DT)
    graph = np.asarray(paper["adjacency"], dtype=float)[:M] > 0
    for k in range(N):
        newest = max([s for s in range(0, k + 1, p) if s + d <= k], default=0)
        np.testing.assert_allclose(out["held_age"][k][graph], (k - newest) * DT, rtol=0, atol=1e-15)
    assert reference_comm_metrics(out, DT, M)["info_age_max"] == pytest.approx((p - 1 + d) * DT)


def test_delay_matrix_ignores_off_graph_entries(paper):
    adj = np.asarray(paper["adjacency"], dtype=float)
    delays = np.full((NN, NN), 99)  # off-graph entries are neither checked nor used
    rng = np.random.default_rng(1)
    edge_delays = rng.integers(0, 6, size=(NN, NN))
    delays[adj > 0] = edge_delays[adj > 0]
    out = reference_simulate(
        _with(paper, comm={"delay_steps": delays.tolist(), "max_delay_steps": 5}), n_steps=N, dt=DT
    )
    k = np.arange(N)
    for i in range(M):
        for j in range(NN):
            if adj[i, j] > 0:
                np.testing.assert_allclose(out["held_age"][:, i, j], np.minimum(k, delays[i, j]) * DT, atol=1e-15)
    expected_delivered = sum(N - delays[i, j] for i in range(M) for j in range(NN) if adj[i, j] > 0)
    assert out["delivered_edges"] == expected_delivered


def test_acoustic_constant_equals_fixed_delay_and_clipping(paper):
    # 2.5e-3 / 1e-3 = 2.5 (+ a few 1e-8 for the distance at 1e12 m/s) -> ceil 3
    acoustic = {"sound_speed": 1e12, "base_delay_s": 2.5e-3}
    out = reference_simulate(_with(paper, comm={"acoustic": acoustic, "max_delay_steps": 5}), n_steps=N, dt=DT)
    fixed = reference_simulate(_with(paper, comm={"delay_steps": 3}), n_steps=N, dt=DT)
    _assert_same(out, fixed)
    # clipped to 2: every (edge, transmission) is clipped and counted
    out = reference_simulate(_with(paper, comm={"acoustic": acoustic, "max_delay_steps": 2}), n_steps=N, dt=DT)
    fixed = reference_simulate(_with(paper, comm={"delay_steps": 2}), n_steps=N, dt=DT)
    _assert_same(out, fixed, skip=("delay_clipped",))
    assert out["delay_clipped"] == out["sent_edges"] == 10 * N
    assert reference_comm_metrics(out, DT, M)["delay_clipped"] == 10 * N


@pytest.mark.parametrize("max_delay", [None, 15])
def test_acoustic_delays_from_positions(paper, max_delay):
    speed = 1500.0
    comm = {"acoustic": {"sound_speed": speed, "base_delay_s": 0.0}}
    if max_delay is not None:
        comm["max_delay_steps"] = max_delay
    out = reference_simulate(_with(paper, comm=comm), n_steps=N, dt=DT)
    adj = np.asarray(paper["adjacency"], dtype=float)
    clipped = 0
    for i in range(M):
        for j in range(NN):
            if adj[i, j] == 0:
                continue
            p_j = out["eta"][:, j, :2] if j < M else out["leaders"][:, j - M, :2]
            diff = out["eta"][:, i, :2] - p_j
            raw = np.ceil((np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2) / speed) / DT).astype(int)
            d = raw if max_delay is None else np.minimum(raw, max_delay)
            clipped += 0 if max_delay is None else int(np.sum(raw > max_delay))
            arrive = np.arange(N) + d
            for k in range(N):
                newest = max([s for s in range(1, k + 1) if arrive[s] <= k], default=0)
                assert out["held_age"][k, i, j] == pytest.approx((k - newest) * DT, abs=1e-15), (k, i, j)
    assert 10 < out["held_age"][:, OFF_DIAG & (adj[:M] > 0)].max() / DT  # tens of metres at 1.5 km/s
    assert out["delay_clipped"] == clipped
    if max_delay is not None:
        assert clipped > 0


def test_all_lost_keeps_the_initial_copies(paper):
    sc = _with(paper, comm={"loss": {"model": "bernoulli", "p": 1.0}})
    out = reference_simulate(sc, n_steps=N, dt=DT, lost=np.ones((N, M, NN), dtype=bool))
    graph = np.asarray(paper["adjacency"], dtype=float)[:M] > 0
    held = out["held"][:, graph]
    assert np.array_equal(held, np.broadcast_to(held[0], held.shape))
    for i in range(M):
        for j in range(NN):
            if graph[i, j]:
                np.testing.assert_array_equal(out["held_age"][:, i, j], np.arange(N) * DT)
    assert not out["arrived"][:, graph].any()
    assert out["delivered_edges"] == 0 and out["sent_edges"] == 10 * N
    assert reference_comm_metrics(out, DT, M)["delivered_frac"] == 0.0
    adj = np.asarray(paper["adjacency"], dtype=float)
    z1 = _z1_from(out, lambda kk: adj, lambda kk, i, j: 0)
    np.testing.assert_allclose(out["z1"], z1, rtol=1e-12, atol=1e-9)


def test_partial_loss_and_ignored_entries(paper):
    lost = np.zeros((N, M, NN), dtype=bool)
    lost[1::2, 0, 5] = True  # F1 <- L6 loses every odd-step transmission
    out = reference_simulate(_with(paper, comm={"loss": {"model": "bernoulli", "p": 0.5}}), n_steps=N, dt=DT, lost=lost)
    np.testing.assert_array_equal(out["held_age"][:, 0, 5], (np.arange(N) % 2) * DT)
    assert out["delivered_edges"] == 10 * N - N // 2
    # entries where the sender does not transmit, or off the graph, change nothing
    sc2 = _with(paper, comm={"period_steps": 2, "loss": {"model": "bernoulli", "p": 0.5}})
    lost2 = np.zeros((N, M, NN), dtype=bool)
    lost2[1::2] = True  # nobody transmits at odd steps
    off_graph = np.asarray(paper["adjacency"], dtype=float)[:M] == 0
    lost2[:, off_graph] = True
    a = reference_simulate(sc2, n_steps=N, dt=DT, lost=lost2)
    b = reference_simulate(_with(paper, comm={"period_steps": 2}), n_steps=N, dt=DT)
    _assert_same(a, b)
    ge = {"model": "gilbert_elliott", "p_gb": 0.1, "p_bg": 0.5, "loss_good": 0.0, "loss_bad": 1.0}
    c = reference_simulate(_with(paper, comm={"loss": ge}), n_steps=N, dt=DT, lost=np.zeros((N, M, NN), dtype=bool))
    _assert_same(c, reference_simulate(paper, n_steps=N, dt=DT))


@pytest.mark.parametrize("feedback", ["state", "output"])
def test_event_trigger_rule(paper, feedback):
    c0, c1, c2 = 0.3, 1.0, 20.0
    p = 2
    sc = _with(paper, comm={"period_steps": p, "trigger": {"c0": c0, "c1": c1, "c2": c2}})
    out = reference_simulate(sc, feedback=feedback, n_steps=N, dt=DT)
    msgs = _messages(out, feedback)
    tx = out["transmitted"]
    for j in range(M):
        last = msgs[0, j]
        assert tx[0, j]
        for k in range(1, N):
            if k % p:
                assert not tx[k, j]
                continue
            fire = np.linalg.norm(msgs[k, j] - last) >= c0 + c1 * np.exp(-c2 * k * DT)
            assert tx[k, j] == fire, (j, k)
            if fire:
                last = msgs[k, j]
    assert np.array_equal(tx[:, M:], np.broadcast_to((np.arange(N) % p == 0)[:, None], (N, L)))  # leaders: periodic
    n_fired, n_slots = tx[:, :M].sum(), M * (-(-N // p))
    assert M < n_fired < n_slots  # the rule is exercised both ways
    cm = reference_comm_metrics(out, DT, M)
    assert cm["msg_rate"] == pytest.approx(n_fired / M / (N * DT))
    assert cm["min_inter_event"] >= p * DT - 1e-15
    # a huge threshold: followers send only at step 0, so their copies stay m_j(0)
    sc = _with(paper, comm={"trigger": {"c0": 1e9, "c1": 0.0, "c2": 0.0}})
    out = reference_simulate(sc, feedback=feedback, n_steps=N, dt=DT)
    assert np.array_equal(out["transmitted"][:, :M].sum(axis=0), np.ones(M))
    assert np.all(out["held"][:, :, :M] == out["held"][0, :, :M])
    cm = reference_comm_metrics(out, DT, M)
    assert np.isnan(cm["min_inter_event"])
    assert cm["msg_rate"] == pytest.approx(1.0 / (N * DT))


# --------------------------------------------------------------------------------------
# §15 switching
# --------------------------------------------------------------------------------------


def _mode_b() -> list[list[float]]:
    b = np.zeros((NN, NN))
    b[:M, M:] = 1.0  # every follower hears every leader: H rows = 1/3
    b[1, 0] = b[3, 2] = 1.0
    return b.tolist()


def test_two_identical_modes_equal_the_fixed_run(paper):
    adj = paper["adjacency"]
    sc = _with(paper, switching={"modes": [adj, adj], "dwell_s": [0.05, 0.03], "kind": "periodic"})
    out = reference_simulate(sc, n_steps=N, dt=DT)
    _assert_same(out, reference_simulate(paper, n_steps=N, dt=DT))
    expected = np.array([0 if k % 80 < 50 else 1 for k in range(N)])
    assert np.array_equal(out["mode"], expected)
    assert reference_comm_metrics(out, DT, M)["mode_switches"] == 4  # at steps 50, 80, 130, 160


@pytest.mark.parametrize("feedback", ["state", "output"])
def test_switching_uses_the_mode_in_force(paper, feedback):
    a = np.asarray(paper["adjacency"], dtype=float)
    b = np.asarray(_mode_b())
    d = 2
    sc = _with(
        paper,
        switching={"modes": [a.tolist(), b.tolist()], "dwell_s": [0.03, 0.02], "kind": "periodic"},
        comm={"delay_steps": d},
    )
    out = reference_simulate(sc, feedback=feedback, n_steps=N, dt=DT)
    mode = out["mode"]
    assert np.array_equal(mode, [0 if k % 50 < 30 else 1 for k in range(N)])
    h = [containment_matrix(a, M), containment_matrix(b, M)]
    for k in range(N):
        assert np.array_equal(out["e"][k], out["eta"][k] - h[mode[k]] @ out["leaders"][k])
    np.testing.assert_allclose(h[1][0], [1 / 3] * 3)
    adjs = [a, b]
    z1 = _z1_from(out, lambda kk: adjs[mode[kk]], lambda kk, i, j: max(kk - d, 0))
    np.testing.assert_allclose(out["z1"], z1, rtol=1e-12, atol=1e-9)
    # held copies are kept on every edge of either mode, whatever the mode in force
    union = (a[:M] > 0) | (b[:M] > 0)
    assert np.array_equal(out["graph_edges"], union)
    ages = out["held_age"][:, union]
    np.testing.assert_allclose(ages, np.broadcast_to(np.minimum(np.arange(N), d)[:, None] * DT, ages.shape), atol=1e-15)
    assert out["sent_edges"] == N * union.sum()


def test_markov_and_override_need_and_use_modes(paper):
    a, b = paper["adjacency"], _mode_b()
    sw = {"modes": [a, b], "dwell_s": [0.05, 0.05], "kind": "markov"}
    with pytest.raises(ValueError, match="modes"):
        reference_simulate(_with(paper, switching=sw), n_steps=10, dt=DT)
    seq = np.repeat(np.random.default_rng(2).integers(0, 2, size=N // 20), 20)
    out = reference_simulate(_with(paper, switching=sw), n_steps=N, dt=DT, modes=seq)
    assert np.array_equal(out["mode"], seq)
    h = [containment_matrix(np.asarray(a, float), M), containment_matrix(np.asarray(b, float), M)]
    for k in range(N):
        assert np.array_equal(out["e"][k], out["eta"][k] - h[seq[k]] @ out["leaders"][k])
    per = dict(sw, kind="periodic")
    out2 = reference_simulate(_with(paper, switching=per), n_steps=N, dt=DT, modes=seq)
    _assert_same(out, out2)
    assert reference_comm_metrics(out, DT, M)["mode_switches"] == int(np.sum(seq[1:] != seq[:-1]))


# --------------------------------------------------------------------------------------
# §16 actuators
# --------------------------------------------------------------------------------------

TAU_MAX = [300.0, 300.0, 100.0]


def test_saturation_clips_and_drives_the_plant(paper):
    out = reference_simulate(_with(paper, actuators={"tau_max": TAU_MAX}), n_steps=N, dt=DT)
    tm = np.asarray(TAU_MAX)
    assert np.array_equal(out["tau"], np.clip(out["tau_cmd"], -tm, tm))
    assert np.all(np.abs(out["tau"]) <= tm)
    m = np.asarray(paper["model"]["m"], float)
    dl = np.asarray(paper["model"]["damping_linear"], float)
    dq = np.asarray(paper["model"]["damping_quadratic"], float)
    g = np.asarray(paper["model"]["restoring"], float)
    for k in (0, 1, 57, N - 2):
        for i in range(M):
            eta1, nu1 = plant_step(
                out["eta"][k, i], out["nu"][k, i], out["tau"][k, i], np.zeros(3), m, dl, dq, g, DT, "rk4"
            )
            assert np.array_equal(eta1, out["eta"][k + 1, i]) and np.array_equal(nu1, out["nu"][k + 1, i])
    am = reference_actuator_metrics(out, DT)
    sat = np.any(np.abs(out["tau_cmd"]) > tm, axis=(1, 2))
    assert am["sat_frac"] == pytest.approx(sat.mean()) and 0.5 < am["sat_frac"] <= 1.0
    assert np.all(am["tau_peak"] <= tm) and np.all(am["tau_cmd_peak"] > tm)
    np.testing.assert_allclose(am["tau_cmd_peak"], np.abs(out["tau_cmd"]).max(axis=(0, 1)))
    assert am["tau_energy"] == pytest.approx(DT * np.sum(out["tau"] ** 2), rel=1e-12)
    # a per-follower (M x 3) limit with one follower unlimited in practice
    per = np.tile(tm, (M, 1))
    per[2] = 1e30
    out = reference_simulate(_with(paper, actuators={"tau_max": per.tolist()}), n_steps=50, dt=DT)
    assert np.array_equal(out["tau"], np.clip(out["tau_cmd"], -per, per))
    assert np.array_equal(out["tau"][:, 2], out["tau_cmd"][:, 2])


def test_rate_limit(paper):
    r = np.array([2e4, 2e4, 5e3])
    out = reference_simulate(_with(paper, actuators={"rate_max": r.tolist()}), n_steps=N, dt=DT)
    du = np.diff(np.concatenate([np.zeros((1, M, 3)), out["tau"]]), axis=0)  # u(-1) = 0
    assert np.all(np.abs(du) <= r * DT * (1 + 1e-12))
    assert np.all(np.abs(du[-50:]).max(axis=(0, 1)) > 0.99 * r * DT)  # the limit is active
    u = np.zeros((M, 3))
    for k in range(N):
        u = np.clip(out["tau_cmd"][k], u - r * DT, u + r * DT)
        assert np.array_equal(out["tau"][k], u)
    assert reference_actuator_metrics(out, DT)["sat_frac"] == 0.0  # rate limiting is not saturation


def test_lag_step_response():
    t_a, dt = 0.05, 1e-3
    a = np.exp(-dt / t_a)
    lag_on = np.ones(3, dtype=bool)
    u_prev = tau_a = np.zeros(3)
    step = np.array([1.0, -2.0, 0.5])
    for k in range(300):
        u_prev, tau_a = actuator_step(step, u_prev, tau_a, None, None, np.full(3, a), lag_on, dt)
        np.testing.assert_allclose(tau_a, (1.0 - a ** (k + 1)) * step, rtol=1e-12)
    # with T_a = 0 the lag is the identity
    _, out = actuator_step(step, np.zeros(3), np.full(3, 7.0), None, None, np.zeros(3), np.zeros(3, bool), dt)
    assert np.array_equal(out, step)


def test_lag_in_the_loop(paper):
    t_a, tmax = 0.05, 1.0
    out = reference_simulate(_with(paper, actuators={"tau_max": tmax, "time_constant": t_a}), n_steps=N, dt=DT)
    a = np.exp(-DT / t_a)
    prev = np.zeros((M, 3))
    for k in range(N):
        u = np.clip(out["tau_cmd"][k], -tmax, tmax)
        np.testing.assert_allclose(out["tau"][k], a * prev + (1 - a) * u, rtol=1e-14, atol=1e-300)
        prev = out["tau"][k]
    # where the command never changes sign, u = +-tau_max is a step and tau_a = +-(1 - a^(k+1))
    sign = np.sign(out["tau_cmd"])
    const = np.all(sign == sign[0], axis=0)
    assert const.sum() >= 3
    k = np.arange(N)[:, None]
    for i, ax in zip(*np.nonzero(const)):
        np.testing.assert_allclose(out["tau"][:, i, ax], sign[0, i, ax] * tmax * (1 - a ** (k[:, 0] + 1)), rtol=1e-12)


@pytest.mark.parametrize("feedback", ["state", "output"])
@pytest.mark.parametrize("predictor_input", ["applied", "commanded"])
def test_predictor_input(paper, feedback, predictor_input):
    sc = _with(paper, actuators={"tau_max": TAU_MAX, "predictor_input": predictor_input})
    out = reference_simulate(sc, feedback=feedback, n_steps=100, dt=DT)
    tau_in = out["tau"] if predictor_input == "applied" else out["tau_cmd"]
    m = np.asarray(paper["model"]["m"], float)
    g = paper["gains"]
    for k in range(99):
        for i in range(M):
            if feedback == "state":
                nu_tilde = out["nu_hat"][k, i] - out["nu"][k, i]
                k2xi = np.asarray(g["k2"], float) + np.asarray(g["xi"], float)
                dot = (tau_in[k, i] - out["f_hat"][k, i] - k2xi * nu_tilde) / m  # (17)
            else:
                body = rot(out["eta"][k, i, 2]).T @ (out["eta_hat"][k, i] - out["eta"][k, i])
                dot = -np.asarray(g["K2_observer"], float) * body + (tau_in[k, i] - out["f_hat"][k, i]) / m  # (39)
            np.testing.assert_allclose(out["nu_hat"][k + 1, i], out["nu_hat"][k, i] + DT * dot, rtol=1e-12, atol=1e-12)
    assert not np.array_equal(out["tau"], out["tau_cmd"])


# the three laws on one line
@pytest.mark.parametrize(
    "law,feedback", [("pndsc", "state"), ("ndsc", "state"), ("pndsc", "output")]
)  # fmt: skip
def test_anti_windup(paper, law, feedback):
    k_zeta = np.array([5.0, 5.0, 2.0])
    sc = _with(paper, actuators={"tau_max": TAU_MAX}, anti_windup={"K_zeta": k_zeta.tolist()})
    n = 120
    out = reference_simulate(sc, law=law, feedback=feedback, n_steps=n, dt=DT, td_steps=1)
    m = np.asarray(paper["model"]["m"], float)
    g = paper["gains"]
    assert np.all(out["zeta"][0] == 0.0)
    for k in range(n - 1):
        step = DT * (-k_zeta * out["zeta"][k] + (out["tau"][k] - out["tau_cmd"][k]) / m)
        np.testing.assert_allclose(out["zeta"][k + 1], out["zeta"][k] + step, rtol=1e-12, atol=1e-15)
    assert np.abs(out["zeta"]).max() > 1e-3
    vel = out["nu_hat"] if feedback == "output" else out["nu"]
    np.testing.assert_allclose(out["z2"], vel - out["nu_d"] - out["zeta"], rtol=1e-12, atol=1e-12)
    # control (16) / (58) uses the compensated z2
    nu_d_dot = (out["alpha"] - out["nu_d"]) / float(g["gamma_filter"])
    tau = -np.asarray(g["k2"], float) * out["z2"] + m * nu_d_dot + out["f_hat"]
    if feedback == "output":
        for k in range(n):
            for i in range(M):
                body = rot(out["eta"][k, i, 2]).T @ (out["eta_hat"][k, i] - out["eta"][k, i])
                tau[k, i] += m * (np.asarray(g["K2_observer"], float) * body)
    np.testing.assert_allclose(out["tau_cmd"], tau, rtol=1e-10, atol=1e-6)
    if law == "ndsc":  # the NDSC update law is driven by the compensated z2 too
        v_in = np.asarray(paper["nn"]["input_weights"], float)
        for k in range(1, n):
            for i in range(M):
                basis = nn_basis(v_in, out["eta"][k, i], out["nu"][k, i])
                w = float(g["kappa"]) * out["W"][k - 1, i] - float(g["Gamma"]) * np.outer(basis, out["z2"][k, i])
                np.testing.assert_allclose(out["W"][k, i], w, rtol=1e-12, atol=1e-9)


# --------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------


def _bad_cases(paper: dict):
    adj = np.asarray(paper["adjacency"], dtype=float)
    bad_delay = np.zeros((NN, NN), dtype=int)
    bad_delay[0, 1] = 9  # on the graph (F1 <- F2)
    lonely = adj.copy()
    lonely[4] = 0.0  # F5 hears nobody
    return [
        ({"comm": {"delay_steps": -1}}, {}, "delay"),
        ({"comm": {"delay_steps": 6, "max_delay_steps": 5}}, {}, "max_delay"),
        ({"comm": {"delay_steps": bad_delay.tolist(), "max_delay_steps": 5}}, {}, "max_delay"),
        ({"comm": {"delay_steps": 1.5}}, {}, "whole"),
        ({"comm": {"period_steps": 0}}, {}, "period"),
        ({"comm": {"period_steps": [1, 2, 3]}}, {}, "period"),
        ({"comm": {"max_delay_steps": -1}}, {}, "max_delay"),
        ({"comm": {"loss": {"model": "bernoulli", "p": 1.5}}}, {"lost": True}, "0, 1"),
        ({"comm": {"loss": {"model": "bernoulli", "p": -0.1}}}, {"lost": True}, "0, 1"),
        (
            {"comm": {"loss": {"model": "gilbert_elliott", "p_gb": 0.1, "p_bg": 2.0, "loss_good": 0, "loss_bad": 1}}},
            {"lost": True},
            "p_bg",
        ),
        ({"comm": {"loss": {"model": "uniform"}}}, {"lost": True}, "model"),
        ({"comm": {"loss": {"model": "bernoulli", "p": 0.1}}}, {}, "lost"),
        ({}, {"lost": "shape"}, "lost"),
        ({"comm": {"trigger": {"c0": 1.0, "c1": 0.0}}}, {}, "c2"),
        ({"comm": {"acoustic": {"sound_speed": 0.0, "base_delay_s": 0.0}}}, {}, "sound_speed"),
        ({"switching": {"modes": [adj.tolist(), lonely.tolist()], "dwell_s": [1, 1]}}, {}, "mode 2.*5"),
        ({"switching": {"modes": [adj.tolist()], "dwell_s": [1, 1]}}, {}, "dwell"),
        ({"switching": {"modes": [adj.tolist()], "dwell_s": [1e-5]}}, {}, "dwell"),
        ({"switching": {"modes": [adj.tolist()], "dwell_s": [1], "kind": "random"}}, {}, "kind"),
        ({"switching": {"modes": [adj.tolist()], "dwell_s": [1]}}, {"modes": 3}, "modes"),
        ({}, {"modes": 0}, "modes"),
        ({"actuators": {"tau_max": [100.0, 0.0, 100.0]}}, {}, "tau_max"),
        ({"actuators": {"tau_max": -5.0}}, {}, "tau_max"),
        ({"actuators": {"rate_max": 0.0}}, {}, "rate_max"),
        ({"actuators": {"time_constant": -0.1}}, {}, "time_constant"),
        ({"actuators": {"predictor_input": "both"}}, {}, "predictor_input"),
        ({"anti_windup": {"K_zeta": 0.0}}, {}, "K_zeta"),
        ({"anti_windup": {"K_zeta": [1.0, -1.0, 1.0]}}, {}, "K_zeta"),
    ]


def test_bad_configuration_raises(paper):
    n = 4
    for keys, extra, match in _bad_cases(paper):
        sc = _with(paper, **keys)
        kw = {}
        if extra.get("lost") is True:
            kw["lost"] = np.zeros((n, M, NN), dtype=bool)
        elif extra.get("lost") == "shape":
            kw["lost"] = np.zeros((n, M, M), dtype=bool)
        if "modes" in extra:
            kw["modes"] = np.full(n, extra["modes"])
        with pytest.raises(ValueError, match=match):
            reference_simulate(sc, n_steps=n, dt=DT, **kw)
