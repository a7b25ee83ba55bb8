"""The ``hdslc`` command line: the only place in hdsl that prints or picks an exit code.

Exit codes: 0 clean, 1 diagnostics found, 2 usage / config / IO error
(any ``hdsl.UserError``), 3 internal error (a bug in hdsl: please report it),
4 another process of a multi-process launch was lost (rerun to resume);
``exit_status`` is the one place that maps exceptions to them.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from typing import Sequence

from hdsl.cli._common import COMMANDS, EXIT_INTERNAL, EXIT_USAGE, Ui, UsageError
from hdsl.dsl.errors import UserError

EPILOG = """\
examples:
  hdslc check heuristics/*.hdsl          type-check files, report every error
  hdslc fmt --check my.hdsl              exit 1 if my.hdsl is not canonically formatted
  hdslc compile --builtin -o table.py    compile the shipped library to a standalone module
  hdslc compile --builtin --certify      prove the compiled table is branch-free
  hdslc builtins                         the language's builtins, as a table
  hdslc run --preset quick               the whole GA-DP pipeline on the quick preset
"""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own errors become exit code 2, no traceback
        raise UsageError(f"{self.prog}: {message}")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="hdslc",
        description="hdsl: compile swarm-defence heuristics to branch-free JAX and build large defences from small teams.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="store_true", help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for module in COMMANDS():
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ui = Ui.from_argv(argv)
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help
            return int(exc.code or 0)
        if args.version:
            from hdsl import __version__

            ui.out(f"hdslc {__version__}")
            return 0
        if not getattr(args, "func", None):
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        ui = Ui(quiet=getattr(args, "quiet", False), json=getattr(args, "json", False))
        return int(args.func(args, ui))
    except (Exception, KeyboardInterrupt) as exc:  # noqa: BLE001 - the one place an exception becomes an exit code
        code, text = exit_status(exc)
        if text:
            ui.error(text)
        return code


def exit_status(exc: BaseException) -> tuple[int, str]:
    """The exit code and the message for an exception that reached ``main``: the one
    place errors map to exit codes. A ``UserError`` (a bad file, setting or argument;
    see ``hdsl.dsl.errors``) exits 2 with its message alone; a ``DiagnosticError``
    is a user error too, its message the rendered diagnostics. An ``InternalError``
    or any other exception is a bug: exit 3 with the traceback."""
    if isinstance(exc, KeyboardInterrupt):
        return 130, "interrupted"
    if isinstance(exc, UserError):  # a lost process of a multi-process launch: its own code (4)
        return getattr(exc, "exit_code", EXIT_USAGE), str(exc)
    trace = "".join(traceback.format_exception(exc))
    return EXIT_INTERNAL, ("internal error: hdslc crashed. This is a bug in hdsl; please report it with the trace below.\n" + trace)


def entry() -> None:
    sys.exit(main())
