"""``hdslc lsp``: the language server, over stdio, on pygls.

A thin layer: diagnostics come from the CLI's own checker (``analysis.check_text``
calls ``load_sources``, as ``hdslc check`` does), formatting from the canonical
formatter, hover and completion from the op table and the type system. This
module converts between LSP and those, and schedules the work:

- Diagnostics are debounced per document (``DEBOUNCE_S`` after the last
  change; at once on open and save) and computed on one worker thread, so the
  server keeps answering while a large or hostile file is checked. A result
  for a version that has since changed is dropped, not published.
- Requests (hover, completion, ...) read a token index of the document's
  current text and the checker's types from its last clean version.
- Every handler is guarded: an unexpected error is logged to stderr and the
  request answers null (or the diagnostics say "internal error"), so one bad
  input never takes the server down.

Positions: the parser counts columns in code points; the client in the
position encoding agreed at initialize (UTF-16 unless it offers another).
"""

from __future__ import annotations

import asyncio
import logging
import sys
import threading
from concurrent.futures import ThreadPoolExecutor

from lsprotocol import types as L
from pygls.lsp.server import LanguageServer

from hdsl import __version__
from hdsl.lsp import analysis as A

DEBOUNCE_S = 0.1
WORKER_STACK = 64 * 1024 * 1024  # the passes recurse (bounded by the parser's depth limit); give them room

log = logging.getLogger("hdsl.lsp")

_SYMBOL_KINDS = {
    "heuristic": L.SymbolKind.Class,
    "attacker": L.SymbolKind.Class,
    "param": L.SymbolKind.TypeParameter,
    "draw": L.SymbolKind.Constant,
    "let": L.SymbolKind.Variable,
    "output": L.SymbolKind.Event,
}
_COMPLETION_KINDS = {
    "keyword": L.CompletionItemKind.Keyword,
    "function": L.CompletionItemKind.Function,
    "variable": L.CompletionItemKind.Variable,
    "constant": L.CompletionItemKind.Constant,
    "property": L.CompletionItemKind.Property,
    "field": L.CompletionItemKind.Field,
}


class _Doc:
    __slots__ = ("uri", "path", "text", "version", "types", "analysis", "pending")

    def __init__(self, uri: str, path: str, text: str, version: int | None):
        self.uri, self.path, self.text, self.version = uri, path, text, version
        self.types: dict | None = None  # binding types of the last version that checked clean
        self.analysis: A.Analysis | None = None
        self.pending: asyncio.Task | None = None


