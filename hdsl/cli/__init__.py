"""The ``hdslc`` command line: the only place in hdsl that prints or picks an exit code.

Exit codes: 0 clean, 1 diagnostics found, 2 usage / config / IO error,
3 internal error (a bug in hdsl: please report it).
"""

from __future__ import annotations

import argparse
import sys
import traceback
from typing import Sequence

from hdsl.cli._common import EXIT_INTERNAL, EXIT_USAGE, UsageError, Ui, COMMANDS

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
    except UsageError as exc:
        ui.error(str(exc))
        return EXIT_USAGE
    except KeyboardInterrupt:
        ui.error("interrupted")
        return 130
    except Exception:  # noqa: BLE001 - the one place a bug is turned into a report
        ui.error("internal error: hdslc crashed. This is a bug in hdsl; please report it with the trace below.")
        ui.error(traceback.format_exc())
        return EXIT_INTERNAL


def entry() -> None:
    sys.exit(main())
