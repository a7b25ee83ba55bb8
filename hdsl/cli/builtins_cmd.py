"""hdslc builtins: the language's builtins, read from the op table."""

from __future__ import annotations

import argparse

from hdsl.cli._common import EXIT_OK, add_output_flags

EXAMPLES = """\
examples:
  hdslc builtins                     every builtin: signature, meaning, edge cases
  hdslc builtins --json              the same, machine-readable
"""


def add_parser(sub) -> None:
    p = sub.add_parser("builtins", help="list the builtins", description="The builtins of hdsl, from the op table.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_output_flags(p)
    p.set_defaults(func=run)


def run(args, ui) -> int:
    from hdsl.dsl.ops import CATEGORIES, OPS

    if ui.json:
        ui.emit_json([
            {"name": op.name, "category": op.category, "signature": op.signature_text(), "doc": op.doc, "edge": op.edge}
            for op in OPS.values()
        ])
        return EXIT_OK
    from rich.table import Table

    for cat, title in CATEGORIES.items():
        table = Table(title=title, title_justify="left", show_lines=False)
        table.add_column("signature", style="bold", no_wrap=True)
        table.add_column("meaning")
        table.add_column("edge cases", style="dim")
        for op in OPS.values():
            if op.category == cat:
                table.add_row(op.signature_text().replace(" | ", "\n"), op.doc, op.edge)
        ui.table(table)
    return EXIT_OK
