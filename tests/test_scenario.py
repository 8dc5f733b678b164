"""Scenarios (docs/model.md §2-6, §12): the built-in paper scenario, JSON round trip, --set
overrides, and validation (every problem reported, in one clear message, before tracing)."""

from __future__ import annotations

import hashlib
import json
import re

import numpy as np
import pytest
from conftest import REPO_ROOT

import auvjax
from auvjax import ScenarioError
from auvjax.engine import run_batch


def _problems(sc: dict) -> str:
    with pytest.raises(ScenarioError) as info:
        auvjax.validate(sc)
    return str(info.value)


# ---------------------------------------------------------------------------------------
# built-in scenario, load/save
# ---------------------------------------------------------------------------------------


#: SHA-256 of the published paper scenario (the project's ``scenarios/paper.json``, from which
#: ``auvjax/scenarios/paper.json`` was copied) as ``json.dumps(..., sort_keys=True)``: an edit of
#: the shipped file, a value or a note, fails here.
PAPER_SHA256 = "d5aae494e74eef8e0c7448e036d1184343c9ae73142ca7e1023668178aa9dce5"


def test_builtin_paper_is_the_published_json() -> None:
    path = REPO_ROOT / "auvjax" / "scenarios" / "paper.json"
    data = json.loads(path.read_text())
    assert hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest() == PAPER_SHA256
    assert auvjax.paper_scenario() == data
    assert auvjax.load_scenario(path) == auvjax.paper_scenario()


def test_paper_scenario_values(paper: dict) -> None:
    """docs/model.md §12 values, independent of the shipped JSON file."""
    auvjax.validate(paper)  # returns without raising
    assert (paper["n_followers"], paper["n_leaders"]) == (5, 3)
    g = paper["gains"]
    assert g["k1"] == [5.0] * 3 and g["k2"] == g["xi"] == [2000.0, 2500.0, 800.0]
    assert (g["Gamma"], g["kappa"], g["gamma_filter"], g["td_steps"]) == (1e4, 0.01, 0.02, 1)
    assert g["K1_observer"] == [21.9, 21.8, 21.8] and g["K2_observer"] == [118.1, 115.5, 116.0]
    assert paper["model"]["m"] == [200.0, 250.0, 80.0]
    assert paper["model"]["damping_linear"] == [70.0, 100.0, 50.0]
    assert paper["model"]["damping_quadratic"] == [100.0, 200.0, 100.0]
    assert paper["leaders"]["offsets"] == [[10.0, 0.0, 0.0], [-5.0, 8.0, 0.0], [-5.0, -8.0, 0.0]]
    assert paper["disturbance"]["rate_c"] == [0.2] * 3 and paper["disturbance"]["stationary_std"] == [20.0, 20.0, 10.0]
    assert paper["time"] == {"dt": 0.001, "duration": 100.0, "tail_window": 20.0}
    assert np.array(paper["nn"]["input_weights"]).shape == (10, 7)
    # F1 <- L6, F2; F2 <- L7, F3; F3 <- L8, F4; F4 <- F1, F5; F5 <- F3, F4 (1-based nodes).
    a = np.array(paper["adjacency"])
    senders = {i + 1: (np.nonzero(a[i])[0] + 1).tolist() for i in range(5)}
    assert senders == {1: [2, 6], 2: [3, 7], 3: [4, 8], 4: [1, 5], 5: [3, 4]}
    assert not a[5:].any()


def test_paper_scenario_is_a_fresh_copy() -> None:
    a = auvjax.paper_scenario()
    a["gains"]["kappa"] = 0.9
    assert auvjax.paper_scenario()["gains"]["kappa"] == 0.01
    assert auvjax.load_scenario("paper") == auvjax.paper_scenario()


def test_save_load_round_trip(tmp_path, paper: dict) -> None:
    changed = auvjax.apply_overrides(paper, ["gains.kappa=0.25", "model.m=[[210, 250, 80]]"])
    path = tmp_path / "s.json"
    auvjax.save_scenario(changed, path)
    back = auvjax.load_scenario(path)
    assert back == changed
    assert back["gains"]["kappa"] == 0.25
    assert json.loads(path.read_text()) == changed  # plain JSON, same key names
    assert set(back) == set(paper)


def test_load_errors(tmp_path) -> None:
    with pytest.raises(
        ScenarioError, match=r"neither a shipped scenario \(paper, thrust_limited\) nor an existing JSON file"
    ):
        auvjax.load_scenario(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ScenarioError, match="not valid JSON"):
        auvjax.load_scenario(bad)
    arr = tmp_path / "list.json"
    arr.write_text("[1, 2]")
    with pytest.raises(ScenarioError, match="must be a JSON object"):
        auvjax.load_scenario(arr)


