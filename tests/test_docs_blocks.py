"""The shell blocks of the docs cannot rot: each is run by this test, in a quick form, or says
why it is only illustrative.

Every fenced ``sh`` block of ``README.md`` and ``docs/*.md`` (but ``docs/tutorial.md``, run
by ``tests/test_tutorial.py``) is followed, on its next non-blank line, by one of

* ``*Quick form, run by CI:* `FLAGS` → `FILE` `FILE` ...`` (or ``(as is)`` for no flags;
  the same line as the tutorial's): the block is one ``auvjax`` command, run here with
  ``FLAGS`` appended; it must exit 0 and leave every ``FILE`` named after the arrow. An
  install prefix chained before the command with ``&&`` (``python3 -m venv .venv``,
  ``.venv/bin/pip install ...``) is skipped, and ``.venv/bin/auvjax`` is ``auvjax``: the test
  runs in the installed package, and ``.ci/run`` does the installing;
* ``*Illustrative* (REASON)``: the block is not run (too long for CI, several commands, a
  synopsis, a command CI runs elsewhere); the reason says which.

A block with neither fails the test, naming its page and line; so does a block fenced as
``bash``, ``shell``, ``console`` or ``zsh`` (write ``sh``), so that no command escapes the
convention by its fence. The quick forms of one page run in page order, in-process
(:func:`auvjax.cli.main`), in one fresh folder where ``sweeps`` links to the repository's
``sweeps/`` (a later command may read what an earlier one wrote); pages do not share a folder.
"""

from __future__ import annotations

import dataclasses
import re
import shlex
import time
from pathlib import Path

import pytest
from conftest import REPO_ROOT
from test_tutorial import _QUICK  # the tutorial's quick-form line, one convention for both

from auvjax import cli

DOCS = REPO_ROOT / "docs"
#: The pages checked: the README and every docs page but the tutorial (tests/test_tutorial.py).
PAGES = [REPO_ROOT / "README.md", *sorted(p for p in DOCS.glob("*.md") if p.name != "tutorial.md")]
_FENCE = re.compile(r"^(?P<indent>\s*)(?P<fence>`{3,}|~{3,})\s*(?P<lang>[\w+-]*)")
_ILLUSTRATIVE = re.compile(r"^\*Illustrative\* \((?P<reason>.*\S.*)\)")
_OTHER_SHELLS = ("bash", "shell", "console", "zsh", "shell-session")
_AUVJAX = ("auvjax", ".venv/bin/auvjax")


@dataclasses.dataclass(frozen=True)
class Block:
    """One ``sh`` block: where it is, its text, and what its marker line says."""

    page: str
    line: int  # of the opening fence, 1-based
    text: str
    kind: str  # "quick" or "illustrative"
    argv: tuple[str, ...] = ()  # the quick form's command line, flags appended, "auvjax" first
    expected: tuple[str, ...] = ()  # the files it must leave
    reason: str = ""  # why it is illustrative

    def where(self) -> str:
        return f"{self.page}:{self.line}"


def _is_install(argv: list[str]) -> bool:
    """``python3 -m venv DIR`` or ``[DIR/bin/]pip install ...``: the setup before a command."""
    name = Path(argv[0]).name if argv else ""
    if re.fullmatch(r"python3?(\.\d+)?", name) and argv[1:3] == ["-m", "venv"]:
        return True
    return re.fullmatch(r"pip3?", name) is not None and "install" in argv[1:2]


def block_command(text: str) -> list[str]:
    """The one ``auvjax`` command of a quick-form block (``auvjax`` first), its install prefix
    dropped; ``AssertionError`` naming why when the block is not one such command."""
    joined = re.sub(r"\\\n", " ", text)  # line continuations
    commands: list[list[str]] = []
    for line in joined.splitlines():
        tokens = shlex.split(line, comments=True)
        while tokens:
            cut = tokens.index("&&") if "&&" in tokens else len(tokens)
            commands.append(tokens[:cut])
            tokens = tokens[cut + 1 :]
    while commands and _is_install(commands[0]):
        commands.pop(0)
    assert len(commands) == 1, f"a quick-form block must be one auvjax command, not {len(commands)}: {text!r}"
    argv = commands[0]
    assert len(argv) > 1 and argv[0] in _AUVJAX, f"a quick-form block must be an auvjax command: {text!r}"
    assert not set(argv) & {"|", ";", ">", "&", "||"}, f"a quick-form block is one command, no shell: {text!r}"
    return ["auvjax", *argv[1:]]


