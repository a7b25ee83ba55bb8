"""Source text → AST, with every syntax error as a located diagnostic.

``parse(text, path)`` never raises on bad input: it returns ``(module, diags)``
where ``module`` is None when the text does not parse. Guards keep hostile
input (huge files, NUL bytes, 10,000 nested parentheses) from turning into a
crash: size and depth limits are diagnostics like any other.
"""

from __future__ import annotations

import re
import sys
from contextlib import contextmanager
from dataclasses import replace
from functools import lru_cache
from importlib import resources

import lark
from lark import Lark, Token, Transformer, v_args
from lark.exceptions import UnexpectedCharacters, UnexpectedEOF, UnexpectedInput, UnexpectedToken, VisitError

from hdsl.dsl import ast as A
from hdsl.dsl.diagnostics import Diagnostic, Span

MAX_SOURCE_BYTES = 1_000_000
MAX_DEPTH = 200  # nesting of expressions (parentheses, calls, operator chains)
MAX_PROGRAMS = 1000

_KEYWORDS = {
    "heuristic", "attacker", "param", "draw", "let", "seek", "move", "steer",
    "in", "float", "int", "if", "then", "else", "and", "or", "not", "true", "false",
}

# Terminal names → words, for "expected one of ..." messages.
_TOKEN_WORDS = {
    "NAME": "a name",
    "NUMBER": "a number",
    "KIND": "'heuristic' or 'attacker'",
    "PTYPE": "'float' or 'int'",
    "LBRACE": "'{'",
    "RBRACE": "'}'",
    "LPAR": "'('",
    "RPAR": "')'",
    "COMMA": "','",
    "COLON": "':'",
    "DOT": "'.'",
    "EQUAL": "'='",
    "PLUS": "'+'",
    "MINUS": "'-'",
    "STAR": "'*'",
    "SLASH": "'/'",
    "PERCENT": "'%'",
    "LESSTHAN": "'<'",
    "MORETHAN": "'>'",
    "$END": "end of file",
}


def grammar_text() -> str:
    return resources.files("hdsl.dsl").joinpath("grammar.lark").read_text(encoding="utf-8")


@lru_cache(maxsize=1)
def _parser() -> Lark:
    return Lark(
        grammar_text(),
        parser="lalr",
        lexer="basic",  # longest match: `letx` is one name, never `let x`
        strict=True,
        propagate_positions=True,
        maybe_placeholders=False,
        start=["start", "stmt"],
    )


def _span_of(meta) -> Span:
    return Span(meta.line, meta.column, meta.end_line, meta.end_column)


def _tok_span(tok: Token) -> Span:
    return Span(tok.line, tok.column, tok.end_line or tok.line, tok.end_column or tok.column + len(tok))


def _binary(op: A.BinOp):
    @v_args(meta=True)
    def build(self, meta, children):
        left, right = children
        return A.Binary(op, left, right, _span_of(meta))

    return build


class _Build(Transformer):
    """Lark tree → AST. Rule names are dispatched here, and nowhere after."""

    def __init__(self, path: str):
        super().__init__()
        self.path = path

    # -- literals and names
    def number(self, children):
        (tok,) = children
        return _number(tok)

    @v_args(meta=True)
    def true(self, meta, _):
        return A.Bool(True, _span_of(meta))

    @v_args(meta=True)
    def false(self, meta, _):
        return A.Bool(False, _span_of(meta))

    def name(self, children):
        (tok,) = children
        return A.Name(str(tok), _tok_span(tok))

    @v_args(meta=True)
    def field(self, meta, children):
        obj, tok = children
        return A.Field(obj, str(tok), _span_of(meta), _tok_span(tok))

    @v_args(meta=True)
    def call(self, meta, children):
        tok, *args = children
        args = [a for a in args if a is not None]
        return A.Call(str(tok), tuple(args), _span_of(meta), _tok_span(tok))

    # -- operators
    add, sub, mul, div, mod = (_binary(o) for o in (A.BinOp.ADD, A.BinOp.SUB, A.BinOp.MUL, A.BinOp.DIV, A.BinOp.MOD))
    lt, le, gt, ge, eq, ne = (_binary(o) for o in (A.BinOp.LT, A.BinOp.LE, A.BinOp.GT, A.BinOp.GE, A.BinOp.EQ, A.BinOp.NE))
    and_op, or_op = _binary(A.BinOp.AND), _binary(A.BinOp.OR)

    @v_args(meta=True)
    def neg_op(self, meta, children):
        (x,) = children
        return A.Unary(A.UnOp.NEG, x, _span_of(meta))

    @v_args(meta=True)
    def not_op(self, meta, children):
        (x,) = children
        return A.Unary(A.UnOp.NOT, x, _span_of(meta))

    @v_args(meta=True)
    def if_expr(self, meta, children):
        c, a, b = children
        return A.If(c, a, b, _span_of(meta))

    # -- statements
    def pos_number(self, children):
        return _number(children[0])

    def neg_number(self, children):
        n = _number(children[0])
        return A.Num(-n.value, n.is_int, n.span)

    @v_args(meta=True)
    def param_decl(self, meta, children):
        name, ptype, lo, hi, default = children
        return A.Param(str(name), str(ptype), lo, hi, default, _span_of(meta), _tok_span(name))

    @v_args(meta=True)
    def draw_decl(self, meta, children):
        name, expr = children
        return A.Draw(str(name), expr, _span_of(meta), _tok_span(name))

    @v_args(meta=True)
    def let_decl(self, meta, children):
        name, expr = children
        return A.Let(str(name), expr, _span_of(meta), _tok_span(name))

    @v_args(meta=True)
    def seek_out(self, meta, children):
        return A.Seek(children[0], _span_of(meta))

    @v_args(meta=True)
    def move_out(self, meta, children):
        return A.Move(children[0], _span_of(meta))

    @v_args(meta=True)
    def steer_out(self, meta, children):
        return A.Steer(children[0], children[1], _span_of(meta))

    @v_args(meta=True)
    def program(self, meta, children):
        kind, name, *decls, output = children
        return A.Program(str(kind), str(name), tuple(decls), output, _span_of(meta), _tok_span(name))

    def start(self, children):
        return list(children)

    def stmt(self, children):
        return children[0]


