"""What the language server knows about a document, with no LSP library in sight.

Diagnostics are exactly ``hdslc check``'s: ``check_text`` calls the same
``load_sources`` the CLI runs (parse, then check). Everything else —
hover, completion, definition, references, the outline — reads a token index
(``Index``) built by a small regular-expression scanner, so it keeps working
while the file does not parse (which is most of the time while typing), and
the types the checker inferred for the last clean version of the file.

Positions here are 0-based (line, column) with columns in code points, as the
parser counts them; the server converts to the client's UTF-16 / UTF-8 /
UTF-32 units at the edge (``to_units``, ``from_units``).

Work is bounded: a text over the parser's size limit gets its diagnostic and
an empty index; the scanner is one linear pass; nothing recurses on the input.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from hdsl.dsl.diagnostics import Diagnostic, Span
from hdsl.dsl.ops import OPS
from hdsl.dsl.parser import MAX_SOURCE_BYTES, _KEYWORDS
from hdsl.dsl.types import AGENT_FIELDS, CONSTANTS, OBSERVATIONS, SELF_FIELDS, VEC2_FIELDS, Each, T, fields_of

# ---------------------------------------------------------------- diagnostics


@dataclass
class CheckResult:
    diagnostics: list[Diagnostic]  # the errors, then the warnings on programs that checked clean
    # program name -> binding name -> type, when the text checked clean (else None)
    binding_types: dict[str, dict[str, T]] | None


def check_text(text: str, path: str) -> CheckResult:
    """``hdslc check`` on one in-memory file: the same functions, the same diagnostics."""
    from hdsl.dsl.frontend import check_sources, lint_programs  # the front-end driver `hdslc check` runs (via check_paths)

    programs, diags = check_sources([(path, text)])
    types = None
    if not diags:
        types = {cp.name: dict(cp.binding_types) for cp in programs}
    return CheckResult(list(diags) + lint_programs(programs), types)


# ---------------------------------------------------------------- positions


def _units(ch: str, encoding: str) -> int:
    o = ord(ch)
    if encoding == "utf-16":
        return 2 if o > 0xFFFF else 1
    if encoding == "utf-8":
        if o < 0x80:
            return 1
        if o < 0x800:
            return 2
        if o < 0x10000:
            return 3
        return 4
    return 1  # utf-32: code points


def to_units(line_text: str, col: int, encoding: str) -> int:
    """A code-point column of a line as the client's column."""
    col = max(0, col)
    past = max(0, col - len(line_text))  # past the end of the line (a span at end of file): as many units as columns
    if encoding == "utf-32":
        return col
    return sum(_units(c, encoding) for c in line_text[: col - past]) + past


def from_units(line_text: str, units: int, encoding: str) -> int:
    """The client's column on a line as a code-point column (clamped to the line)."""
    if encoding == "utf-32":
        return max(0, min(units, len(line_text)))
    n = 0
    for i, c in enumerate(line_text):
        if n >= units:
            return i
        n += _units(c, encoding)
    return len(line_text)


def span_range(span: Span, lines: list[str]) -> tuple[tuple[int, int], tuple[int, int]]:
    """A diagnostic's 1-based span as 0-based ((line, col), (line, col)) in code points, the
    line clamped to the text; a column past the end of its line is kept, as `hdslc check` reports it
    (LSP clients treat it as the end of the line)."""
    def clamp(line: int, col: int) -> tuple[int, int]:
        li = max(0, min(line - 1, len(lines) - 1))
        return li, max(0, col - 1)

    start = clamp(span.line, span.col)
    end = clamp(span.end_line, span.end_col)
    if end < start:
        end = start
    return start, end


# ---------------------------------------------------------------- tokens

NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_TOKEN_RE = re.compile(
    r"(?P<ws>[ \t\r\n\f\v]+)"
    r"|(?P<comment>#[^\n]*)"
    r"|(?P<number>(?:\d+\.(?!\.)\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?)"
    r"|(?P<name>" + NAME + r")"
    r"|(?P<op>\.\.|<=|>=|==|!=|[<>+\-*/%=.{}(),:])"
    r"|(?P<other>.)",
    re.S,
)

# How much of a line before the cursor completion and hover look at: enough for
# any real expression, and it keeps the backtracking searches over it bounded.
MAX_CONTEXT = 400