class HdslServer(LanguageServer):
    def __init__(self):
        super().__init__("hdslc", __version__, text_document_sync_kind=L.TextDocumentSyncKind.Incremental)
        self.docs: dict[str, _Doc] = {}
        self._pool: ThreadPoolExecutor | None = None

    # -------------------------------------------------------- plumbing

    @property
    def encoding(self) -> str:
        enc = getattr(self.server_capabilities, "position_encoding", None) if self.protocol else None
        return str(getattr(enc, "value", enc) or "utf-16")

    def pool(self) -> ThreadPoolExecutor:
        if self._pool is None:
            old = threading.stack_size()
            threading.stack_size(WORKER_STACK)
            try:
                self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="hdsl-check")
                self._pool.submit(lambda: None).result()  # start the thread now, with the big stack
            finally:
                threading.stack_size(old)
        return self._pool

    def sync(self, uri: str) -> _Doc | None:
        """Refresh our record of an open document from pygls' workspace."""
        doc = self.docs.get(uri)
        if doc is None:
            return None
        td = self.workspace.get_text_document(uri)
        if td.source != doc.text or td.version != doc.version:
            doc.text, doc.version, doc.analysis = td.source, td.version, None
        return doc

    def analysis(self, uri: str) -> tuple[_Doc, A.Analysis] | None:
        doc = self.sync(uri)
        if doc is None:
            return None
        if doc.analysis is None:
            doc.analysis = A.Analysis(doc.text, doc.types)
        return doc, doc.analysis

    def pos_in(self, doc: _Doc, position: L.Position) -> tuple[int, int]:
        lines = doc.analysis.index.lines if doc.analysis else doc.text.split("\n")
        line = max(0, min(position.line, len(lines) - 1))
        return line, A.from_units(lines[line], position.character, self.encoding)

    def lsp_pos(self, lines: list[str], line: int, col: int) -> L.Position:
        line = max(0, min(line, len(lines) - 1))
        return L.Position(line=line, character=A.to_units(lines[line], col, self.encoding))

    def lsp_range(self, lines: list[str], start: tuple[int, int], end: tuple[int, int]) -> L.Range:
        return L.Range(start=self.lsp_pos(lines, *start), end=self.lsp_pos(lines, *end))

    def tok_range(self, lines: list[str], tok: A.Tok) -> L.Range:
        return self.lsp_range(lines, (tok.line, tok.col), (tok.line, tok.end))

    # -------------------------------------------------------- diagnostics

    def schedule(self, uri: str, delay: float) -> None:
        doc = self.sync(uri)
        if doc is None:
            return
        if doc.pending is not None and not doc.pending.done():
            doc.pending.cancel()
        doc.pending = asyncio.get_running_loop().create_task(self._check_later(doc, delay))

    async def _check_later(self, doc: _Doc, delay: float) -> None:
        if delay > 0:
            await asyncio.sleep(delay)
        text, version = doc.text, doc.version
        loop = asyncio.get_running_loop()
        result = await loop.run_in_executor(self.pool(), _safe_check, text, doc.path)
        if self.docs.get(doc.uri) is not doc or doc.version != version or doc.text != text:
            return  # superseded by a newer edit (or closed): its own check publishes
        if result.binding_types is not None:
            doc.types = result.binding_types
            doc.analysis = None
        lines = text.split("\n")
        diags = [self.lsp_diagnostic(doc.uri, lines, d) for d in result.diagnostics]
        self.text_document_publish_diagnostics(L.PublishDiagnosticsParams(uri=doc.uri, diagnostics=diags, version=version))

    def lsp_diagnostic(self, uri: str, lines: list[str], d) -> L.Diagnostic:
        rng = self.lsp_range(lines, *A.span_range(d.span, lines))
        related = [L.DiagnosticRelatedInformation(location=L.Location(uri=uri, range=rng), message=note) for note in d.notes]
        return L.Diagnostic(
            range=rng,
            message=d.message,
            severity={"error": L.DiagnosticSeverity.Error, "warning": L.DiagnosticSeverity.Warning}.get(d.severity, L.DiagnosticSeverity.Information),
            code=d.code,
            source="hdslc",
            related_information=related or None,
        )


def _safe_check(text: str, path: str) -> A.CheckResult:
    try:
        return A.check_text(text, path)
    except Exception as exc:  # noqa: BLE001 - a bug in hdsl becomes a diagnostic, never a dead server
        log.exception("checker crashed")
        from hdsl.dsl.diagnostics import NO_SPAN, Diagnostic

        return A.CheckResult([Diagnostic(path, NO_SPAN, f"internal error in the hdsl checker ({type(exc).__name__}: {exc}); this is a bug in hdsl, please report it", "internal")], None)


def _request(server: HdslServer, feature: str, options=None, analysed: bool = True):
    """Register `fn(ls, params, doc, an)` as the server's handler of the request `feature` on one
    document: `doc` its record, `an` its analysis (None unless `analysed`). The handler answers
    null for a document that is not open, and is guarded: an unexpected error is logged and
    answers null."""
    def wrap(fn):
        def handler(ls: HdslServer, params):
            try:
                if analysed:
                    got = ls.analysis(params.text_document.uri)
                    return None if got is None else fn(ls, params, *got)
                doc = ls.sync(params.text_document.uri)
                return None if doc is None else fn(ls, params, doc, None)
            except Exception:  # noqa: BLE001 - one bad input never takes the server down
                log.exception("%s failed", fn.__name__)
                return None

        handler.__name__ = fn.__name__
        server.feature(feature, options)(handler)
        return fn
    return wrap


def _open(ls: HdslServer, params: L.DidOpenTextDocumentParams):
    td = params.text_document
    path = ls.workspace.get_text_document(td.uri).path or td.uri
    ls.docs[td.uri] = _Doc(td.uri, path, td.text, td.version)
    ls.schedule(td.uri, 0)


def _close(ls: HdslServer, params: L.DidCloseTextDocumentParams):
    doc = ls.docs.pop(params.text_document.uri, None)
    if doc is not None and doc.pending is not None:
        doc.pending.cancel()
    ls.text_document_publish_diagnostics(L.PublishDiagnosticsParams(uri=params.text_document.uri, diagnostics=[]))


