"""hdslc check: parse and type-check .hdsl files, reporting every error, then the warnings (dsl/lint.py)."""

from __future__ import annotations

import argparse

from hdsl.cli._common import EXIT_DIAGNOSTICS, EXIT_OK, add_output_flags
from hdsl.cli._files import collect

EXAMPLES = """\
examples:
  hdslc check my_heuristic.hdsl
  hdslc check heuristics/            every .hdsl file under a directory
  hdslc check --builtin              the shipped library
  hdslc check --json bad.hdsl        diagnostics as JSON
  hdslc check --strict heuristics/   warnings (an unused param, draw or let) fail too
"""


def add_parser(sub) -> None:
    p = sub.add_parser("check", help="type-check .hdsl files", description="Parse and type-check .hdsl files; every error in every file is reported, "
                       "then the warnings on the files that check clean (exit 0 unless --strict).",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="*", metavar="FILE", help=".hdsl files or directories")
    p.add_argument("--builtin", action="store_true", help="also check the shipped heuristic library")
    p.add_argument("--strict", action="store_true", help="exit 1 on a warning as on an error")
    add_output_flags(p)
    p.set_defaults(func=run)


def check_files(files: list[str]):
    """(programs, errors, sources, warnings) for a list of files: the front end (dsl/frontend.py)."""
    from hdsl.dsl.frontend import check_paths

    front = check_paths(files)
    return list(front.programs), list(front.diagnostics), dict(front.sources), list(front.warnings)


def run(args, ui) -> int:
    from hdsl.dsl.diagnostics import render, summary

    files = collect(args.files, builtin=args.builtin)
    programs, diags, sources, warnings = check_files(files)
    failed = bool(diags or (args.strict and warnings))
    if ui.json:
        ui.emit_json({
            "files": len(files),
            "programs": [{"name": cp.name, "kind": cp.kind, "path": cp.path} for cp in programs],
            "diagnostics": [d.to_json() for d in diags],
            "warnings": [w.to_json() for w in warnings],
        })
    else:
        shown = diags + (warnings if args.strict or not ui.quiet else [])  # -q: errors only, unless warnings fail too
        for d in shown:
            ui.error(render(d, sources.get(d.path)))
        if not ui.quiet or failed:
            (ui.error if failed else ui.out)(summary(diags + warnings, len(files)))
    return EXIT_DIAGNOSTICS if failed else EXIT_OK