def _number(tok: Token) -> A.Num:
    text = str(tok)
    span = _tok_span(tok)
    if re.fullmatch(r"\d+", text):
        return A.Num(int(text), True, span)
    value = float(text)
    return A.Num(value, False, span)


# ------------------------------------------------------------------ errors


def _expected_words(expected, piece: str = "file") -> str:
    words = []
    expected = set(expected)
    if "NAME" in expected:  # in an expression, `float` only starts the call float(x): "a name" says enough
        expected.discard("PTYPE")
    ops = {t for t in expected if _literal_of(t) in {"+", "-", "*", "/", "%", "<", ">", "<=", ">=", "==", "!=", "and", "or", "."}}
    if len(ops) >= 6:
        expected -= ops
        words.append("an operator")
    for name in sorted(expected):
        if name == "$END":
            words.append(f"end of {piece}")
        elif name in _TOKEN_WORDS:
            words.append(_TOKEN_WORDS[name])
        else:
            pattern = _literal_of(name)
            words.append(f"'{pattern}'" if pattern else name.lower())
    words = sorted(set(words))
    if len(words) == 1:
        return words[0]
    if len(words) > 8:
        return ", ".join(words[:8]) + f" (or {len(words) - 8} more)"
    return ", ".join(words[:-1]) + " or " + words[-1]


@lru_cache(maxsize=None)
def _terminal_literals() -> dict[str, str]:
    out = {}
    for t in _parser().terminals:
        if t.pattern.type == "str":
            out[t.name] = t.pattern.value
    return out


def _literal_of(name: str) -> str | None:
    return _terminal_literals().get(name)


def _describe_token(tok: Token) -> str:
    if tok.type == "$END":
        return "end of file"
    text = str(tok)
    if len(text) > 20:
        text = text[:20] + "…"
    return f"'{text}'"


_PYTHON_HINT = re.compile(r"^\s*(def|import|from|class|return|for|while|print)\b|^\s*if\b.*:\s*$", re.M)


def _syntax_diag(path: str, exc: UnexpectedInput, source: str, piece: str = "file") -> Diagnostic:
    notes: tuple[str, ...] = ()
    if isinstance(exc, UnexpectedCharacters):
        line, col = exc.line, exc.column
        ch = source[exc.pos_in_stream] if 0 <= exc.pos_in_stream < len(source) else "?"
        shown = repr(ch) if (ch.isprintable() and ch not in "'\"") else f"U+{ord(ch):04X}"
        if ch in "'\"":
            shown = f"'{ch}'"
        msg = f"unexpected character {shown}"
        if ch in "'\"":
            notes = ("hdsl has no strings",)
        elif ch == "[":
            notes = ("build a vector with vec(x, y)",)
        code = "syntax"
    elif isinstance(exc, UnexpectedEOF):
        line, col = _end_position(source)
        msg = f"unexpected end of {piece}; expected {_expected_words(exc.expected, piece)}"
        code = "syntax"
    else:
        assert isinstance(exc, UnexpectedToken)
        tok = exc.token
        if tok.type == "$END":
            line, col = _end_position(source)
        else:
            line, col = tok.line, tok.column
        expected = exc.accepts or exc.expected
        msg = f"unexpected {_describe_token(tok) if tok.type != '$END' else 'end of ' + piece}; expected {_expected_words(expected, piece)}"
        if tok.type != "$END" and str(tok) in _KEYWORDS and "NAME" in expected:
            notes = (f"'{tok}' is a keyword and cannot be used as a name",)
        code = "syntax"
    source_lines = source.split("\n")
    line_text = source_lines[line - 1] if 0 < line <= len(source_lines) else ""
    if _PYTHON_HINT.search(line_text):
        notes = notes + ("this looks like Python; an hdsl program is `heuristic NAME { ... }` with let/param/draw and one seek/move/steer",)
    width = 1
    if isinstance(exc, UnexpectedToken) and exc.token.type != "$END":
        width = max(1, len(str(exc.token).splitlines()[0]) if str(exc.token) else 1)
    return Diagnostic(path, Span(line, col, line, col + width), msg, code, notes=notes)


