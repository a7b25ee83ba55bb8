"""Export the hdsl grammar as llama.cpp GBNF, for grammar-constrained decoding.

``to_gbnf(lark_text)`` converts dsl/grammar.lark (the text ``grammar_text()``
returns) into GBNF that llama.cpp's ``--grammar-file`` (or the ``grammar``
field of its server) accepts. What the conversion does:

- rules: ``a_b`` becomes ``a-b`` (GBNF names are letters, digits and dashes);
  ``?`` inlining marks and ``-> alias`` names are tree-shaping only and dropped;
  the names GBNF readers keep for themselves are renamed: ``root`` (llama.cpp's
  start rule, which the export defines) and ``start`` (llguidance's reader
  renames ``root`` to ``start``) become ``lark-root`` and ``lark-start``;
- the start rule must match something: Lark's ``start: program*`` is exported
  as ``program+``, so a constrained model cannot stop before writing a program
  (the parser reads an empty file and then reports "file defines no
  heuristic"); a start rule that can be empty in another way is refused;
- direct left recursion (``sum: sum "+" term | term``), which a GBNF engine
  cannot run, is rewritten as repetition (``sum ::= term ( "+" term )*``);
  indirect left recursion is refused with a ValueError;
- string-literal terminals become GBNF strings; the three regex terminals
  (NAME, NUMBER, COMMENT) are written by hand, and the converter refuses a
  grammar whose regexes differ from the ones it knows, so it cannot silently
  export something stale;
- whitespace: GBNF has no ``%ignore``, so a separator is inserted between
  every two adjacent tokens: ``ws`` (optional whitespace and comments), or
  ``ws1`` (at least one) where both neighbours could be word characters, so
  ``let x`` cannot be written ``letx`` and ``a then`` cannot be ``athen``;
  after the last program, ``ws-end`` (``ws``, then perhaps a comment with no
  newline), a single rule so that an engine with a lexer reads it as one token.

The result accepts every program the parser accepts in canonical form (the
formatter's output), and is deliberately a little stricter elsewhere (e.g.
``seek(p)`` must be written ``seek (p)``). Its known looseness: NAME does not
exclude the keywords (so ``let if = 1`` passes GBNF and fails the parser), and
a comment must end with a newline except at the end of the file.
"""

from __future__ import annotations

import re

from hdsl.llm.ebnf import Alt, Grammar, Lit, Node, Ref, Regex, Repeat, Rule, Seq, check_no_indirect_left_recursion, eliminate_left_recursion, read_lark

# The regex terminals this converter knows, and their GBNF.
_NAME_RE = re.compile(r"\(\?!\((?P<kw>[a-z|]+)\)\\b\)\[A-Za-z_\]\[A-Za-z0-9_\]\*")
_KNOWN_REGEX = {
    "NUMBER": (r"(\d+\.(?!\.)\d*|\.\d+|\d+)([eE][+-]?\d+)?",
               '( [0-9]+ ( "." [0-9]* )? | "." [0-9]+ ) ( [eE] [+-]? [0-9]+ )?',
               "lark's (?!\\.) keeps `0..4` from lexing as `0.` `.4`; GBNF explores every split, so only the one that fits survives"),
    "COMMENT": (r"#[^\n]*", '"#" [^\\n]* "\\n"',
                "a comment ends with its newline (ws-end also allows an unterminated one at the very end)"),
}
_WORD = re.compile(r"[A-Za-z0-9_]")
_IMPORTED_WS = {"WS", "WS_INLINE", "NEWLINE"}


# Rule names GBNF readers keep for themselves: llama.cpp starts at `root`; llguidance's
# reader renames `root` to `start` and so refuses a grammar that has its own `start`.
_RESERVED = ("root", "start")


def gbnf_name(name: str) -> str:
    """The GBNF name of a Lark rule or terminal."""
    out = name.replace("_", "-")
    return f"lark-{out}" if out in _RESERVED else out


_gname = gbnf_name


def _gstr(text: str) -> str:
    out = text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\t", "\\t")
    return f'"{out}"'


