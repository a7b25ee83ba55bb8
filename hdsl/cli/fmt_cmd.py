"""hdslc fmt: print or rewrite .hdsl files in canonical form."""

from __future__ import annotations

import argparse
from pathlib import Path

from hdsl.cli._common import EXIT_DIAGNOSTICS, EXIT_OK, UsageError, add_output_flags
from hdsl.cli._files import collect, write_atomic

EXAMPLES = """\
examples:
  hdslc fmt my.hdsl                  print the canonical form
  hdslc fmt --check heuristics/      exit 1 if any file is not canonical
  hdslc fmt --write my.hdsl          rewrite in place (atomically)
"""


def add_parser(sub) -> None:
    p = sub.add_parser("fmt", help="format .hdsl files canonically", description="Format .hdsl files. The canonical form parses back to the same tree, comments included.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="*", metavar="FILE")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="report files that are not canonical (exit 1), change nothing")
    mode.add_argument("-w", "--write", action="store_true", help="rewrite files in place")
    p.add_argument("--builtin", action="store_true", help="the shipped heuristic library")
    add_output_flags(p)
    p.set_defaults(func=run)


def run(args, ui) -> int:
    from hdsl.dsl.diagnostics import render
    from hdsl.dsl.formatter import format_module
    from hdsl.dsl.parser import decode, parse

    files = collect(args.files, builtin=args.builtin)
    failed = False
    changed = []
    for f in files:
        try:
            data = Path(f).read_bytes()
        except OSError as exc:
            raise UsageError(f"{f}: cannot read: {exc.strerror or exc}") from None
        text, diags = decode(data, f)
        module = None
        if text is not None:
            module, diags = parse(text, f)
        if module is None or diags:
            failed = True
            for d in diags:
                ui.error(render(d, text))
            continue
        out = format_module(module)
        if out != text:
            changed.append(f)
        if args.check:
            continue
        if args.write:
            if out != text:
                write_atomic(f, out)
        else:
            from hdsl.dsl.highlight import print_source  # coloured on a terminal, the bare text elsewhere

            print_source(out.rstrip("\n"), ui.console, ui.out)
    if args.check:
        for f in changed:
            ui.error(f"would reformat {f}")
        if not ui.quiet:
            (ui.error if changed else ui.out)(f"{len(changed)} of {len(files)} file{'s' * (len(files) != 1)} not canonically formatted")
        return EXIT_DIAGNOSTICS if (changed or failed) else EXIT_OK
    if args.write:
        ui.info(f"reformatted {len(changed)} of {len(files)} file{'s' * (len(files) != 1)}")
    return EXIT_DIAGNOSTICS if failed else EXIT_OK
