"""The ``auvjax`` command line (argparse).

Each subcommand lives in its own module exposing ``register(subparsers)``, which adds a
parser whose ``func`` default runs it. Bad input ends with one line on stderr and exit
code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

#: Modules that each register one or more subcommands.
COMMAND_MODULES = (
    "auvjax.commands.simulate",
    "auvjax.commands.sweep",
    "auvjax.commands.report",
    "auvjax.commands.figures",
    "auvjax.commands.study",
    "auvjax.commands.tune",
)


class UserError(Exception):
    """Bad input found by a command: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit code 2 (argparse's own code)
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="auvjax", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _version() -> str:
    from . import __version__

    return f"auvjax {__version__}"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from .scenario import ScenarioError

    try:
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