# ---------------------------------------------------------------------------------------
# overrides
# ---------------------------------------------------------------------------------------


def test_overrides_dotted_keys_and_json_values(paper: dict) -> None:
    adj = np.array(paper["adjacency"])
    adj[3, 5] = 1  # F4 also hears L6
    out = auvjax.apply_overrides(
        paper,
        [
            "gains.kappa=0.5",
            "gains.k1=[1, 2, 3]",
            "time.dt=2e-3",
            'name="mine"',
            f"adjacency={json.dumps(adj.tolist())}",
            "gains.td_steps=4",
        ],
    )
    assert out["gains"]["kappa"] == 0.5
    assert out["gains"]["k1"] == [1, 2, 3]
    assert out["time"]["dt"] == 2e-3
    assert out["name"] == "mine"
    assert out["adjacency"] == adj.tolist()
    assert out["gains"]["td_steps"] == 4 and isinstance(out["gains"]["td_steps"], int)
    auvjax.validate(out)
    # The input is not modified.
    assert paper["gains"]["kappa"] == 0.01 and paper["adjacency"][3][5] == 0
    # Later assignments win.
    assert auvjax.apply_overrides(paper, ["gains.kappa=0.1", "gains.kappa=0.2"])["gains"]["kappa"] == 0.2


def test_override_unknown_key_lists_valid_keys(paper: dict) -> None:
    with pytest.raises(ScenarioError) as info:
        auvjax.apply_overrides(paper, ["gains.kapa=0.5"])
    msg = str(info.value)
    assert "'kapa'" in msg and "valid keys" in msg
    for key in paper["gains"]:
        assert key in msg
    with pytest.raises(ScenarioError) as info:
        auvjax.apply_overrides(paper, ["gainz.kappa=0.5"])
    msg = str(info.value)
    assert "'gainz'" in msg and "top level" in msg
    for key in ("gains", "model", "adjacency", "time"):
        assert f"'{key}'" in msg


@pytest.mark.parametrize("item", ["gains.kappa=abc", "gains.kappa=", "gains.k1=[1, 2"])
def test_override_bad_json_value(paper: dict, item: str) -> None:
    with pytest.raises(ScenarioError, match="is not a JSON value"):
        auvjax.apply_overrides(paper, [item])


def test_override_missing_equals(paper: dict) -> None:
    with pytest.raises(ScenarioError, match="expected KEY=JSON_VALUE"):
        auvjax.apply_overrides(paper, ["gains.kappa"])


def test_scenario_error_is_value_error() -> None:
    assert issubclass(ScenarioError, ValueError)


# ---------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------


def _adjacency(edges: dict[int, list[int]], n: int = 8) -> list[list[float]]:
    """Adjacency from 1-based ``receiver: [senders]``."""
    a = np.zeros((n, n))
    for i, js in edges.items():
        for j in js:
            a[i - 1, j - 1] = 1.0
    return a.tolist()


def test_assumption1_violation_names_followers(paper: dict) -> None:
    # F4 <- F5 and F5 <- F4 only: nobody upstream of them hears a leader.
    paper["adjacency"] = _adjacency({1: [2, 6], 2: [3, 7], 3: [8], 4: [5], 5: [4]})
    msg = _problems(paper)
    assert "Assumption 1" in msg
    assert re.search(r"\bF4, F5\b", msg), msg
    assert "F1" not in msg and "F2" not in msg and "F3" not in msg


def test_isolated_follower(paper: dict) -> None:
    a = np.array(paper["adjacency"])
    a[1] = 0  # F2 hears nobody
    paper["adjacency"] = a.tolist()
    msg = _problems(paper)
    assert "F2" in msg and "no neighbour" in msg


def test_self_loop(paper: dict) -> None:
    a = np.array(paper["adjacency"])
    a[2, 2] = 1
    paper["adjacency"] = a.tolist()
    msg = _problems(paper)
    assert "self-loop" in msg and "[3]" in msg


def test_nonzero_leader_row(paper: dict) -> None:
    a = np.array(paper["adjacency"])
    a[6, 0] = 1  # leader L7 hears F1
    paper["adjacency"] = a.tolist()
    msg = _problems(paper)
    assert "leader rows" in msg and "must be zero" in msg