DECL_KEYWORDS = ("param", "draw", "let")
STMT_KEYWORDS = DECL_KEYWORDS + ("seek", "move", "steer")
PROGRAM_KINDS = ("heuristic", "attacker")


@dataclass(frozen=True)
class Tok:
    kind: str  # "comment" | "number" | "name" | "keyword" | "op" | "other"
    text: str
    line: int  # 0-based
    col: int  # 0-based, code points
    offset: int

    @property
    def end(self) -> int:
        return self.col + len(self.text)


@dataclass
class Def:
    name: str
    how: str  # "param" | "draw" | "let"
    tok: Tok  # the name
    keyword: Tok
    last: Tok  # the declaration's last token
    text: str  # the declaration, whitespace collapsed


@dataclass
class Program:
    kind: str
    name: str
    name_tok: Tok | None
    first: int  # token indices, [first, last]
    last: int
    decls: list[Def] = field(default_factory=list)
    output: Tok | None = None
    names: dict[str, Def] = field(default_factory=dict)

    def lookup(self, name: str) -> Def | None:
        return self.names.get(name)


def tokenize(text: str) -> list[Tok]:
    """Every token but whitespace, in one linear pass."""
    out: list[Tok] = []
    line, line_start = 0, 0
    for m in _TOKEN_RE.finditer(text):
        kind = m.lastgroup
        s = m.group()
        if kind == "ws":
            nl = s.count("\n")
            if nl:
                line += nl
                line_start = m.start() + s.rfind("\n") + 1
            continue
        if kind == "name" and s in _KEYWORDS:
            kind = "keyword"
        out.append(Tok(kind, s, line, m.start() - line_start, m.start()))
    return out