def shell_blocks(text: str, page: str) -> tuple[list[Block], list[str]]:
    """The ``sh`` blocks of one page, in order, and its problems (one line each, naming
    ``page:line``): a block without its marker line, a quick form that is not one ``auvjax``
    command, a shell block fenced as another language."""
    lines = text.splitlines()
    blocks: list[Block] = []
    problems: list[str] = []
    i = 0
    while i < len(lines):
        opening = _FENCE.match(lines[i])
        if not opening:
            i += 1
            continue
        fence, lang, start = opening.group("fence"), opening.group("lang").lower(), i
        end = next((j for j in range(i + 1, len(lines)) if lines[j].strip() == fence), len(lines))
        indent = len(opening.group("indent"))
        body = "\n".join(line[indent:] if line[:indent].isspace() else line.lstrip() for line in lines[i + 1 : end])
        i = end + 1
        where = f"{page}:{start + 1}"
        if lang in _OTHER_SHELLS:
            problems.append(f"{where}: a ```{lang} block; shell commands are fenced ```sh")
            continue
        if lang != "sh":
            continue
        marker = next((line.strip() for line in lines[i:] if line.strip()), "")
        quick, illustrative = _QUICK.match(marker), _ILLUSTRATIVE.match(marker)
        if illustrative:
            blocks.append(Block(page, start + 1, body, "illustrative", reason=illustrative.group("reason")))
        elif quick:
            try:
                argv = block_command(body)
            except (AssertionError, ValueError) as exc:  # ValueError: shlex's unclosed quote
                problems.append(f"{where}: {exc}")
                continue
            argv += shlex.split(quick.group("flags") or "")
            expected = tuple(re.findall(r"`([^`]+)`", quick.group("expect")))
            blocks.append(Block(page, start + 1, body, "quick", tuple(argv), expected))
        else:
            first = body.strip().splitlines()[0] if body.strip() else ""
            problems.append(
                f"{where}: the sh block {first!r} is followed by neither '*Quick form, run by CI:* ...' "
                "nor '*Illustrative* (REASON)'"
            )
    return blocks, problems


def _page_name(path: Path) -> str:
    return path.relative_to(REPO_ROOT).as_posix()


@pytest.mark.parametrize("path", PAGES, ids=_page_name)
def test_every_sh_block_is_run_or_marked_illustrative(path: Path) -> None:
    _, problems = shell_blocks(path.read_text(), _page_name(path))
    assert not problems, "unmarked or malformed shell blocks:\n" + "\n".join(problems)


def run_in_process(argv: list[str]) -> int:
    """``auvjax.cli.main(argv)``'s exit code: its return value, or the code of the
    ``SystemExit`` argparse raises for a bad option."""
    try:
        return int(cli.main(list(argv)) or 0)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)


def _quick_blocks(path: Path) -> list[Block]:
    return [b for b in shell_blocks(path.read_text(), _page_name(path))[0] if b.kind == "quick"]


@pytest.mark.parametrize("path", [p for p in PAGES if _quick_blocks(p)], ids=_page_name)
def test_quick_forms_run(path: Path, tmp_path, monkeypatch, capsys) -> None:
    quick = _quick_blocks(path)
    (tmp_path / "sweeps").symlink_to(REPO_ROOT / "sweeps")
    monkeypatch.chdir(tmp_path)
    log = []
    for block in quick:
        t0 = time.perf_counter()
        code = run_in_process(list(block.argv[1:]))
        out = capsys.readouterr()
        log.append(f"{time.perf_counter() - t0:5.1f} s  {block.where()}  {shlex.join(block.argv)}")
        assert code == 0, (
            f"{block.where()}: {shlex.join(block.argv)} exited {code}:\n{out.out[-2000:]}\n{out.err[-3000:]}"
        )
        missing = [f for f in block.expected if not (tmp_path / f).is_file()]
        assert not missing, f"{block.where()}: {shlex.join(block.argv)} did not write {missing}"
    with capsys.disabled():
        print("\n" + "\n".join(log))


# The parser, on small pages.

_MARKED = """\
# A page

```sh
auvjax simulate --plot out/      # a comment
```

*Quick form, run by CI:* `--duration 2` → `out/fig2_paths.png` `out/fig6_tau.png`

```sh
auvjax sweep sweeps/sweep/paper_gains.toml --dry-run
```
*Quick form, run by CI:* (as is) → prints the plan

```sh
auvjax study comm sweeps/study/comm.toml --out results/comm   # 8700 runs
auvjax report results/comm
```
*Illustrative* (two commands, ~11 min on 2 cores (too long for CI))

```python
print("not a shell block")
```

```sh
python3 -m venv .venv && .venv/bin/pip install -q . && .venv/bin/auvjax simulate \\
    --law ndsc --plot out/
```
*Quick form, run by CI:* `--duration 1` → `out/fig2_paths.png`

- a list item:

    ```sh
    auvjax report results/x
    ```
    *Illustrative* (needs a finished sweep)
"""