def test_negative_weight(paper: dict) -> None:
    a = np.array(paper["adjacency"], float)
    a[0, 1] = -1.0
    paper["adjacency"] = a.tolist()
    assert "negative" in _problems(paper)


def test_weighted_adjacency_accepted(paper: dict) -> None:
    paper["adjacency"] = (np.array(paper["adjacency"]) * 0.5).tolist()
    auvjax.validate(paper)


@pytest.mark.parametrize(
    "override,fragment",
    [
        ("adjacency=[[0, 1], [1, 0]]", "adjacency has shape (2, 2); expected (8, 8)"),
        ("gains.k1=[1, 2, 3, 4]", "gains.k1 has shape (4,)"),
        ("gains.Gamma=[1, 2]", "gains.Gamma has shape (2,)"),
        ("initial.eta=[[0, 0, 0]]", "initial.eta has shape (1, 3); expected (5, 3)"),
        ("initial.nu=[0, 0, 0]", "initial.nu has shape (3,); expected (5, 3)"),
        ("leaders.offsets=[[0, 0, 0]]", "leaders.offsets has shape (1, 3); expected (3, 3)"),
        ("nn.input_weights=[[0, 0, 0, 0, 0, 0, 0]]", "nn.input_weights has shape (1, 7); expected (10, 7)"),
        ("model.m=[[200, 250, 80], [200, 250, 80]]", "model.m has shape (2, 3)"),
    ],
)
def test_shape_errors(paper: dict, override: str, fragment: str) -> None:
    msg = _problems(auvjax.apply_overrides(paper, [override]))
    assert fragment in msg, msg


@pytest.mark.parametrize(
    "override,fragment",
    [
        ("model.m=[0, 250, 80]", "model.m must be > 0"),
        ("model.m=-1", "model.m must be > 0"),
        ("model.damping_linear=[-1, 0, 0]", "model.damping_linear must be >= 0"),
        ("gains.k1=[5, -1, 5]", "gains.k1 must be > 0"),
        ("gains.k2=0", "gains.k2 must be > 0"),
        ("gains.xi=[2000, 0, 800]", "gains.xi must be > 0"),
        ("gains.Gamma=0", "gains.Gamma must be > 0"),
        ("gains.gamma_filter=-0.02", "gains.gamma_filter must be > 0"),
        ("gains.K1_observer=[0, 21.8, 21.8]", "Hurwitz (need every K1, K2 entry > 0): K1=0, K2=118.1"),
        ("gains.K2_observer=[118.1, -5, 116]", "Hurwitz (need every K1, K2 entry > 0): K1=21.8, K2=-5"),
        ("gains.K2_observer=[118.1, 115.5]", "gains.K1_observer/K2_observer have shapes (3,)/(2,)"),
        ("time.dt=0", "time.dt must be a number > 0"),
        ("time.dt=-0.001", "time.dt must be a number > 0"),
        ("time.duration=0", "time.duration must be a number > 0"),
        ("time.duration=-5", "time.duration must be a number > 0"),
        ("gains.kappa=1.0", "gains.kappa must lie in [0, 1)"),
        ("gains.kappa=1.5", "gains.kappa must lie in [0, 1)"),
        ("gains.kappa=-0.1", "gains.kappa must lie in [0, 1)"),
        ("gains.td_steps=0", "gains.td_steps must be an integer >= 1"),
        ("gains.td_steps=-2", "gains.td_steps must be an integer >= 1"),
        ("gains.td_steps=1.5", "gains.td_steps must be an integer >= 1"),
        ("disturbance.rate_c=0", "disturbance.rate_c must be > 0"),
    ],
)
def test_value_errors(paper: dict, override: str, fragment: str) -> None:
    msg = _problems(auvjax.apply_overrides(paper, [override]))
    assert fragment in msg, msg
    # Problems are joined by "; " (a shape message has its own "; expected").
    assert msg.count("; ") == msg.count("; expected"), f"only one problem expected: {msg}"


def test_kappa_zero_allowed(paper: dict) -> None:
    auvjax.validate(auvjax.apply_overrides(paper, ["gains.kappa=0.0"]))


