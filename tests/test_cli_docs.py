"""docs/cli.md documents the command line argparse builds, no more and no less.

For ``auvjax`` and every (sub)command under it (``auvjax study comm`` too), the page has a
section headed by the command's name (``## auvjax simulate``, ``### auvjax study comm``)
with its usage line (a ``text`` block starting with the command) and, when the command takes
any option, an options table: a Markdown table whose header's first cell is ``option``, one
row per argument, the first cell naming its option strings (or a positional's metavar) in
backticks, the second its value, with argparse's choices written ``{a,b}``. The option
strings (and positionals) documented in a section must be the set the parser defines, in
both directions, and the choices the same set. ``-h``/``--help``, which every parser has,
is documented once, in the page's introduction. Nothing here compiles or runs a command.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator

import pytest
from conftest import REPO_ROOT

from auvjax.cli import _Parser, build_parser

CLI_MD = REPO_ROOT / "docs" / "cli.md"
_HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
_COMMAND = re.compile(r"^auvjax(?: [a-z][a-z0-9-]*)*$")
_CELL_SPLIT = re.compile(r"(?<!\\)\|")
_SEPARATOR = re.compile(r"^\|?\s*:?-{3,}:?\s*(\|\s*:?-{3,}:?\s*)*\|?\s*$")
_CHOICES = re.compile(r"`\{([^}`]*)\}`")


def commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ("auvjax",)) -> Iterator[tuple[str, object]]:
    """``(name, parser)`` of the parser and every subparser under it, depth first."""
    yield " ".join(path), parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from commands(sub, (*path, name))


def parser_arguments(parser: argparse.ArgumentParser) -> dict[str, frozenset[str] | None]:
    """``{option string or positional metavar: choices or None}`` of one parser (its help
    action and its subcommands left out: those have their own checks)."""
    found: dict[str, frozenset[str] | None] = {}
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        choices = frozenset(map(str, action.choices)) if action.choices is not None else None
        for name in action.option_strings or [action.metavar or action.dest]:
            found[name] = choices
    return found


def sections(text: str) -> dict[str, str]:
    """``{command: its section's text}`` for the headings that are a command's name; a
    section runs to the next heading of level 1-3."""
    found: dict[str, str] = {}
    current, lines, fenced = None, [], False
    for line in [*text.splitlines(), "# end"]:
        if line.lstrip().startswith("```"):
            fenced = not fenced
        heading = None if fenced else _HEADING.match(line)
        if heading and len(heading.group(1)) <= 3:
            if current is not None:
                assert current not in found, f"docs/cli.md has two sections {current!r}"
                found[current] = "\n".join(lines)
            title = heading.group(2).strip("`").strip()
            current, lines = (title if _COMMAND.match(title) else None), []
        elif current is not None:
            lines.append(line)
    return found


def _cells(row: str) -> list[str]:
    return [c.strip() for c in _CELL_SPLIT.split(row.strip().strip("|"))]


def documented_arguments(section: str) -> dict[str, frozenset[str] | None]:
    """``{option string or positional: choices or None}`` of a section's options tables."""
    found: dict[str, frozenset[str] | None] = {}
    lines = section.splitlines()
    in_table = False
    for i, line in enumerate(lines):
        if not line.strip().startswith("|"):
            in_table = False
            continue
        if not in_table:  # a header row: an options table when its first cell is "option"
            nxt = lines[i + 1] if i + 1 < len(lines) else ""
            in_table = _SEPARATOR.match(nxt.strip()) is not None and _cells(line)[0].lower() == "option"
            continue
        if _SEPARATOR.match(line.strip()):
            continue
        cells = _cells(line)
        names = re.findall(r"`([^`]+)`", cells[0])
        assert names, f"options-table row without a `name` in its first cell: {line!r}"
        value = cells[1] if len(cells) > 1 else ""
        choice = _CHOICES.search(value)
        choices = frozenset(c.strip() for c in choice.group(1).split(",")) if choice else None
        for name in names:
            if name in found:
                raise AssertionError(f"{name} documented twice in one section")
            found[name] = choices
    return found


def check_cli_docs(parser: argparse.ArgumentParser, text: str) -> list[str]:
    """Every way ``text`` (a cli.md) differs from ``parser``, one line each; empty when it agrees."""
    problems = []
    docs = sections(text)
    names = []
    for name, sub in commands(parser):
        names.append(name)
        if name not in docs:
            problems.append(f"{name}: no section (a heading '## {name}')")
            continue
        section = docs[name]
        if not re.search(rf"^```text\n{re.escape(name)}\b", section, re.MULTILINE):
            problems.append(f"{name}: no usage line (a ```text block starting with {name!r})")
        have, want = documented_arguments(section), parser_arguments(sub)
        for arg in sorted(want.keys() - have.keys()):
            problems.append(f"{name}: {arg} is not documented")
        for arg in sorted(have.keys() - want.keys()):
            problems.append(f"{name}: {arg} is documented but the parser has no such argument")
        for arg in sorted(want.keys() & have.keys()):
            if want[arg] != have[arg]:
                shown = "no choices" if have[arg] is None else "{" + ",".join(sorted(have[arg])) + "}"
                real = "no choices" if want[arg] is None else "{" + ",".join(sorted(want[arg])) + "}"
                problems.append(f"{name}: {arg} documented with {shown}, the parser has {real}")
    for name in sorted(docs.keys() - set(names)):
        problems.append(f"{name}: a section for a command the parser does not have")
    if not re.search(r"`-h`, `--help`", text.split("\n## ", 1)[0]):
        problems.append("the introduction does not document `-h`, `--help`")
    return problems


def test_cli_md_documents_every_command_and_option() -> None:
    problems = check_cli_docs(build_parser(), CLI_MD.read_text())
    assert not problems, "docs/cli.md and the parser differ:\n" + "\n".join(problems)


def test_the_real_parser_has_nested_commands() -> None:
    names = [name for name, _ in commands(build_parser())]
    assert {"auvjax", "auvjax simulate", "auvjax study", "auvjax study comm", "auvjax study fleet"} <= set(names)
    assert len(names) >= 12, names


def test_an_undocumented_option_of_the_real_parser_fails() -> None:
    parser = build_parser()
    simulate = dict(commands(parser))["auvjax simulate"]
    simulate.add_argument("--brand-new", choices=("a", "b"), help="added without documenting it")
    assert check_cli_docs(parser, CLI_MD.read_text()) == ["auvjax simulate: --brand-new is not documented"]


def _fake_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="auvjax")
    parser.add_argument("--version", action="version", version="0")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    demo = sub.add_parser("demo")
    demo.add_argument("file", metavar="FILE.toml")
    demo.add_argument("-o", "--out", metavar="DIR")
    demo.add_argument("--law", choices=("pndsc", "ndsc"), default="pndsc")
    return parser