class Index:
    """Tokens, programs and declarations of one document version."""

    def __init__(self, text: str):
        self.text = text
        self.lines = text.split("\n")
        self.too_large = len(text) > MAX_SOURCE_BYTES
        self.toks: list[Tok] = [] if self.too_large else tokenize(text)
        self.programs: list[Program] = self._programs()

    # -------------------------------------------------------- structure

    def _code(self, i: int, step: int) -> int | None:
        """The index of the nearest non-comment token from i (exclusive) in direction step."""
        j = i + step
        while 0 <= j < len(self.toks):
            if self.toks[j].kind != "comment":
                return j
            j += step
        return None

    def _programs(self) -> list[Program]:
        toks = self.toks
        starts = [i for i, t in enumerate(toks) if t.kind == "keyword" and t.text in PROGRAM_KINDS]
        progs = []
        for n, i in enumerate(starts):
            last = (starts[n + 1] if n + 1 < len(starts) else len(toks)) - 1
            while last > i and toks[last].kind == "comment":
                last -= 1
            j = self._code(i, 1)
            name_tok = toks[j] if j is not None and j <= last and toks[j].kind == "name" else None
            prog = Program(toks[i].text, name_tok.text if name_tok else "", name_tok, i, last)
            self._statements(prog)
            progs.append(prog)
        return progs

    def _statements(self, prog: Program) -> None:
        toks = self.toks
        stmts = [i for i in range(prog.first, prog.last + 1) if toks[i].kind == "keyword" and toks[i].text in STMT_KEYWORDS]
        for n, i in enumerate(stmts):
            kw = toks[i]
            if kw.text not in DECL_KEYWORDS:
                if prog.output is None:
                    prog.output = kw
                continue
            j = self._code(i, 1)
            if j is None or j > prog.last or toks[j].kind != "name":
                continue
            end = (stmts[n + 1] if n + 1 < len(stmts) else prog.last + 1) - 1
            while end > j and (toks[end].kind == "comment" or (end == prog.last and toks[end].text == "}")):
                end -= 1
            pieces = [t.text for t in toks[i:min(end + 1, i + 200)] if t.kind != "comment"]
            text = _join(pieces)
            if len(text) > 300:
                text = text[:300] + " …"
            if prog.lookup(toks[j].text) is None:  # a redefinition is the checker's error; the first one counts
                d = Def(toks[j].text, kw.text, toks[j], kw, toks[end], text)
                prog.decls.append(d)
                prog.names[d.name] = d

    def program_at(self, line: int, col: int) -> Program | None:
        best = None
        for p in self.programs:
            t = self.toks[p.first]
            if (t.line, t.col) <= (line, col):
                best = p
        return best

    def token_at(self, line: int, col: int) -> int | None:
        """The token under (line, col); at a token's end, the token just before (a cursor after a word)."""
        lo, hi = 0, len(self.toks)
        while lo < hi:  # first token starting after (line, col)
            mid = (lo + hi) // 2
            t = self.toks[mid]
            if (t.line, t.col) <= (line, col):
                lo = mid + 1
            else:
                hi = mid
        for i in (lo - 1, lo - 2):
            if 0 <= i < len(self.toks):
                t = self.toks[i]
                if t.line == line and t.col <= col <= t.end and t.kind in ("name", "keyword", "number"):
                    return i
        i = lo - 1
        if 0 <= i < len(self.toks):
            t = self.toks[i]
            if t.line == line and t.col <= col < t.end:
                return i
        return None

    # -------------------------------------------------------- names

    def is_field(self, i: int) -> bool:
        j = self._code(i, -1)
        return j is not None and self.toks[j].text == "."

    def is_called(self, i: int) -> bool:
        j = self._code(i, 1)
        return j is not None and self.toks[j].text == "("

    def is_value_name(self, i: int) -> bool:
        """A name that refers to a binding: not a field, not a call."""
        return self.toks[i].kind == "name" and not self.is_field(i) and not self.is_called(i)

    def resolve(self, i: int) -> tuple[Program, Def] | None:
        """The declaration a name token refers to (or is)."""
        t = self.toks[i]
        if t.kind != "name" or self.is_field(i) or self.is_called(i):
            return None
        prog = self.program_at(t.line, t.col)
        if prog is None:
            return None
        d = prog.lookup(t.text)
        return (prog, d) if d is not None else None

    def references(self, prog: Program, d: Def, include_declaration: bool = True) -> list[Tok]:
        out = []
        for i in range(prog.first, prog.last + 1):
            t = self.toks[i]
            if t.kind == "name" and t.text == d.name and self.is_value_name(i):
                if t is d.tok and not include_declaration:
                    continue
                out.append(t)
        return out

    def in_each_argument(self, line: int, col: int) -> bool:
        """Is (line, col) inside a per-element argument of a set builtin (where `it` is bound)?
        Walks back over the tokens before it, in its statement, to each unclosed '(' in turn."""
        prog = self.program_at(line, col)
        if prog is None:
            return False
        lo, hi = prog.first, prog.last + 1
        while lo < hi:  # the first token at or after (line, col)
            mid = (lo + hi) // 2
            t = self.toks[mid]
            if (t.line, t.col) < (line, col):
                lo = mid + 1
            else:
                hi = mid
        depth, arg = 0, 0
        for i in range(lo - 1, prog.first - 1, -1):
            t = self.toks[i]
            if t.kind == "comment":
                continue
            if t.text in ("{", "}") or (t.kind == "keyword" and t.text in STMT_KEYWORDS):
                return False  # the start of the statement: no call left open
            if t.text == ")":
                depth += 1
            elif t.text == "(" and depth:
                depth -= 1
            elif t.text == "(":
                j = self._code(i, -1)
                op = OPS.get(self.toks[j].text) if j is not None else None
                if op is not None and any(arg < len(s.args) and isinstance(s.args[arg], Each) for s in op.sigs):
                    return True
                arg = 0  # this call's argument is not per-element: look at the call around it
            elif t.text == "," and not depth:
                arg += 1
        return False

    def program_range(self, prog: Program) -> tuple[tuple[int, int], tuple[int, int]]:
        a, b = self.toks[prog.first], self.toks[prog.last]
        return (a.line, a.col), (b.line, b.end)


def _join(pieces: list[str]) -> str:
    out = ""
    for p in pieces:
        if not out:
            out = p
        elif p in (",", ")", ".", ":", "..") or out.endswith(("(", ".", "..")):
            out += p
        elif p == "(" and (out[-1].isalnum() or out[-1] == "_"):
            out += p
        else:
            out += " " + p
    return out


# ---------------------------------------------------------------- what a name means