def test_every_problem_in_one_message(paper: dict) -> None:
    bad = auvjax.apply_overrides(
        paper,
        [
            "model.m=[0, 250, 80]",
            "gains.k1=-1",
            "gains.kappa=1.2",
            "gains.td_steps=0",
            "time.dt=0",
            "time.duration=-1",
            "initial.eta=[[0, 0, 0]]",
        ],
    )
    a = np.array(bad["adjacency"])
    a[0, 0] = 1  # self-loop at node 1
    a[3:5] = 0
    a[3, 4] = a[4, 3] = 1  # F4 <-> F5 only
    bad["adjacency"] = a.tolist()
    msg = _problems(bad)
    fragments = [
        "self-loops at nodes [1]",
        "Assumption 1 violated: followers F4, F5",
        "model.m must be > 0",
        "gains.k1 must be > 0",
        "gains.kappa must lie in [0, 1)",
        "gains.td_steps must be an integer >= 1",
        "time.dt must be a number > 0",
        "time.duration must be a number > 0",
        "initial.eta has shape (1, 3)",
    ]
    missing = [f for f in fragments if f not in msg]
    assert not missing, f"missing {missing} in: {msg}"


def test_simulate_rejects_before_tracing(paper: dict) -> None:
    """An invalid scenario raises ScenarioError from simulate() and compiles nothing."""
    bad = auvjax.apply_overrides(paper, ["gains.kappa=1.2"])
    before = run_batch._cache_size()
    with pytest.raises(ScenarioError, match="kappa"):
        auvjax.simulate(bad, duration=0.01)
    paper["adjacency"] = _adjacency({1: [2, 6], 2: [3, 7], 3: [8], 4: [5], 5: [4]})
    with pytest.raises(ScenarioError, match="F4, F5"):
        auvjax.simulate(paper, duration=0.01)
    assert run_batch._cache_size() == before


# ---------------------------------------------------------------------------------------
# batch validation
# ---------------------------------------------------------------------------------------


def test_batch_kappa_out_of_range(paper: dict) -> None:
    before = run_batch._cache_size()
    with pytest.raises(ScenarioError, match=r"kappa.*\[0, 1\)"):
        auvjax.simulate_batch(paper, {"kappa": np.array([0.01, 1.2, 0.5])}, duration=0.01)
    assert run_batch._cache_size() == before


def test_batch_nonpositive_values(paper: dict) -> None:
    with pytest.raises(ScenarioError) as info:
        auvjax.simulate_batch(
            paper,
            {"Gamma": np.array([1e4, 0.0]), "model.mass": np.array([[200, 250, 80], [200, -1, 80]])},
            duration=0.01,
        )
    msg = str(info.value)
    assert "Gamma" in msg and "model.mass" in msg and "runs [1]" in msg


def test_batch_adjacency_assumption1(paper: dict) -> None:
    good = np.array(paper["adjacency"], float)
    bad = np.array(_adjacency({1: [2, 6], 2: [3, 7], 3: [8], 4: [5], 5: [4]}))
    with pytest.raises(ScenarioError, match=r"run 1: Assumption 1 violated \(F4, F5\)"):
        auvjax.simulate_batch(paper, {"adjacency": np.stack([good, bad])}, duration=0.01)


def test_batch_td_steps(paper: dict) -> None:
    with pytest.raises(ScenarioError, match="td_steps"):
        auvjax.simulate_batch(paper, {"td_steps": np.array([1, 0])}, duration=0.01)
    with pytest.raises(ScenarioError, match="td_steps"):
        auvjax.simulate_batch(paper, {"td_steps": np.array([1, 4])}, duration=0.01, buffer_capacity=2)


# ---------------------------------------------------------------------------------------
# any JSON type at any key: one line naming the key, never another exception
# ---------------------------------------------------------------------------------------


def _key_paths(node: dict, prefix: tuple[str, ...] = ()):
    for key, value in node.items():
        yield (*prefix, key)
        if isinstance(value, dict):
            yield from _key_paths(value, (*prefix, key))


_ODD_VALUES = [None, "x", True, {}, {"a": 1}, [], [1, 2], [[None]], [True, 1, 2], -1, 0, 2.5, 1e308, float("nan")]


def _named(path: tuple[str, ...], msg: str) -> bool:
    name = ".".join(path)
    if path[-1] in ("K1_observer", "K2_observer"):
        return name in msg or "gains.K1_observer/K2_observer" in msg
    if path[0] in ("n_followers", "n_leaders"):  # a count that disagrees with the arrays: their shapes are named
        return name in msg or " followers + " in msg
    return name in msg