# document notifications: open and save check at once, a change after DEBOUNCE_S, close clears the diagnostics
_NOTIFICATIONS = {
    L.TEXT_DOCUMENT_DID_OPEN: _open,
    L.TEXT_DOCUMENT_DID_CHANGE: lambda ls, params: ls.schedule(params.text_document.uri, DEBOUNCE_S),
    L.TEXT_DOCUMENT_DID_SAVE: lambda ls, params: ls.schedule(params.text_document.uri, 0),
    L.TEXT_DOCUMENT_DID_CLOSE: _close,
}


def _notification(fn):
    async def handler(ls: HdslServer, params):  # async: pygls runs it on the event loop, where schedule() needs to be
        fn(ls, params)
    return handler


def make_server() -> HdslServer:
    server = HdslServer()
    for feature, fn in _NOTIFICATIONS.items():
        server.feature(feature)(_notification(fn))

    @_request(server, L.TEXT_DOCUMENT_HOVER)
    def hover(ls: HdslServer, params: L.HoverParams, doc: _Doc, an: A.Analysis):
        h = an.hover(*ls.pos_in(doc, params.position))
        if h is None:
            return None
        return L.Hover(contents=L.MarkupContent(kind=L.MarkupKind.Markdown, value=h.text), range=ls.tok_range(an.index.lines, h.tok))

    @_request(server, L.TEXT_DOCUMENT_COMPLETION, L.CompletionOptions(trigger_characters=["."]))
    def completion(ls: HdslServer, params: L.CompletionParams, doc: _Doc, an: A.Analysis):
        items = [
            L.CompletionItem(
                label=it["label"], kind=_COMPLETION_KINDS[it["kind"]], detail=it["detail"],
                documentation=L.MarkupContent(kind=L.MarkupKind.Markdown, value=it["doc"]) if it["doc"] else None,
            )
            for it in an.complete(*ls.pos_in(doc, params.position))
        ]
        return L.CompletionList(is_incomplete=False, items=items)

    @_request(server, L.TEXT_DOCUMENT_DEFINITION)
    def definition(ls: HdslServer, params: L.DefinitionParams, doc: _Doc, an: A.Analysis):
        tok = an.definition(*ls.pos_in(doc, params.position))
        return None if tok is None else L.Location(uri=doc.uri, range=ls.tok_range(an.index.lines, tok))

    @_request(server, L.TEXT_DOCUMENT_REFERENCES)
    def references(ls: HdslServer, params: L.ReferenceParams, doc: _Doc, an: A.Analysis):
        include = params.context.include_declaration if params.context else True
        toks = an.references(*ls.pos_in(doc, params.position), include_declaration=include)
        return [L.Location(uri=doc.uri, range=ls.tok_range(an.index.lines, t)) for t in toks]

    @_request(server, L.TEXT_DOCUMENT_DOCUMENT_SYMBOL)
    def document_symbol(ls: HdslServer, params: L.DocumentSymbolParams, doc: _Doc, an: A.Analysis):
        lines = an.index.lines

        def sym(s) -> L.DocumentSymbol:
            return L.DocumentSymbol(
                name=s["name"], detail=s["detail"], kind=_SYMBOL_KINDS[s["kind"]],
                range=ls.lsp_range(lines, *s["range"]), selection_range=ls.lsp_range(lines, *s["selection"]),
                children=[sym(c) for c in s.get("children", [])] or None,
            )

        return [sym(s) for s in an.symbols()]

    @_request(server, L.TEXT_DOCUMENT_FORMATTING, analysed=False)
    def formatting(ls: HdslServer, params: L.DocumentFormattingParams, doc: _Doc, an: None):
        out = A.format_text(doc.text, doc.path)
        if out is None or out == doc.text:
            return [] if out is not None else None
        lines = doc.text.split("\n")
        end = ls.lsp_pos(lines, len(lines) - 1, len(lines[-1]))
        return [L.TextEdit(range=L.Range(start=L.Position(line=0, character=0), end=end), new_text=out)]

    return server


def serve() -> int:
    """Run the server on stdin/stdout until the client says exit."""
    logging.basicConfig(stream=sys.stderr, level=logging.WARNING, format="hdslc lsp: %(levelname)s: %(message)s")
    server = make_server()
    server.start_io()
    return 0