class _WordFacts:
    """Which rules can start / end with a word character, and which can be empty."""

    def __init__(self, g: Grammar):
        self.g = g
        self.nullable: set[str] = set()
        self.starts: set[str] = set()
        self.ends: set[str] = set()
        changed = True
        while changed:
            changed = False
            for r in g.rules.values():
                for facts, value in ((self.nullable, self.null(r.body)), (self.starts, self.start(r.body)), (self.ends, self.end(r.body))):
                    if value and r.name not in facts:
                        facts.add(r.name)
                        changed = True

    def null(self, n: Node) -> bool:
        if isinstance(n, Lit):
            return n.text == ""
        if isinstance(n, Regex):
            return False
        if isinstance(n, Ref):
            return n.name in self.nullable
        if isinstance(n, Seq):
            return all(self.null(i) for i in n.items)
        if isinstance(n, Alt):
            return any(self.null(o) for o in n.options)
        return n.op in ("*", "?") or self.null(n.item)

    def _edge(self, n: Node, first: bool) -> bool:
        facts = self.starts if first else self.ends
        if isinstance(n, Lit):
            return bool(n.text) and bool(_WORD.match(n.text[0] if first else n.text[-1]))
        if isinstance(n, Regex):
            return True  # conservatively: a regex terminal may be a word
        if isinstance(n, Ref):
            if n.name in ("NAME", "NUMBER"):
                return True
            return n.name in facts
        if isinstance(n, Seq):
            items = n.items if first else tuple(reversed(n.items))
            for i in items:
                if self._edge(i, first):
                    return True
                if not self.null(i):
                    return False
            return False
        if isinstance(n, Alt):
            return any(self._edge(o, first) for o in n.options)
        return self._edge(n.item, first)

    def start(self, n: Node) -> bool:
        return self._edge(n, True)

    def end(self, n: Node) -> bool:
        return self._edge(n, False)


class _Emitter:
    def __init__(self, g: Grammar):
        self.g = g
        self.facts = _WordFacts(g)

    def sep(self, prev_ends_word: bool, nxt: Node) -> str:
        return "ws1" if prev_ends_word and self.facts.start(nxt) else "ws"

    def seq(self, items: tuple[Node, ...], prev: bool | None = None) -> str:
        """Items with exactly one separator between every two adjacent tokens.

        prev: None at the start of a rule or group (the caller separates what
        precedes from it); otherwise whether what precedes may end with a word
        character."""
        parts: list[str] = []
        skip_sep = False
        for idx, item in enumerate(items):
            if isinstance(item, Repeat):
                ends = self.facts.end(item.item)
                if prev is None and item.op != "+" and idx + 1 < len(items):
                    # a leading optional item: the separator to the next item goes inside it
                    parts.append(self.repeat(item, None, trailing=self.sep(ends, items[idx + 1])))
                    skip_sep = True
                    prev = None
                    continue
                if prev is not None and not skip_sep and item.op != "+" and idx + 1 < len(items):
                    absent, present = self.sep(prev, items[idx + 1]), self.sep(ends, items[idx + 1])
                    if absent != present:
                        # `"{" decl* output`: ws1 before output after a decl, but only ws right after "{"
                        parts.append(self.repeat(item, prev, trailing=present, absent=absent))
                        skip_sep = True
                        prev = None
                        continue
                parts.append(self.repeat(item, None if skip_sep else prev))
                skip_sep = False
                if item.op == "+" or prev is None:
                    prev = ends if item.op == "+" else None
                else:
                    prev = prev or ends
                continue
            if prev is not None and not skip_sep:
                parts.append(self.sep(prev, item))
            skip_sep = False
            parts.append(self.atom(item))
            prev = self.facts.end(item)
        return " ".join(parts) if parts else '""'

    def repeat(self, r: Repeat, prev: bool | None, trailing: str = "", absent: str = "") -> str:
        """absent: with trailing, the separator to write instead when the item is left out."""
        inner_items = r.item.items if isinstance(r.item, Seq) else (r.item,)
        first_sep = "" if prev is None else self.sep(prev, r.item) + " "
        trail = f" {trailing}" if trailing else ""
        body = self.seq(inner_items)
        if r.op == "?":
            return f"( {first_sep}{body}{trail} | {absent} )" if absent else f"( {first_sep}{body}{trail} )?"
        again = self.sep(self.facts.end(r.item), r.item)
        if r.op == "*" and not trail and first_sep.strip() == again:
            return f"( {again} {body} )*"  # the same separator before every repetition
        once = f"{first_sep}{body} ( {again} {body} )*"
        if r.op == "*":
            return f"( {once}{trail} | {absent} )" if absent else f"( {once}{trail} )?"
        return once + trail

    def atom(self, n: Node) -> str:
        if isinstance(n, Lit):
            return _gstr(n.text)
        if isinstance(n, Ref):
            if n.name in self.g.imports and n.name not in self.g.rules:
                raise ValueError(f"imported terminal {n.name} is used in a rule; only %ignore'd imports are supported")
            return _gname(n.name)
        if isinstance(n, Alt):
            return "( " + " | ".join(self.seq(o.items if isinstance(o, Seq) else (o,)) for o in n.options) + " )"
        if isinstance(n, Seq):
            return "( " + self.seq(n.items) + " )"
        if isinstance(n, Repeat):
            return self.repeat(n, None)
        raise ValueError(f"a regex inside a rule is not supported: /{n.pattern}/")

    def rule(self, r: Rule) -> str:
        lr = eliminate_left_recursion(r)
        if lr is not None:
            base, tails = lr
            head = " | ".join(self.seq(b.items) for b in base)
            if len(base) > 1:
                head = f"( {head} )"
            # each tail follows the rule itself, whatever it ended with
            ends = self.facts.end(Ref(r.name))
            tail_alts = " | ".join(self.seq(t.items, ends) for t in tails)
            return f"{_gname(r.name)} ::= {head} ( {tail_alts} )*"
        # one line per rule: llama.cpp ends a rule at a newline outside parentheses
        return f"{_gname(r.name)} ::= " + " | ".join(self.seq(o.items) for o in r.body.options)

    def terminal(self, r: Rule) -> str:
        opts = r.body.options
        if len(opts) == 1 and len(opts[0].items) == 1 and isinstance(opts[0].items[0], Regex):
            pattern = opts[0].items[0].pattern
            if r.name == "NAME":
                m = _NAME_RE.fullmatch(pattern)
                if m is None:
                    raise ValueError(f"terminal NAME has an unexpected regex /{pattern}/; update hdsl.llm.gbnf")
                kws = m.group("kw").replace("|", " ")
                return (f"# approximation: lark's NAME excludes the keywords ({kws});\n"
                        f"# GBNF has no negative lookahead, so this NAME does not (the parser still rejects them).\n"
                        "NAME ::= [A-Za-z_] [A-Za-z0-9_]*")
            if r.name in _KNOWN_REGEX:
                want, gbnf, note = _KNOWN_REGEX[r.name]
                if pattern != want:
                    raise ValueError(f"terminal {r.name} has an unexpected regex /{pattern}/; update hdsl.llm.gbnf")
                return f"# {note}\n{_gname(r.name)} ::= {gbnf}"
            raise ValueError(f"terminal {r.name} is a regex /{pattern}/ with no hand-written GBNF equivalent")
        for o in opts:
            if not all(isinstance(i, Lit) for i in o.items):
                raise ValueError(f"terminal {r.name}: only string literals and alternatives are supported")
        return f"{_gname(r.name)} ::= " + " | ".join(" ".join(_gstr(i.text) for i in o.items) for o in opts)