KEYWORD_DOCS = {
    "heuristic": "`heuristic NAME { ... }` — a program that steers one defender (blue)",
    "attacker": "`attacker NAME { ... }` — a program that steers one attacker (red)",
    "param": "`param NAME: float|int in LO..HI = DEFAULT` — a gene the GA sets, mapped into LO..HI",
    "draw": "`draw NAME = EXPR` — a value drawn once per episode (per agent), at spawn",
    "let": "`let NAME = EXPR` — a value computed every step",
    "seek": "`seek POINT` — fly to a point (vec2) at full speed",
    "move": "`move VELOCITY` — fly with a desired velocity (vec2)",
    "steer": "`steer TURN, ACCEL` — raw turn and acceleration, each clipped to [-1, 1]",
    "in": "`param NAME: TYPE in LO..HI = DEFAULT` — the range of a param",
    "float": "the type of a float param (as a call, `float(x)`, the builtin)",
    "int": "the type of an int param",
    "if": "`if COND then A else B` — both branches are computed; the result is selected",
    "then": "`if COND then A else B`",
    "else": "`if COND then A else B`",
    "and": "logical and (bool, bool) -> bool",
    "or": "logical or (bool, bool) -> bool",
    "not": "logical not (bool) -> bool",
    "true": "the bool true",
    "false": "the bool false",
}


@dataclass
class Hover:
    text: str  # markdown
    tok: Tok


def _field_record(t: T | None, name: str) -> tuple[str, T, str] | None:
    """(record, type, meaning) of field `name` on a value of type t (t None: unknown)."""
    if t is not None:
        fields = fields_of(t)
        if fields and name in fields:
            ft, doc = fields[name]
            return str(t), ft, doc
        if t != T.ERROR:
            return None
    if name in VEC2_FIELDS:
        ft, doc = VEC2_FIELDS[name]
        return "vec2", ft, doc
    if name in SELF_FIELDS:
        ft, doc = SELF_FIELDS[name]
        return ("agent" if name in AGENT_FIELDS else "self"), ft, doc
    return None


def builtin_markdown(name: str) -> str:
    op = OPS[name]
    sigs = "\n".join(op.signature_text().split(" | "))
    out = f"```hdsl\n{sigs}\n```\n{op.doc}"
    if op.edge:
        out += f"\n\n*Edge cases:* {op.edge}"
    return out