@pytest.mark.filterwarnings("ignore:overflow encountered in cast")  # 1e308 as float32 in params_from_scenario
@pytest.mark.parametrize("path", list(_key_paths(auvjax.paper_scenario())), ids=".".join)
def test_any_value_at_any_key_is_one_line_naming_it(path: tuple[str, ...]) -> None:
    from auvjax.params import params_from_scenario

    for value in [*_ODD_VALUES, "__delete__"]:
        sc = auvjax.paper_scenario()
        node = sc
        for key in path[:-1]:
            node = node[key]
        if value == "__delete__":
            if path == ("model", "restoring"):
                continue  # optional for validate (default 0); see the lead's note on params_from_scenario
            del node[path[-1]]
        else:
            node[path[-1]] = value
        try:
            auvjax.validate(sc)
        except ScenarioError as exc:
            msg = str(exc)
            assert "\n" not in msg, msg
            assert _named(path, msg), f"{path}={value!r}: {msg}"
            continue
        params_from_scenario(sc)  # accepted scenarios build their parameters


@pytest.mark.parametrize("data", [None, "paper", [1, 2], 3])
def test_validate_non_object(data) -> None:
    with pytest.raises(ScenarioError, match="must be a JSON object"):
        auvjax.validate(data)


@pytest.mark.parametrize(
    ("override", "fragment"),
    [
        ('gains="x"', "gains must be a table (JSON object) with keys k1, k2, xi"),
        ("model=null", "model must be a table (JSON object) with keys m, damping_linear"),
        ('gains.kappa="x"', "gains.kappa must be a number or a list of numbers, one of [(), (5,)] (got 'x')"),
        ("gains.k1=null", "gains.k1 must be a number or a list of numbers"),
        ("time.dt=true", "time.dt must be a number > 0 (got True)"),
        ("time.dt=Infinity", "time.dt must be a finite number > 0 (got inf)"),
        ("n_followers=2.5", "n_followers must be an integer >= 1 (got 2.5)"),
        ("nn.n_hidden=3", "nn.input_weights has shape (10, 7); expected (3, 7) for nn.n_hidden = 3"),
        ("initial.eta=NaN", "initial.eta has shape ()"),
        ("gains.K1_observer=1e308", None),  # huge but > 0: Hurwitz (no overflow warning either)
    ],
)
def test_wrong_types_one_problem(paper: dict, override: str, fragment: str | None) -> None:
    sc = auvjax.apply_overrides(paper, [override])
    if fragment is None:
        auvjax.validate(sc)
        return
    msg = _problems(sc)
    assert fragment in msg and "\n" not in msg, msg


def test_override_through_a_non_table(paper: dict) -> None:
    with pytest.raises(ScenarioError, match=r"gains is 'x', not a table with key 'kappa'"):
        auvjax.apply_overrides(paper, ['gains="x"', "gains.kappa=0.5"])


def test_load_not_utf8(tmp_path) -> None:
    path = tmp_path / "latin1.json"
    path.write_bytes(b'{\n  "name": "caf\xe9"\n}\n')
    with pytest.raises(ScenarioError, match=r"not UTF-8 text \(byte 0xe9 on line 2\); save the file with UTF-8"):
        auvjax.load_scenario(path)


def test_sweep_toml_not_utf8(tmp_path) -> None:
    from auvjax.sweep.toml import SweepError, read_toml

    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "ok"\ndescription = "caf\xe9"\n')
    with pytest.raises(SweepError, match=r"latin1.toml: not UTF-8 text \(byte 0xe9 on line 2\)"):
        read_toml(path)


# ---------------------------------------------------------------------------------------
# horizon and memory (shared with the CLI and the sweep files)
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("duration", "dt", "key", "fragment"),
    [
        (float("inf"), 0.001, "duration", "duration must be a finite number > 0 (got inf)"),
        (100.0, float("nan"), "dt", "dt must be a finite number > 0 (got nan)"),
        (0.0, 0.001, "duration", "duration must be a number > 0 (got 0.0)"),
        ("1", 0.001, "duration", "duration must be a number > 0 (got '1')"),
        (1.0, 2.0, "duration", "duration (1) is shorter than one step dt (2)"),
        (1e9, 0.001, "duration", "is 1e+12 steps, more than the 2147483647 a run can take"),
        (100.0, 1e-300, "duration", "shorten duration or enlarge dt"),
        (1e308, 1e-308, "duration", "steps, more than"),
    ],
)
def test_horizon_problems(duration, dt, key, fragment) -> None:
    from auvjax.scenario import check_horizon, horizon_problems

    problems = horizon_problems(duration, dt)
    assert len(problems) == 1 and problems[0][0] == key and fragment in problems[0][1], problems
    with pytest.raises(ScenarioError, match=re.escape(fragment)):
        check_horizon(duration, dt)