def test_marked_blocks_are_parsed() -> None:
    blocks, problems = shell_blocks(_MARKED, "page.md")
    assert problems == []
    assert [(b.kind, b.line) for b in blocks] == [
        ("quick", 3),
        ("quick", 9),
        ("illustrative", 14),
        ("quick", 24),
        ("illustrative", 32),
    ]
    first, dry, study, venv, listed = blocks
    assert first.argv == ("auvjax", "simulate", "--plot", "out/", "--duration", "2")
    assert first.expected == ("out/fig2_paths.png", "out/fig6_tau.png")
    assert dry.argv == ("auvjax", "sweep", "sweeps/sweep/paper_gains.toml", "--dry-run") and dry.expected == ()
    assert study.reason == "two commands, ~11 min on 2 cores (too long for CI)"
    assert venv.argv == ("auvjax", "simulate", "--law", "ndsc", "--plot", "out/", "--duration", "1")
    assert listed.text == "auvjax report results/x" and listed.reason == "needs a finished sweep"


@pytest.mark.parametrize(
    ("page", "problem"),
    [
        ("```sh\nauvjax simulate\n```\n\nSome prose.\n", "page.md:1: the sh block 'auvjax simulate' is followed by"),
        ("text\n\n```sh\nauvjax simulate\n```\n", "page.md:3: the sh block 'auvjax simulate' is followed by"),
        ("```sh\nauvjax simulate\n```\n*Illustrative* ()\n", "page.md:1: the sh block"),  # a reason is required
        ("```sh\nauvjax simulate\n```\n*Quick form:* `--duration 2` → `x`\n", "page.md:1: the sh block"),
        ("```bash\nauvjax simulate\n```\n*Illustrative* (x)\n", "page.md:1: a ```bash block"),
        ("```console\n$ auvjax simulate\n```\n", "page.md:1: a ```console block"),
        (
            "```sh\nls out/\n```\n*Quick form, run by CI:* (as is) →\n",
            "page.md:1: a quick-form block must be an auvjax",
        ),
        (
            "```sh\nauvjax sweep a.toml --out r\nauvjax report r\n```\n*Quick form, run by CI:* (as is) →\n",
            "page.md:1: a quick-form block must be one auvjax command, not 2",
        ),
        (
            "```sh\nauvjax simulate && .venv/bin/python -m pytest\n```\n*Quick form, run by CI:* (as is) →\n",
            "page.md:1: a quick-form block must be one auvjax command, not 2",
        ),
        (
            "```sh\n.venv/bin/pip install . && .venv/bin/python -m pytest -q\n```\n*Quick form, run by CI:* (as is) →\n",
            "page.md:1: a quick-form block must be an auvjax command",
        ),
        (
            "```sh\nauvjax simulate | tee log\n```\n*Quick form, run by CI:* (as is) →\n",
            "page.md:1: a quick-form block is one command, no shell",
        ),
        ("```sh\nauvjax simulate --set 'a=1\n```\n*Quick form, run by CI:* (as is) →\n", "page.md:1: No closing"),
    ],
)
def test_unmarked_or_malformed_blocks_are_refused(page: str, problem: str) -> None:
    blocks, problems = shell_blocks(page, "page.md")
    assert len(problems) == 1 and problems[0].startswith(problem), problems
    assert blocks == []


def test_the_marker_is_the_next_non_blank_line_only() -> None:
    page = "```sh\nauvjax simulate\n```\n\nProse first.\n\n*Illustrative* (too late)\n"
    assert len(shell_blocks(page, "page.md")[1]) == 1
    page = "```sh\nauvjax simulate\n```\n\n\n*Illustrative* (blank lines are fine)\n"
    assert shell_blocks(page, "page.md") == (
        [Block("page.md", 1, "auvjax simulate", "illustrative", reason="blank lines are fine")],
        [],
    )


def test_exit_codes_in_process(capsys) -> None:
    assert run_in_process(["simulate", "--no-such-flag"]) == 2  # argparse's SystemExit(2)
    assert run_in_process(["--version"]) == 0  # SystemExit(0)
    assert run_in_process(["simulate", "--scenario", "no-such-scenario.json"]) == 2  # main's return value
    capsys.readouterr()
