"""hdslc lsp: the hdsl language server (LSP over stdio), for editors."""

from __future__ import annotations

import argparse

from hdsl.cli._common import EXIT_USAGE

EXAMPLES = """\
examples:
  hdslc lsp                          speak LSP on stdin/stdout (an editor starts this)
  pip install 'hdsl[lsp]'            the server's dependencies (pygls, lsprotocol)

See docs/editors.md for VS Code, Neovim and Helix.
"""

MISSING = (
    "hdslc lsp: the language server needs the optional 'lsp' dependencies ({name} is not installed).\n"
    "Install them with:  pip install 'hdsl[lsp]'"
)


def add_parser(sub) -> None:
    p = sub.add_parser("lsp", help="run the language server for editors (LSP over stdio)",
                       description="Run the hdsl language server: diagnostics as you type (those of `hdslc check`), hover, "
                                   "completion, go to definition, references, formatting and an outline, over stdin/stdout.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--stdio", action="store_true", help="use stdin/stdout (the default and only transport; accepted because editors pass it)")
    p.set_defaults(func=run)


def run(args, ui) -> int:
    for name in ("pygls", "lsprotocol"):
        try:
            __import__(name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and exc.name.split(".")[0] != name:
                raise
            ui.error(MISSING.format(name=name))
            return EXIT_USAGE
    import sys

    from hdsl.lsp.server import serve

    if sys.stdin.isatty():
        ui.error("hdslc lsp: speaking LSP on stdin/stdout; an editor starts this (see docs/editors.md). Ctrl-C to quit.")
    return serve()
