"""Run folders (:mod:`auvjax.runfolder`) for the study and tune wings: a folder in use, a folder
of another config, a finished folder rerun, a full disk; each ends in one line and exit 2, or
in a rerun that rewrites nothing.

The refusals come before any simulation; one tiny tuning run (2 iterations of 0.3 s, no
validation) is shared by the tune cases, and one tiny study (test_study.py's) is run once. The
sweep wing's cases are in test_store_faults.py.
"""

from __future__ import annotations

import errno
import json
from pathlib import Path

import pytest
from test_study import TINY

import auvjax._io
from auvjax.cli import main
from auvjax.runfolder import LOCK, FolderKind, folder_lock, identity_of

STUDY = TINY  # the tiny study of test_study.py

TUNE = """
[train]
duration = 0.3
seeds = [0, 1]
iterations = 2
checkpoint_every = 2
[cost]
tail_window = 0.1
transient_power = 4.0
w_tail = 1.0
w_energy = 0.1
w_transient = 0.1
[optimizer]
learning_rate = 0.05
[validation]
seeds = [10, 11]
duration = 0.3
save_points = 30
min_cost_improvement = 0.01
max_energy_ratio = 2.0
[report]
memory_compare = false
"""


def _file(root: Path, name: str, text: str) -> str:
    path = root / name
    path.write_text(text)
    return str(path)


def _one_line(capsys, code: int, needle: str) -> str:
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err and needle in err, err
    return err


def _tree(out: Path) -> dict[str, tuple[int, bytes]]:
    """Every file's mtime and bytes, less the lock file (opened, never written, by each run)."""
    return {
        str(p.relative_to(out)): (p.stat().st_mtime_ns, p.read_bytes())
        for p in out.rglob("*")
        if p.is_file() and p.name != LOCK
    }


def _no_space(path, data):
    raise OSError(errno.ENOSPC, "No space left on device", str(path))


def _read_only(path, data):
    raise OSError(errno.EROFS, "Read-only file system", str(path))


