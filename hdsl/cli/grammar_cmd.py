"""hdslc grammar: print the grammar (Lark, or GBNF for constrained decoding: llama.cpp, llguidance)."""

from __future__ import annotations

import argparse

from hdsl.cli._common import EXIT_OK, UsageError

EXAMPLES = """\
examples:
  hdslc grammar                      the Lark grammar the parser uses
  hdslc grammar --format gbnf > hdsl.gbnf   GBNF for grammar-constrained decoding (llama.cpp, llguidance)
"""


def add_parser(sub) -> None:
    p = sub.add_parser("grammar", help="print the language grammar", description="Print the hdsl grammar.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--format", choices=("lark", "gbnf"), default="lark")
    p.set_defaults(func=run)


def run(args, ui) -> int:
    from hdsl.dsl.parser import grammar_text

    text = grammar_text()
    if args.format == "gbnf":
        try:
            from hdsl.llm.gbnf import to_gbnf
        except ImportError as exc:  # pragma: no cover - shipped together
            raise UsageError(f"GBNF export unavailable: {exc}") from None
        text = to_gbnf(text)
    ui.out(text.rstrip("\n"))
    return EXIT_OK
