"""docs/tutorial.md cannot rot: every ``sh`` command of it runs, in its quick form, and writes
the files it promises.

Each command is a fenced ``sh`` block of one line followed by the line
``*Quick form, run by CI:* `FLAGS` → `FILE` `FILE` ...`` (or ``(as is)`` for no flags); the
commands run in order in one folder (``sweeps/`` linked to the repository's) as new users run
them: in subprocesses with the default device count (every usable core) and a private rates
file, and a persistent compile cache shared across test runs. Each must exit 0 and leave the
files named after the arrow. A block without its quick-form line fails the test, so a command
cannot join the tutorial untested.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import time

import pytest
from conftest import REPO_ROOT

TUTORIAL = REPO_ROOT / "docs" / "tutorial.md"
_BLOCK = re.compile(r"^```sh\n(.*?)\n```\n(.*)$", re.MULTILINE)
_QUICK = re.compile(r"^\*Quick form, run by CI:\* (?:`(?P<flags>[^`]*)`|\(as is\)) →(?P<expect>.*)$")


def tutorial_steps(text: str) -> list[tuple[list[str], list[str]]]:
    """``[(argv, expected files)]`` of the tutorial's ``sh`` blocks, in order, quick flags appended."""
    steps = []
    for match in _BLOCK.finditer(text):
        command, after = match.group(1), match.group(2)
        quick = _QUICK.match(after)
        assert quick, f"the sh block {command!r} of docs/tutorial.md has no '*Quick form, run by CI:*' line"
        argv = shlex.split(command, comments=True)
        assert len(argv) > 1 and argv[0] == "auvjax", f"tutorial command {command!r} must be one auvjax command"
        argv += shlex.split(quick.group("flags") or "")
        steps.append((argv, re.findall(r"`([^`]+)`", quick.group("expect"))))
    return steps


def test_tutorial_is_parsed() -> None:
    steps = tutorial_steps(TUTORIAL.read_text())
    commands = [argv[1] for argv, _ in steps]
    assert commands[0] == "simulate" and {"sweep", "report", "study"} <= set(commands), commands
    assert sum(len(files) for _, files in steps) >= 8
    for image in re.findall(r"!\[[^\]]*\]\((img/[^)]+)\)", TUTORIAL.read_text()):
        path = TUTORIAL.parent / image
        assert path.is_file() and path.stat().st_size < 200_000, path


def test_tutorial_commands_run_in_quick_form(tmp_path) -> None:
    (tmp_path / "sweeps").symlink_to(REPO_ROOT / "sweeps")
    env = dict(os.environ, AUVJAX_RATES=str(tmp_path / "rates.json"), JAX_PLATFORMS="cpu")
    flags = [f for f in env.get("XLA_FLAGS", "").split() if "xla_force_host_platform_device_count" not in f]
    env["XLA_FLAGS"] = " ".join(flags)  # the default, as a new user gets it: one host device per core
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    log = []
    for argv, expected in tutorial_steps(TUTORIAL.read_text()):
        t0 = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "auvjax.cli", *argv[1:]],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
        log.append(f"{time.perf_counter() - t0:5.1f} s  {shlex.join(argv)}")
        assert proc.returncode == 0, (
            f"{shlex.join(argv)} exited {proc.returncode}:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
        )
        missing = [f for f in expected if not (tmp_path / f).is_file()]
        assert not missing, f"{shlex.join(argv)} did not write {missing}"
        if "--dry-run" in argv:
            assert "time: ~" in proc.stdout, proc.stdout
    print("\n".join(log))


@pytest.mark.parametrize(
    "bad", ["```sh\nauvjax simulate\n```\nno quick line\n", "```sh\nls out/\n```\n*Quick form, run by CI:* (as is) →\n"]
)
def test_untested_blocks_are_refused(bad: str) -> None:
    with pytest.raises(AssertionError):
        tutorial_steps(bad)