class Analysis:
    """One document version: its index, plus the checker's types from the last clean version."""

    def __init__(self, text: str, binding_types: dict[str, dict[str, T]] | None = None):
        self.index = Index(text)
        self.types = binding_types or {}

    # -------------------------------------------------------- types

    def binding_type(self, prog: Program, name: str) -> T | None:
        return self.types.get(prog.name, {}).get(name)

    def name_type(self, prog: Program | None, name: str) -> T | None:
        if name == "it":
            return T.AGENT
        kind = prog.kind if prog else "heuristic"
        if name in OBSERVATIONS[kind]:
            return OBSERVATIONS[kind][name][0]
        if name in CONSTANTS:
            return CONSTANTS[name][0]
        if prog is not None:
            return self.binding_type(prog, name)
        return None

    def chain_type(self, prefix: str, prog: Program | None) -> T | None:
        """The type of the expression that ends `prefix` (text before a '.'), when it is
        a name, a field chain or a builtin call; None when it cannot be told."""
        s = prefix[-MAX_CONTEXT:].rstrip()
        if s.endswith(")"):
            depth = 0
            for k in range(len(s) - 1, -1, -1):
                c = s[k]
                if c == ")":
                    depth += 1
                elif c == "(":
                    depth -= 1
                    if depth == 0:
                        m = re.search(NAME + r"\s*$", s[:k])
                        if not m:
                            return None
                        op = OPS.get(m.group().strip())
                        if op is None:
                            return None
                        results = {sig.result for sig in op.sigs}
                        return results.pop() if len(results) == 1 else None
            return None
        m = re.search(r"(" + NAME + r")\s*$", s)
        if not m:
            return None
        name = m.group(1)
        before = s[: m.start(1)].rstrip()
        if before.endswith(".") and not before.endswith(".."):
            obj = self.chain_type(before[:-1], prog)
            if obj is None:
                return None
            fields = fields_of(obj)
            if not fields or name not in fields:
                return None
            return fields[name][0]
        return self.name_type(prog, name)

    # -------------------------------------------------------- hover

    def hover(self, line: int, col: int) -> Hover | None:
        ix = self.index
        i = ix.token_at(line, col)
        if i is None:
            return None
        tok = ix.toks[i]
        prog = ix.program_at(tok.line, tok.col)
        if tok.kind == "keyword":
            if tok.text == "float" and ix.is_called(i):
                return Hover(builtin_markdown("float"), tok)
            doc = KEYWORD_DOCS.get(tok.text)
            return Hover(f"(keyword) **{tok.text}** — {doc}", tok) if doc else None
        if tok.kind == "number":
            what = "int" if re.fullmatch(r"\d+", tok.text) else "float"
            return Hover(f"(literal) `{tok.text}`: {what}", tok)
        if tok.kind != "name":
            return None
        if ix.is_field(i):
            line_text = ix.lines[tok.line]
            dot = line_text.rfind(".", 0, tok.col)
            obj_t = self.chain_type(line_text[:dot], prog) if dot >= 0 else None
            rec = _field_record(obj_t, tok.text)
            if rec is None:
                return None
            record, ft, doc = rec
            return Hover(f"(field of {record}) **{tok.text}**: `{ft}` — {doc}", tok)
        if tok.text in OPS and ix.is_called(i):
            return Hover(builtin_markdown(tok.text), tok)
        r = ix.resolve(i)
        if r is not None:
            p, d = r
            t = self.binding_type(p, d.name)
            typ = f": `{t}`" if t is not None and t != T.ERROR else ""
            what = {"param": "a gene the GA sets", "draw": "drawn once per episode, at spawn", "let": "computed every step"}[d.how]
            return Hover(f"({d.how}) **{d.name}**{typ} — {what}\n```hdsl\n{d.text}\n```", tok)
        kind = prog.kind if prog else "heuristic"
        if tok.text in OBSERVATIONS[kind]:
            t, _attr, doc = OBSERVATIONS[kind][tok.text]
            return Hover(f"(observation) **{tok.text}**: `{t}` — {doc}", tok)
        if tok.text in CONSTANTS:
            t, v, doc = CONSTANTS[tok.text]
            return Hover(f"(constant) **{tok.text}**: `{t}` = {v!r} — {doc}", tok)
        if tok.text == "it":
            return Hover("(element) **it**: `agent` — the member of the set, inside a per-element argument of a set builtin", tok)
        if tok.text in OPS:
            return Hover(builtin_markdown(tok.text), tok)
        return None

    # -------------------------------------------------------- completion

    def complete(self, line: int, col: int) -> list[dict]:
        """Completion items as dicts: label, kind, detail, doc (markdown)."""
        ix = self.index
        if ix.too_large or line >= len(ix.lines):
            return []
        line_text = ix.lines[line]
        prefix = line_text[: min(col, len(line_text))]
        if "#" in prefix:  # hdsl has no strings: a '#' before the cursor starts a comment
            return []
        prefix = prefix[-MAX_CONTEXT:]  # the regular expressions below then take bounded time on any line
        m = re.search(r"(?<!\.)\.\s*(" + NAME + r")?$|(?<!\.)\.$", prefix)
        prog = ix.program_at(line, col)
        if m and not prefix[: m.start()].endswith("."):
            obj_t = self.chain_type(prefix[: m.start()], prog)
            return self._field_items(obj_t)
        word = re.search(NAME + r"$", prefix)
        before = prefix[: word.start()] if word else prefix
        if re.search(r"\b(param|draw|let)\s+$", before):
            return []  # naming a new binding
        if re.search(r"\bparam\s+" + NAME + r"\s*:\s*$", before):
            return [_item(w, "keyword", "param type", KEYWORD_DOCS[w]) for w in ("float", "int")]
        if re.search(r"\b(heuristic|attacker)\s+$", before):
            return []
        if prog is None or (ix.toks and self._before_program(prog, line, col)):
            return [_item(w, "keyword", "program", KEYWORD_DOCS[w]) for w in PROGRAM_KINDS]
        items = []
        for w in sorted(_KEYWORDS - set(PROGRAM_KINDS) - set(OPS)):
            items.append(_item(w, "keyword", "keyword", KEYWORD_DOCS.get(w, "")))
        for name, op in OPS.items():  # `float` is a keyword and a builtin: one item, the builtin's, says both
            doc = builtin_markdown(name) + (f"\n\n(keyword) {KEYWORD_DOCS[name]}" if name in _KEYWORDS else "")
            items.append(_item(name, "function", op.signature_text().split(" | ")[0], doc))
        for name, (t, _attr, doc) in OBSERVATIONS[prog.kind].items():
            items.append(_item(name, "variable", f"observation: {t}", doc))
        for name, (t, _v, doc) in CONSTANTS.items():
            items.append(_item(name, "constant", f"constant: {t}", doc))
        if ix.in_each_argument(line, col):
            items.append(_item("it", "variable", "element: agent", "the member of the set, inside a per-element argument"))
        here = (line, col)
        for d in prog.decls:
            if (d.keyword.line, d.keyword.col) >= here or here <= (d.last.line, d.last.end):
                continue  # declared below, or the declaration being written
            t = self.binding_type(prog, d.name)
            items.append(_item(d.name, "variable" if d.how != "param" else "property",
                               f"{d.how}: {t}" if t else d.how, f"```hdsl\n{d.text}\n```"))
        return items

    def _before_program(self, prog: Program, line: int, col: int) -> bool:
        """Is the cursor at or before the opening brace of `prog` or after its end?"""
        ix = self.index
        for i in range(prog.first, prog.last + 1):
            t = ix.toks[i]
            if t.text == "{":
                return (line, col) <= (t.line, t.col)
        return True

    def _field_items(self, t: T | None) -> list[dict]:
        if t is None:  # not known: offer every field, saying whose it is
            seen = {}
            for name, (ft, doc) in SELF_FIELDS.items():
                seen[name] = _item(name, "field", f"{ft} (field of agent/self)", doc)
            for name, (ft, doc) in VEC2_FIELDS.items():
                seen[name] = _item(name, "field", f"{ft} (field of vec2)", doc)
            return list(seen.values())
        fields = fields_of(t)
        if not fields:
            return []
        return [_item(name, "field", f"{ft} (field of {t})", doc) for name, (ft, doc) in fields.items()]

    # -------------------------------------------------------- navigation

    def definition(self, line: int, col: int) -> Tok | None:
        ix = self.index
        i = ix.token_at(line, col)
        if i is None:
            return None
        r = ix.resolve(i)
        return r[1].tok if r else None

    def references(self, line: int, col: int, include_declaration: bool = True) -> list[Tok]:
        ix = self.index
        i = ix.token_at(line, col)
        if i is None:
            return []
        r = ix.resolve(i)
        if r is None:
            return []
        return ix.references(r[0], r[1], include_declaration)

    def symbols(self) -> list[dict]:
        """The outline: each program with its params, draws, lets and output."""
        ix = self.index
        out = []
        for p in ix.programs:
            sel = p.name_tok or ix.toks[p.first]
            children = []
            for d in p.decls:
                t = self.binding_type(p, d.name)
                end_tok = d.last
                children.append({
                    "name": d.name, "kind": d.how, "detail": f"{d.how}: {t}" if t else d.how,
                    "range": ((d.keyword.line, d.keyword.col), (end_tok.line, end_tok.end)),
                    "selection": ((d.tok.line, d.tok.col), (d.tok.line, d.tok.end)),
                })
            if p.output is not None:
                o = p.output
                last = ix.toks[p.last - 1] if ix.toks[p.last].text == "}" and p.last - 1 > p.first else ix.toks[p.last]
                if (last.line, last.col) < (o.line, o.col):
                    last = o
                children.append({"name": o.text, "kind": "output", "detail": "output", "range": ((o.line, o.col), (last.line, last.end)),
                                 "selection": ((o.line, o.col), (o.line, o.end))})
            out.append({
                "name": p.name or "<unnamed>", "kind": p.kind, "detail": p.kind, "range": ix.program_range(p),
                "selection": ((sel.line, sel.col), (sel.line, sel.end)), "children": children,
            })
        return out


def _item(label: str, kind: str, detail: str, doc: str) -> dict:
    return {"label": label, "kind": kind, "detail": detail, "doc": doc}


# ---------------------------------------------------------------- formatting


def format_text(text: str, path: str) -> str | None:
    """The canonical form of the text, as `hdslc fmt` prints it; None when it does not parse."""
    from hdsl.dsl.formatter import format_module
    from hdsl.dsl.parser import parse

    module, diags = parse(text, path)
    if module is None or diags:
        return None
    return format_module(module)