@pytest.fixture(scope="module")
def tuned(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("tune")
    cfg = Path(_file(root, "tiny.toml", TUNE))
    out = root / "out"
    assert main(["tune", str(cfg), "--out", str(out), "--no-validate"]) == 0
    return cfg, out


# -- the generic rules ---------------------------------------------------------------------------

KIND = FolderKind("widget run", "widget.json", "auvjax-widget/1", ("widget.json", "data", "*.png"))


def test_manifest_round_trip_damage_and_clear(tmp_path) -> None:
    out = tmp_path / "w"
    KIND.write(out, {"identity": "abc", "status": "complete"})
    assert json.loads((out / "widget.json").read_text())["format"] == "auvjax-widget/1"
    assert KIND.finished(out, "abc") is not None and KIND.finished(out, "xyz") is None
    with pytest.raises(Exception, match="holds a widget of xyz; give another --out, or --force"):
        KIND.refuse_other(out, KIND.read(out), "xyz", "a widget of xyz")
    for text, why in [('{"format": "auvjax-w', "not valid JSON"), ("[1]", "not an auvjax widget run manifest")]:
        (out / "widget.json").write_text(text)
        assert why in KIND.load(out)[1]
        with pytest.raises(Exception, match="run the widget run again to rebuild it"):
            KIND.read(out)
    (out / "data").mkdir()
    (out / "a.png").write_bytes(b"x")
    (out / ".a.png.1-2.tmp").write_bytes(b"x")
    assert KIND.foreign(out) == []
    (out / "notes.txt").write_text("mine")
    with pytest.raises(Exception, match=r"is not empty \(notes.txt...\) and holds no widget run"):
        KIND.refuse_foreign(out)
    KIND.clear(out)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert identity_of({"a": 1, "b": [2]}) == identity_of({"b": [2], "a": 1}) != identity_of({"a": 2, "b": [2]})


def test_os_error_is_one_line_of_the_kind(tmp_path) -> None:
    from auvjax.runfolder import FolderError

    with (
        pytest.raises(FolderError, match="No space left on device; free disk space, then rerun") as info,
        KIND.os_errors(lambda: "rerun"),
    ):
        _no_space(tmp_path / "x", b"")
    assert "\n" not in str(info.value)


# -- study -----------------------------------------------------------------------------------------


def test_study_folder_in_use_is_refused(tmp_path, capsys) -> None:
    cfg, out = _file(tmp_path, "tiny.toml", STUDY), tmp_path / "busy"
    with folder_lock(out):
        code = main(["study", "ultimate-bound", cfg, "--out", str(out)])
        _one_line(capsys, code, f"{out} is in use by another study")
        code = main(["study", "ultimate-bound", cfg, "--out", str(out), "--report-only"])
        _one_line(capsys, code, "is in use by another study")
    assert not (out / "study.json").exists()


def test_study_folder_of_another_study_is_refused(tmp_path, capsys) -> None:
    from auvjax.study import load_study
    from auvjax.study.runner import FOLDER

    cfg = _file(tmp_path, "tiny.toml", STUDY)
    other = load_study(_file(tmp_path, "other.toml", STUDY.replace("seeds = 4", "seeds = 5")))
    out = tmp_path / "other"
    FOLDER.write(out, {"identity": other.identity, "name": "other", "status": "complete"})
    before = _tree(out)
    code = main(["study", "ultimate-bound", cfg, "--out", str(out)])
    _one_line(capsys, code, "holds a different study ('other'); give another --out, or --force")
    code = main(["study", "ultimate-bound", cfg, "--out", str(out), "--report-only"])
    _one_line(capsys, code, "holds a different study")
    assert _tree(out) == before
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    code = main(["study", "ultimate-bound", cfg, "--out", str(tmp_path / "mine")])
    _one_line(capsys, code, "is not empty (notes.txt...) and holds no study")


def test_finished_study_folder_is_not_rewritten(tmp_path, capsys, monkeypatch) -> None:
    cfg, out = _file(tmp_path, "tiny.toml", STUDY), tmp_path / "out"
    assert main(["study", "ultimate-bound", cfg, "--out", str(out)]) == 0
    capsys.readouterr()
    before = _tree(out)
    with monkeypatch.context() as patch:
        patch.setattr(auvjax._io, "write_bytes_atomic", _read_only)  # any write would fail
        assert main(["study", "ultimate-bound", cfg, "--out", str(out)]) == 0
    assert "nothing rewritten; --report-only rewrites the report" in capsys.readouterr().out
    assert _tree(out) == before
    assert main(["study", "ultimate-bound", cfg, "--out", str(out), "--report-only"]) == 0
    after = _tree(out)
    assert {k for k in after if after[k][0] != before[k][0]} <= {"report.md", "summary.json"} | {
        k for k in after if k.endswith(".png")
    }
    assert after["store/k1/results.nc"] == before["store/k1/results.nc"]


def test_study_full_disk_is_one_line(tmp_path, capsys, monkeypatch) -> None:
    cfg = _file(tmp_path, "tiny.toml", STUDY)
    monkeypatch.setattr(auvjax._io, "write_bytes_atomic", _no_space)
    code = main(["study", "ultimate-bound", cfg, "--out", str(tmp_path / "full")])
    _one_line(capsys, code, "No space left on device; free disk space, then run the same command again: it resumes")


# -- tune ------------------------------------------------------------------------------------------


def test_tune_folder_in_use_is_refused(tuned, tmp_path, capsys) -> None:
    cfg, _ = tuned
    out = tmp_path / "busy"
    with folder_lock(out):
        code = main(["tune", str(cfg), "--out", str(out)])
    _one_line(capsys, code, f"{out} is in use by another tuning run")
    assert not (out / "tune.json").exists()


def test_finished_tune_folder_is_not_rewritten(tuned, capsys, monkeypatch) -> None:
    cfg, out = tuned
    capsys.readouterr()
    before = _tree(out)
    assert json.loads((out / "tune.json").read_text())["status"] == "complete"
    monkeypatch.setattr(auvjax._io, "write_bytes_atomic", _read_only)  # any write would fail
    assert main(["tune", str(cfg), "--out", str(out), "--resume", "--no-validate"]) == 0
    assert "already complete (nothing rewritten)" in capsys.readouterr().out
    code = main(["tune", str(cfg), "--out", str(out), "--no-validate"])
    _one_line(capsys, code, "holds this tuning run, finished (nothing rewritten); pass --resume")
    assert _tree(out) == before


def test_tune_folder_of_another_config_is_refused(tuned, tmp_path, capsys) -> None:
    cfg, out = tuned
    before = _tree(out)
    other = _file(tmp_path, "other.toml", TUNE.replace("iterations = 2", "iterations = 3"))
    for extra in ([], ["--resume"]):
        code = main(["tune", other, "--out", str(out), "--no-validate", *extra])
        _one_line(capsys, code, "holds a tuning run of another config (the config differs")
    assert _tree(out) == before
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    code = main(["tune", str(cfg), "--out", str(tmp_path / "mine")])
    _one_line(capsys, code, "is not empty (notes.txt...) and holds no tuning run")
    code = main(["tune", str(cfg), "--out", str(tmp_path / "mine"), "--resume", "--force"])
    _one_line(capsys, code, "not both")


def test_tune_full_disk_is_one_line(tuned, tmp_path, capsys, monkeypatch) -> None:
    cfg, _ = tuned
    monkeypatch.setattr(auvjax._io, "write_bytes_atomic", _no_space)
    code = main(["tune", str(cfg), "--out", str(tmp_path / "full")])
    _one_line(capsys, code, "No space left on device; free disk space, then run the same command again")