_FAKE_DOC = """\
# CLI

Every command takes `-h`, `--help`.

## auvjax

```text
auvjax [-h] [--version] {demo} ...
```

| option | value | default | what it does |
| --- | --- | --- | --- |
| `--version` | | | version |

## auvjax demo

```text
auvjax demo [-o DIR] [--law {pndsc,ndsc}] FILE.toml
```

| option | value | default | what it does |
| --- | --- | --- | --- |
| `FILE.toml` | path | required | the file |
| `-o`, `--out` | `DIR` | none | where |
| `--law` | `{pndsc,ndsc}` | `pndsc` | the law |

## Exit codes

| option | value |
| --- | --- |
| `--not-an-option-here` | outside every command's section |
"""


def test_the_checker_accepts_a_matching_page() -> None:
    assert check_cli_docs(_fake_parser(), _FAKE_DOC) == []


@pytest.mark.parametrize(
    ("edit", "problem"),
    [
        (lambda p: dict(commands(p))["auvjax demo"].add_argument("--new"), "auvjax demo: --new is not documented"),
        (
            lambda p: dict(commands(p))["auvjax demo"]._actions.pop(),  # --law gone from the parser
            "auvjax demo: --law is documented but the parser has no such argument",
        ),
        (
            lambda p: dict(commands(p))["auvjax demo"].add_argument("extra", metavar="EXTRA"),
            "auvjax demo: EXTRA is not documented",
        ),
    ],
)
def test_the_checker_finds_a_parser_change(edit, problem: str) -> None:
    parser = _fake_parser()
    edit(parser)
    assert check_cli_docs(parser, _FAKE_DOC) == [problem]


@pytest.mark.parametrize(
    ("old", "new", "problem"),
    [
        ("`{pndsc,ndsc}` | `pndsc`", "`{pndsc}` | `pndsc`", "auvjax demo: --law documented with {pndsc}"),
        ("`{pndsc,ndsc}` | `pndsc`", "`LAW` | `pndsc`", "auvjax demo: --law documented with no choices"),
        ("| `-o`, `--out` |", "| `--out` |", "auvjax demo: -o is not documented"),
        ("| `--law` |", "| `--law`, `--lawful` |", "auvjax demo: --lawful is documented but"),
        ("## auvjax demo\n", "## auvjax demos\n", "auvjax demo: no section"),
        ("```text\nauvjax demo ", "```text\ndemo ", "auvjax demo: no usage line"),
        ("`-h`, `--help`", "help", "the introduction does not document `-h`, `--help`"),
    ],
)
def test_the_checker_finds_a_page_change(old: str, new: str, problem: str) -> None:
    assert old in _FAKE_DOC
    problems = check_cli_docs(_fake_parser(), _FAKE_DOC.replace(old, new))
    assert any(p.startswith(problem) for p in problems), problems