def _end_position(source: str) -> tuple[int, int]:
    lines = source.split("\n")
    return len(lines), len(lines[-1]) + 1


# ------------------------------------------------------------------ guards


def _guard(text: str, path: str) -> list[Diagnostic]:
    diags = []
    if len(text) > MAX_SOURCE_BYTES:
        diags.append(Diagnostic(path, Span(1, 1, 1, 2), f"file too large ({len(text):,} characters; the limit is {MAX_SOURCE_BYTES:,})", "too-large"))
        return diags
    nul = text.find("\0")
    if nul >= 0:
        line = text.count("\n", 0, nul) + 1
        col = nul - (text.rfind("\n", 0, nul) + 1) + 1
        diags.append(Diagnostic(path, Span.point(line, col), "NUL byte in source", "syntax"))
    # bracket nesting, scanned without recursion
    depth = 0
    line, col = 1, 0
    in_comment = False
    for ch in text:
        col += 1
        if ch == "\n":
            line, col, in_comment = line + 1, 0, False
            continue
        if in_comment:
            continue
        if ch == "#":
            in_comment = True
        elif ch == "(":
            depth += 1
            if depth > MAX_DEPTH:
                diags.append(Diagnostic(path, Span.point(line, col), f"expression nested too deeply (more than {MAX_DEPTH} levels)", "too-deep"))
                break
        elif ch == ")":
            depth = max(0, depth - 1)
    return diags


def _tree_depth(tree) -> int:
    """Depth of a Lark tree, computed without recursion."""
    best = 0
    stack = [(tree, 1)]
    while stack:
        node, d = stack.pop()
        best = max(best, d)
        if isinstance(node, lark.Tree):
            stack.extend((c, d + 1) for c in node.children)
    return best


@contextmanager
def deep_recursion(limit: int = 20_000):
    """Our passes recurse over the tree; depth is bounded by MAX_DEPTH, so this is safe."""
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, limit))
    try:
        yield
    finally:
        sys.setrecursionlimit(old)


# ------------------------------------------------------------------ parse


def decode(data: bytes, path: str) -> tuple[str | None, list[Diagnostic]]:
    """Bytes → text, with a located diagnostic for invalid UTF-8."""
    try:
        return data.decode("utf-8"), []
    except UnicodeDecodeError as exc:
        before = data[: exc.start]
        line = before.count(b"\n") + 1
        col = len(before[before.rfind(b"\n") + 1 :].decode("utf-8")) + 1  # in characters, like every column
        return None, [Diagnostic(path, Span.point(line, col), f"file is not valid UTF-8 (byte 0x{data[exc.start]:02x} at offset {exc.start})", "encoding")]


def parse(text: str, path: str = "<string>") -> tuple[A.Module | None, list[Diagnostic]]:
    """Parse source text. Returns (module or None, diagnostics)."""
    if text.startswith("\ufeff"):
        text = text[1:]
    diags = _guard(text, path)
    if diags:
        return None, diags
    comments: list[Token] = []
    try:
        tree = _parser().parse(text, start="start")
    except UnexpectedInput as exc:
        return None, _recover(text, path, exc)
    depth = _tree_depth(tree)
    if depth > MAX_DEPTH:  # the generated Python nests about one level per level here; CPython allows 200
        return None, [Diagnostic(path, Span(1, 1, 1, 2), f"program nested too deeply ({depth} levels of syntax)", "too-deep")]
    with deep_recursion():
        try:
            programs = _Build(path).transform(tree)
        except VisitError as exc:  # unwrap exceptions raised inside the transformer
            raise exc.orig_exc from None
    if len(programs) > MAX_PROGRAMS:
        return None, [Diagnostic(path, Span(1, 1, 1, 2), f"too many programs in one file ({len(programs)}; the limit is {MAX_PROGRAMS})", "too-large")]
    comments = _comments(text)
    module = _attach_comments(programs, comments, path)
    if not module.programs:
        return module, [Diagnostic(path, Span(1, 1, 1, 2), "file defines no heuristic; expected `heuristic NAME { ... }`", "empty", severity="error")]
    return module, []


