"""A new user's first hour: every core by default, the right command for every config file,
``auvjax`` alone, no internal references in user-facing text, measured dry-run estimates."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
import warnings

import pytest
from conftest import REPO_ROOT

from auvjax import sharding
from auvjax.cli import build_parser, main
from auvjax.configkind import KINDS, apply_sets, detect_kind
from auvjax.sweep import load_sweep
from auvjax.sweep.plan import duration_text

SHIPPED = sorted((REPO_ROOT / "sweeps").glob("*/*.toml"))
RUNS = {
    "sweep": ["sweep", "{}", "--dry-run"],
    "study": ["study", "ultimate-bound", "{}", "--out", "{out}"],
    "tune": ["tune", "{}", "--out", "{out}"],
}


def test_auvjax_alone_lists_the_commands(capsys) -> None:
    assert main([]) == 0
    out = capsys.readouterr().out
    for command in ("simulate", "sweep", "report", "figures", "study", "tune"):
        assert re.search(rf"^  {command} +\S", out, re.MULTILINE), out
    assert "auvjax simulate --plot out/" in out and "docs/tutorial.md" in out


def test_shipped_files_declare_their_kind_and_command() -> None:
    assert {p.parent.name for p in SHIPPED} == set(KINDS)
    for path in SHIPPED:
        text = path.read_text()
        kind = path.parent.name
        assert text.startswith("# Question: "), path
        assert f'kind = "{kind}"' in text, path
        header = text[: text.index("kind =")]
        assert f"auvjax {kind} " in header and f"sweeps/{kind}/{path.name}" in header, path


@pytest.mark.parametrize("path", SHIPPED, ids=[f"{p.parent.name}/{p.name}" for p in SHIPPED])
@pytest.mark.parametrize("declared", [True, False], ids=["declared", "by-keys"])
def test_a_file_of_another_kind_names_its_command(path, declared, tmp_path, capsys) -> None:
    kind = path.parent.name
    if not declared:
        copy = tmp_path / path.name
        copy.write_text(re.sub(r"^kind = .*$", "", path.read_text(), flags=re.MULTILINE))
        path = copy
        if detect_kind(tomllib.loads(copy.read_text())) == (None, []):
            pytest.skip("its keys are common to several kinds (e.g. only [axes]): the command's own checks apply")
    for other, argv in RUNS.items():
        if other == kind:
            continue
        args = [a.format(path, out=tmp_path / "o") for a in argv]
        assert main(args) == 2
        lines = capsys.readouterr().err.splitlines()
        assert len(lines) == 1, lines
        assert f"is a {kind} file" in lines[0] and f"not a {other} file" in lines[0], lines[0]
        assert f"run it with `auvjax {kind} " in lines[0] and str(path) in lines[0], lines[0]
        assert not (tmp_path / "o").exists()


def test_kind_values_and_detection(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('kind = "swep"\n[axes]\nk1 = [1.0]\n')
    assert main(["sweep", str(bad), "--dry-run"]) == 2
    assert "kind = 'swep': give one of 'sweep', 'study', 'tune'" in capsys.readouterr().err
    assert detect_kind({"axes": {}, "duration": 2.0}) == (None, [])  # keys every kind may have
    assert detect_kind({"train": {}, "law": "pndsc"}) == ("tune", ["train"])
    assert detect_kind({"seeds": 4, "save": {}}) == (None, [])  # two kinds' keys: not told
    sweep = tmp_path / "s.toml"
    sweep.write_text('kind = "sweep"\nduration = 0.01\n[axes]\nk1 = [1.0, 2.0]\n')
    plain = tmp_path / "p.toml"
    plain.write_text("duration = 0.01\n[axes]\nk1 = [1.0, 2.0]\n")
    assert load_sweep(sweep).identity == load_sweep(plain).identity  # the declaration is no run setting


def test_set_changes_keys_of_the_file(tmp_path, capsys) -> None:
    data = {"duration": 100.0, "axes": {"seed": {"count": 200}}}
    out = apply_sets(data, ["duration=2", "axes.seed.count=8", "law=ndsc", "set.time.tail_window=1.0"], ValueError)
    assert out == {"duration": 2, "axes": {"seed": {"count": 8}}, "law": "ndsc", "set": {"time": {"tail_window": 1.0}}}
    assert data["axes"]["seed"]["count"] == 200
    with pytest.raises(ValueError, match="is not a table"):
        apply_sets(data, ["duration.x=1"], ValueError)
    laws = REPO_ROOT / "sweeps" / "sweep" / "laws.toml"
    sweep = load_sweep(laws, ("duration=2", "axes.seed.count=8"))
    assert sweep.n_runs == 24 and sweep.duration == 2 and "--set duration=2" in sweep.text
    assert main(["sweep", str(laws), "--dry-run", "--set", "nonsense"]) == 2
    assert "expected KEY=VALUE" in capsys.readouterr().err


def test_help_texts_name_no_internal_tracking() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    texts = [parser.format_help()] + [p.format_help() for p in sub.choices.values()]
    texts += [q.format_help() for q in sub.choices["study"]._subparsers._group_actions[0].choices.values()]
    for text in texts:
        assert not re.search(r"\bissue\b|#\d+\b", text, re.IGNORECASE), text
    for path in [*(REPO_ROOT / "auvjax").rglob("*.py"), *(REPO_ROOT / "sweeps").rglob("*.toml")]:
        assert not re.search(r"\bissues? \d+", path.read_text(), re.IGNORECASE), path


def test_duration_text() -> None:
    assert duration_text(42.4) == "42 s"
    assert duration_text(450) == "7.5 min"
    assert duration_text(9.3 * 3600) == "9.3 h"
    assert duration_text(386 * 86400) == "386 days"
    assert duration_text(1e12).endswith("years")


def test_dry_run_estimates_from_the_last_measured_rate(tmp_path, monkeypatch, capsys) -> None:
    from auvjax.sweep import rates

    monkeypatch.setenv("AUVJAX_RATES", str(tmp_path / "rates.json"))
    path = REPO_ROOT / "sweeps" / "sweep" / "paper_gains.toml"
    assert main(["sweep", str(path), "--dry-run", "--compile-cache", "off"]) == 0
    assert "a nominal guess" in capsys.readouterr().out
    sweep = load_sweep(path)
    rates.record_rate(sweep, "cpu", 2, run_steps=10**7, run_s=0.5)  # too short to count
    assert not (tmp_path / "rates.json").exists()
    rates.record_rate(sweep, "cpu", 2, run_steps=6 * 10**7, run_s=10.0)
    assert rates.measured_rate(sweep, "cpu")["run_steps_per_s_per_device"] == 3e6
    assert main(["sweep", str(path), "--dry-run", "--compile-cache", "off"]) == 0
    line = next(s for s in capsys.readouterr().out.splitlines() if "time:" in s)
    assert "at 3e+06 run-steps/s per cpu device" in line and "measured by the last float32 state feedback sweep" in line
    laws = load_sweep(REPO_ROOT / "sweeps" / "sweep" / "laws.toml")  # state + output: the nearest record
    assert rates.measured_rate(laws, "cpu")["feedback"] == "state"
    monkeypatch.setenv("AUVJAX_RATES", "off")
    assert rates.measured_rate(sweep, "cpu") is None


def test_warns_once_when_a_batch_runs_on_one_of_several_cores(monkeypatch) -> None:
    monkeypatch.setattr(sharding, "_state", {"chosen": False, "warned": False})
    monkeypatch.setattr(sharding, "usable_cores", lambda: 4)
    monkeypatch.setenv("XLA_FLAGS", "")
    import jax

    if len(jax.local_devices()) != 1:
        pytest.skip("this test process has several devices")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sharding.warn_if_one_core(1)  # a single run: nothing to split
        sharding.warn_if_one_core(64)
        sharding.warn_if_one_core(64)
    assert [w.category for w in caught] == [sharding.OneCoreWarning]
    assert "use_host_devices(4)" in str(caught[0].message)
    monkeypatch.setattr(sharding, "_state", {"chosen": False, "warned": False})
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=1")  # a chosen count
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sharding.warn_if_one_core(64)
    assert caught == []


def _dry_run_devices(*extra: str) -> str:
    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS="")
    cmd = [sys.executable, "-m", "auvjax.cli", "sweep", "sweeps/sweep/laws.toml", "--dry-run", *extra]
    proc = subprocess.run(cmd, cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    return next(s for s in proc.stdout.splitlines() if "devices:" in s)


def test_commands_use_every_core_by_default() -> None:
    cores = sharding.usable_cores()
    assert _dry_run_devices().strip().startswith(f"devices: {cores} x cpu")
    assert _dry_run_devices("--devices", "1").strip().startswith("devices: 1 x cpu")


def test_every_command_has_devices() -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    helps = {name: p.format_help() for name, p in sub.choices.items() if name != "study"}
    helps["study ultimate-bound"] = (
        sub.choices["study"]._subparsers._group_actions[0].choices["ultimate-bound"].format_help()
    )
    for name, text in helps.items():
        assert "--devices N" in text, name
