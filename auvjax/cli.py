"""The ``auvjax`` command line (argparse).

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds a
parser whose ``func`` default runs it. Bad input ends with one line on stderr and exit
code 2, never a traceback. Every command runs on one host device per usable CPU core unless
given ``--devices N`` (applied here, before anything starts JAX); ``auvjax`` alone prints
the commands and the quick-start command.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .commands._common import UserError  # the commands' one-line errors, re-exported

#: Modules that each register one or more subcommands.
COMMAND_MODULES = (
    "auvjax.commands.simulate",
    "auvjax.commands.sweep",
    "auvjax.commands.report",
    "auvjax.commands.figures",
    "auvjax.commands.study",
    "auvjax.commands.tune",
)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit code 2 (argparse's own code)
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="auvjax", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


#: What ``auvjax --help`` and ``auvjax`` alone say the program is.
DESCRIPTION = "batch simulator of adaptive neural containment control of networked AUVs (Peng et al. 2015)"
#: What ``auvjax`` alone suggests first (the README's quick start).
QUICK_START = "auvjax simulate --plot out/"


def overview(parser: argparse.ArgumentParser) -> str:
    """``auvjax`` alone: every command in one line, the quick-start command, where to read on."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    width = max(len(c.dest) for c in sub._choices_actions)
    lines = [f"{_version()}: {parser.description}", "", "commands:"]
    lines += [f"  {c.dest:<{width}}  {c.help}" for c in sub._choices_actions]
    lines += [
        "",
        "quick start (the paper example, 100 s simulated; its figures written to out/, in under a minute):",
        f"  {QUICK_START}",
        "",
        "help on a command: auvjax COMMAND --help; a guided tour: docs/tutorial.md",
    ]
    return "\n".join(lines)


def start_devices(args: argparse.Namespace) -> None:
    """Host devices before JAX starts: ``--devices N``, or one per usable core (see
    :func:`auvjax.sharding.start_host_devices`)."""
    from .sharding import start_host_devices

    devices = getattr(args, "devices", None)
    if devices is not None and devices < 1:
        raise UserError(f"--devices must be >= 1 (got {devices})")
    try:
        start_host_devices(devices)
    except ValueError as exc:
        raise UserError(f"--devices: {exc}") from None


def _version() -> str:
    from . import __version__

    return f"auvjax {__version__}"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    from .registry import EntryPointError

    try:
        parser = build_parser()  # the choices of --law come from the registry: entry points load here
    except EntryPointError as exc:
        print(f"auvjax: error: {exc}", file=sys.stderr)
        return 2
    if not argv:
        print(overview(parser))
        return 0
    args = parser.parse_args(argv)
    from .scenario import ScenarioError

    try:
        start_devices(args)
        from .commands._common import start_compile_cache

        start_compile_cache(args)
        return int(args.func(args) or 0)
    except (UserError, ScenarioError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError) as exc:
        print(f"auvjax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a full disk, a read-only file system: what to change, in one line
        from ._io import os_error_line

        print(f"auvjax {args.command}: error: {os_error_line(exc, 'run the command again')}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"auvjax {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # python -m auvjax.cli: run the imported module, whose UserError the commands raise
    sys.exit(importlib.import_module("auvjax.cli").main())