def _nonempty(r: Rule) -> Rule:
    """The start rule with a top-level ``x*`` made ``x+``: at least one program."""
    opts = r.body.options
    if len(opts) == 1 and len(opts[0].items) == 1:
        item = opts[0].items[0]
        if isinstance(item, Repeat) and item.op == "*":
            return Rule(r.name, Alt((Seq((Repeat(item.item, "+"),)),)), r.inline, r.line)
    return r


def to_gbnf(lark_text: str) -> str:
    """Convert the hdsl Lark grammar to llama.cpp GBNF (see the module docstring)."""
    g = read_lark(lark_text)
    check_no_indirect_left_recursion(g)
    for name in g.ignored:
        if name not in g.rules and name not in _IMPORTED_WS:
            raise ValueError(f"%ignore {name}: unknown terminal")
    start = g.start
    if start not in g.rules:
        raise ValueError(f"the grammar has no '{start}' rule")
    names = {n: "the export's own rule" for n in ("root", "ws", "ws1", "ws-end")}
    for name in g.rules:
        other = names.setdefault(_gname(name), name)
        if other != name:
            raise ValueError(f"rules {other} and {name} would both be GBNF rule {_gname(name)}")
    g.rules[start] = _nonempty(g.rules[start])
    em = _Emitter(g)
    if start in em.facts.nullable:
        raise ValueError(f"the start rule '{start}' can match the empty string; the export must require a program")
    comment_ignored = [n for n in g.ignored if n in g.rules]
    ws_alts = ["[ \\t\\r\\n]"] + [_gname(n) for n in comment_ignored]
    lines = [
        "# hdsl grammar in llama.cpp GBNF, generated by `hdslc grammar --format gbnf`",
        "# from dsl/grammar.lark by hdsl.llm.gbnf.to_gbnf. Do not edit: regenerate.",
        "# Whitespace and comments (lark's %ignore) are the explicit rules ws / ws1 between tokens.",
        "",
        f"root ::= ws {_gname(start)} ws-end",
        "",
    ]
    for r in g.nonterminals():
        lines.append(em.rule(r))
    lines.append("")
    for r in g.terminals():
        lines.append(em.terminal(r))
    lines += [
        "",
        "# optional / required separation between tokens: whitespace or comments",
        f"ws ::= ( {' | '.join(ws_alts)} )*",
        f"ws1 ::= ( {' | '.join(ws_alts)} )+",
        "# after the last program: a comment may also end the file without its newline. One rule, not",
        "# `ws ( \"#\" [^\\n]* )?`, so that an engine that lexes (llguidance) reads it as one token",
        "ws-end ::= ws ( \"#\" [^\\n]* )?",
    ]
    return "\n".join(lines) + "\n"
