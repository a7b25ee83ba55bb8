"""Shared CLI plumbing: exit codes, output helpers, the command registry."""

from __future__ import annotations

import importlib
import json as _json
import sys
from dataclasses import dataclass, field
from typing import Any

from hdsl.dsl.errors import UserError

EXIT_OK = 0
EXIT_DIAGNOSTICS = 1
EXIT_USAGE = 2
EXIT_INTERNAL = 3

# Each module defines add_parser(subparsers); its parser sets func=run(args, ui) -> int.
_COMMAND_MODULES = (
    "check", "fmt", "compile", "grammar", "builtins", "sim", "evolve", "dp", "run", "difficulty", "llm", "lsp",
)


def COMMANDS():
    mods = []
    for name in _COMMAND_MODULES:
        try:
            mods.append(importlib.import_module(f"hdsl.cli.{name}_cmd"))
        except ModuleNotFoundError as exc:
            if exc.name != f"hdsl.cli.{name}_cmd":
                raise
    return mods


class UsageError(UserError):
    """A bad argument, a missing file, a bad config: exit code 2."""


#: Width of tables written to a pipe or a file: wide enough that no row wraps (rich would
#: otherwise assume 80 columns and break paths mid-word); a terminal keeps its own width.
PIPE_WIDTH = 1000


def _width(stream) -> int | None:
    try:
        return None if stream.isatty() else PIPE_WIDTH
    except (AttributeError, ValueError):  # a closed or odd stream
        return PIPE_WIDTH


@dataclass
class Ui:
    quiet: bool = False
    json: bool = False
    _console: Any = field(default=None, repr=False)
    _err: Any = field(default=None, repr=False)

    @staticmethod
    def from_argv(argv) -> "Ui":
        return Ui(quiet="--quiet" in argv or "-q" in argv, json="--json" in argv)

    @property
    def console(self):
        if self._console is None:
            from rich.console import Console

            self._console = Console(highlight=False, soft_wrap=True, width=_width(sys.stdout))
        return self._console

    @property
    def err_console(self):
        if self._err is None:
            from rich.console import Console

            self._err = Console(stderr=True, highlight=False, soft_wrap=True, width=_width(sys.stderr))
        return self._err

    def out(self, text: str) -> None:
        """Plain text to stdout (never interpreted as rich markup)."""
        sys.stdout.write(text if text.endswith("\n") else text + "\n")
        sys.stdout.flush()

    def info(self, text: str) -> None:
        if not self.quiet and not self.json:
            self.out(text)

    def error(self, text: str) -> None:
        sys.stderr.write(text if text.endswith("\n") else text + "\n")
        sys.stderr.flush()

    def emit_json(self, obj: Any) -> None:
        self.out(_json.dumps(obj, indent=2, sort_keys=False))

    def table(self, table) -> None:
        if not self.quiet and not self.json:
            self.console.print(table)


def add_output_flags(parser) -> None:
    parser.add_argument("-q", "--quiet", action="store_true", help="print only errors")
    parser.add_argument("--json", action="store_true", help="machine-readable output on stdout")


def _int_at_least(lo: int, words: str):
    """An argparse type: a whole number >= lo (argparse turns the error into exit 2 with the flag's name)."""
    import argparse

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {words}, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"expected {words}, got {v}")
        return v

    return parse


positive_int = _int_at_least(1, "a positive integer")
count_int = _int_at_least(0, "an integer >= 0")