_COMMENT_RE = re.compile(r"#[^\n]*")


def _comments(text: str) -> list[tuple[int, int, str]]:
    """(line, col, text) of each comment. Only called on text that lexed, so
    every '#' outside a comment is impossible: hdsl has no strings."""
    out = []
    for m in _COMMENT_RE.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        col = m.start() - (text.rfind("\n", 0, m.start()) + 1) + 1
        out.append((line, col, m.group(0)[1:].rstrip()))
    return out


def _attach_comments(programs: list[A.Program], comments, path: str) -> A.Module:
    pending = list(comments)

    def take_before(line: int) -> tuple[str, ...]:
        got = []
        while pending and pending[0][0] < line:
            got.append(pending.pop(0)[2])
        return tuple(got)

    def take_on(line: int) -> str | None:
        if pending and pending[0][0] == line:
            return pending.pop(0)[2]
        return None

    new_programs = []
    for prog in programs:
        lead = take_before(prog.span.line)
        trailing = take_on(prog.span.line)
        new_decls = []
        for stmt in list(prog.decls) + [prog.output]:
            before = take_before(stmt.span.line)
            inner = take_before(stmt.span.end_line)  # comments inside a multi-line statement
            tr = take_on(stmt.span.end_line)
            new_decls.append(replace(stmt, comments=before + inner, trailing=tr))
        closing = take_before(prog.span.end_line)
        tail = take_on(prog.span.end_line)
        if tail is not None:
            closing = closing + (tail,)
        new_programs.append(
            replace(prog, decls=tuple(new_decls[:-1]), output=new_decls[-1], comments=lead, trailing=trailing, closing_comments=closing)
        )
    end = tuple(c[2] for c in pending)
    return A.Module(tuple(new_programs), path, end)


_PROGRAM_START = re.compile(r"^[ \t]*(heuristic|attacker)\b", re.M)
_STMT_START = re.compile(r"\b(param|draw|let|seek|move|steer)\b")
_NAME_SLOT = re.compile(r"\b(param|draw|let)\s+\Z")  # a keyword right after these is a misused name, not a statement


def _blank_outside(text: str, start: int, end: int) -> str:
    """Keep text[start:end]; blank everything else but newlines, so positions stay exact."""
    def blank(s: str) -> str:
        return re.sub(r"[^\n]", " ", s)

    return blank(text[:start]) + text[start:end] + blank(text[end:])


def _cut(text: str, end: int) -> str:
    """text up to `end`, without trailing comments and blanks: a piece parsed on
    its own ends there, so an error at its end is located there, not at the
    end of the file."""
    return _COMMENT_RE.sub(lambda m: " " * len(m.group(0)), text[:end]).rstrip()


def _recover(text: str, path: str, first: UnexpectedInput) -> list[Diagnostic]:
    """Report one syntax error per broken statement, not just the first in the file."""
    diags = [_syntax_diag(path, first, _cut(text, len(text)))]
    seen = {(diags[0].span.line, diags[0].span.col)}
    starts = [m.start() for m in _PROGRAM_START.finditer(text)] or [0]
    bounds = list(zip(starts, starts[1:] + [len(text)]))
    parser = _parser()
    for p0, p1 in bounds:
        chunk_text = _blank_outside(text, p0, p1)
        try:
            parser.parse(chunk_text, start="start")
            continue
        except UnexpectedInput as exc:
            d = _syntax_diag(path, exc, _cut(text, p1), "program")
            if (d.span.line, d.span.col) not in seen and not isinstance(exc, UnexpectedEOF):
                seen.add((d.span.line, d.span.col))
                diags.append(d)
            err_line = d.span.line
        # statement-level: each statement after the error line, parsed on its own
        uncommented = _COMMENT_RE.sub(lambda m: " " * len(m.group(0)), text)
        stmts = [m.start() for m in _STMT_START.finditer(uncommented, p0, p1)
                 if not _NAME_SLOT.search(uncommented, max(p0, m.start() - 40), m.start())]  # `let seek = ...` is one statement
        for s0, s1 in zip(stmts, stmts[1:] + [p1]):
            s_line = text.count("\n", 0, s0) + 1
            if s_line <= err_line:
                continue
            seg = text[s0:s1]
            close = seg.rfind("}")
            if s1 == p1 and close >= 0:
                seg_end = s0 + close
            else:
                seg_end = s1
            try:
                parser.parse(_blank_outside(text, s0, seg_end), start="stmt")
            except UnexpectedInput as exc:
                d = _syntax_diag(path, exc, _cut(text, seg_end), "statement")
                if (d.span.line, d.span.col) not in seen:
                    seen.add((d.span.line, d.span.col))
                    diags.append(d)
    diags.sort(key=lambda d: (d.span.line, d.span.col))
    return diags
