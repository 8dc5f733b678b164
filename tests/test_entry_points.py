"""Components of other packages: a law installed as a distribution with an ``auvjax.laws``
entry point is found on the first registry look-up and runs from the CLI; a taken name is
an error; a broken entry point is one line naming it.

"Installed" is what an installer leaves on ``sys.path``: a ``*.dist-info`` folder holding
``METADATA`` and ``entry_points.txt`` beside the package's module (``importlib.metadata``
reads exactly that). The fixture writes one under ``tmp_path``; the subprocess run sees it
through ``PYTHONPATH`` alone, with nothing registered by hand, as a user's installed
package would be.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from auvjax import registry
from auvjax.cli import main
from auvjax.registry import EntryPointError, registered

REPO_ROOT = Path(__file__).resolve().parents[1]

#: The tiny package's one module: a PD law shaped as ``tests/extensions/pd_law.py``.
LAW = """
import dataclasses

import jax.numpy as jnp

from auvjax.declarations import Diagnostic, ParamField
from auvjax.laws import LawOutput
from auvjax.laws._common import surface_error, virtual_control
from auvjax.vehicle import rotate


@dataclasses.dataclass(frozen=True)
class TinyPD:
    buffer_capacity: int = 1
    name = "tinypd"
    feedback = "state"
    observes = False
    PARAMS = (ParamField("kq", "gains.kq", default=2.0, units="s-1", long_name="tiny PD gain"),)
    DIAGNOSTICS = (Diagnostic("tiny_speed_peak", "max", units="m s-1", long_name="peak desired speed"),)

    def message(self, ctrl, eta, nu):
        return rotate(eta[:, 2], nu, axis=1)

    def init(self, params, graph, eta, nu, view):
        return ()

    def step(self, params, graph, ctrl, eta, nu, neighbours, k, dt):
        z1 = surface_error(graph, eta, neighbours)
        alpha = virtual_control(params.gains.extra["kq"], graph, eta[:, 2], z1, neighbours)
        speed = jnp.sqrt(alpha[:, 0] ** 2 + alpha[:, 1] ** 2 + alpha[:, 2] ** 2)
        zero = jnp.zeros(eta.shape[2:], eta.dtype)
        return -params.gains.k2 * (nu - alpha), ctrl, LawOutput(jnp.zeros_like(nu), nu, None, z1, zero, {"tiny_speed_peak": speed})
"""


def _install(site: Path, name: str, entry_points: str, modules: dict[str, str]) -> Path:
    """A distribution ``name`` as an installer leaves it in ``site``: its modules and its dist-info."""
    site.mkdir(parents=True, exist_ok=True)
    for module, text in modules.items():
        (site / f"{module}.py").write_text(text)
    info = site / f"{name}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(entry_points)
    return site


@pytest.fixture
def fresh(monkeypatch):
    """The registry as a new process has it: entry points not loaded yet; the tables and
    ``sys.path``/``sys.modules`` restored afterwards."""
    modules = set(sys.modules)
    with registered():
        monkeypatch.setattr(registry, "_loaded", False)
        yield monkeypatch
    for name in set(sys.modules) - modules:
        if name.startswith("tiny_"):
            del sys.modules[name]


@pytest.fixture
def tiny(tmp_path) -> Path:
    return _install(tmp_path / "site", "tiny_pd_law", "[auvjax.laws]\ntinypd = tiny_pd:TinyPD\n", {"tiny_pd": LAW})


def test_an_installed_law_runs_from_the_cli(fresh, tiny, tmp_path) -> None:
    fresh.syspath_prepend(str(tiny))
    out = tmp_path / "metrics.json"
    argv = ["simulate", "--law", "tinypd", "--duration", "0.05", "--set", "gains.kq=3.0", "--metrics-json", str(out)]
    assert main(argv) == 0  # --law's choices come from the registry, which loads the entry point
    metrics = json.loads(out.read_text())
    assert metrics["tiny_speed_peak"] > 0 and not metrics["diverged"]
    assert ("tinypd", "state") in registry.combinations() and "kq" in registry.param_fields()


def test_registration_through_an_entry_point_is_undone(fresh, tiny) -> None:
    fresh.syspath_prepend(str(tiny))
    registry.load_entry_points()
    assert "tinypd" in registry.law_names()


def test_entry_point_leaves_nothing_behind() -> None:
    assert "tinypd" not in registry.law_names() and "kq" not in registry.param_fields()


def test_an_installed_law_is_discovered_in_a_new_process(tiny, tmp_path) -> None:
    out = tmp_path / "metrics.json"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tiny), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    cmd = [sys.executable, "-m", "auvjax.cli", "simulate", "--law", "tinypd", "--duration", "0.05", "--devices", "1"]
    proc = subprocess.run(
        [*cmd, "--metrics-json", str(out)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(out.read_text())["tiny_speed_peak"] > 0


def test_a_broken_entry_point_is_one_line(fresh, tmp_path, capsys) -> None:
    site = _install(tmp_path / "site", "tiny_broken", "[auvjax.laws]\nbroken = tiny_missing:Law\n", {})
    fresh.syspath_prepend(str(site))
    with pytest.raises(EntryPointError, match=r"^entry point broken = tiny_missing:Law \(group auvjax.laws\) failed"):
        registry.load_entry_points()
    assert main(["simulate", "--duration", "0.05"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "entry point broken = tiny_missing:Law" in err and "ModuleNotFoundError" in err


def test_an_entry_point_may_not_take_a_builtin_name(fresh, tmp_path) -> None:
    law = LAW.replace('name = "tinypd"', 'name = "pndsc"')
    site = _install(tmp_path / "site", "tiny_clash", "[auvjax.laws]\npndsc = tiny_clash:TinyPD\n", {"tiny_clash": law})
    fresh.syspath_prepend(str(site))
    with pytest.raises(
        EntryPointError, match=r"pndsc = tiny_clash:TinyPD .*law 'pndsc' with state feedback is already"
    ):
        registry.load_entry_points()


@pytest.mark.parametrize(
    ("register", "what"),
    [
        (lambda **kw: registry.register_law("pndsc", object, "state", **kw), "law 'pndsc' with state feedback"),
        (lambda **kw: registry.register_vehicle("infante", object, **kw), "vehicle 'infante'"),
        (lambda **kw: registry.register_actuator("thrusters", object, **kw), "actuator 'thrusters'"),
        (lambda **kw: registry.register_channel("perfect", object, **kw), "channel 'perfect'"),
    ],
)
def test_a_taken_name_is_an_error_unless_replaced(register, what) -> None:
    with registered():
        with pytest.raises(ValueError, match=f"^{what} is already registered .*pass replace=True") as info:
            register()
        assert "\n" not in str(info.value)
        register(replace=True)  # deliberate
    with pytest.raises(ValueError, match="already registered"):  # the block was undone: the built-in is back
        register()


def test_registering_the_same_component_again_is_no_change() -> None:
    from auvjax.laws import PNDSC

    registry.register_law("pndsc", PNDSC, "state")
    assert registry.law_class("pndsc", "state") is PNDSC