def test_horizon_accepted_and_step_count() -> None:
    from auvjax.core import n_steps_for
    from auvjax.scenario import MAX_STEPS, check_horizon, horizon_problems

    for duration, dt in [(100.0, 0.001), (1.0, 1.0), (0.0015, 0.001), (MAX_STEPS * 0.001, 0.001)]:
        assert horizon_problems(duration, dt) == []
        assert check_horizon(duration, dt) == n_steps_for(duration, dt)
    assert horizon_problems(0, -1, "time.duration", "time.dt") == [
        ("time.duration", "time.duration must be a number > 0 (got 0)"),
        ("time.dt", "time.dt must be a number > 0 (got -1)"),
    ]


def test_td_steps_buffer_beyond_memory(paper: dict) -> None:
    from auvjax.scenario import memory_limit, td_buffer_bytes

    assert td_buffer_bytes(5, 10, 1, 4) == 5 * 11 * 3 * 4
    td = memory_limit() // td_buffer_bytes(5, 10, 1, 4) + 1
    msg = _problems(auvjax.apply_overrides(paper, [f"gains.td_steps={td}"]))
    assert f"gains.td_steps = {td} needs a" in msg and "use a smaller gains.td_steps" in msg, msg
    auvjax.validate(auvjax.apply_overrides(paper, [f"gains.td_steps={td - 1}"]))


def test_records_bytes() -> None:
    from auvjax.scenario import records_bytes

    # t + 8 arrays (M x 3) + leaders (L x 3), per sample; output feedback adds eta_hat.
    assert records_bytes(5, 3, 10, 4) == 10 * (1 + 8 * 15 + 9) * 4
    assert records_bytes(5, 3, 10, 8, output_feedback=True) == 10 * (1 + 9 * 15 + 9) * 8


def test_set_values_and_the_run_spec() -> None:
    from auvjax.experiment import ConfigError, parse_run_spec
    from auvjax.scenario import apply_overrides, paper_scenario, set_values
    from auvjax.sweep.toml import SweepError
    from auvjax.tune.config import ConfigError as TuneConfigError

    paper = paper_scenario()
    out = set_values(paper, {"gains.kappa": 0.5, "time.dt": 0.002})
    assert out["gains"]["kappa"] == 0.5 and out["time"]["dt"] == 0.002 and paper["gains"]["kappa"] != 0.5
    assert out == apply_overrides(paper, ["gains.kappa=0.5", "time.dt=0.002"])
    with pytest.raises(ScenarioError, match=r"set\.gains\.nope: no key 'nope' at gains"):
        set_values(paper, {"gains.nope": 1.0}, "set.")
    assert SweepError is ConfigError is TuneConfigError and issubclass(ConfigError, ScenarioError)
    spec = parse_run_spec({"set": {"gains": {"kappa": 0.5}}, "law": ["pndsc", "ndsc"], "duration": 2})
    assert spec.scenario["gains"]["kappa"] == 0.5 and spec.controllers == (("pndsc", "state"), ("ndsc", "state"))
    assert spec.n_steps == 2000 and spec.overridden("gains.kappa")
    with pytest.raises(
        ConfigError, match=r"--dt must be a number > 0 \(got 0\.0\); --seed must lie in 0\.\.4294967295 \(got -1\)"
    ):
        parse_run_spec({"seed": -1, "dt": 0.0}, names={"seed": "--seed", "dt": "--dt"})
    with pytest.raises(ConfigError, match=r"ndsc/output: output feedback exists for law 'pndsc' only"):
        parse_run_spec({"law": "ndsc", "feedback": "output"})


def test_set_of_a_missing_key_names_the_table_it_is_under() -> None:
    """``--set comm.delay=5``: ``comm`` is a table of the channel (absent from the paper scenario), so
    the message names the keys of ``comm``, not the scenario's top level."""
    sc = auvjax.paper_scenario()
    with pytest.raises(
        ScenarioError, match=r"--set comm\.delay: no key 'delay' in comm; valid keys there: \[.*'delay_steps'"
    ):
        auvjax.apply_overrides(sc, ["comm.delay=5"])
    with pytest.raises(ScenarioError, match=r"no key 'q' in comm\.loss; valid keys there: \['loss_bad', 'loss_good'"):
        auvjax.apply_overrides(sc, ["comm.loss.q=1"])
    with pytest.raises(ScenarioError, match=r"no key 'kq' at gains; valid keys there: \[.*'anti_windup'.*'c_obs'"):
        auvjax.apply_overrides(sc, ["gains.kq=1"])
