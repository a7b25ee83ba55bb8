"""A reader for the subset of Lark's grammar language that dsl/grammar.lark uses,
and a readable EBNF rendering of it.

Both the prompt builder (the syntax section an LLM reads) and the GBNF exporter
start from here, so neither can drift from the grammar the parser uses. The
reader handles what this grammar needs: rules and terminals (``?`` inlining
marks, ``-> alias`` which is dropped), string literals, ``/regex/`` terminals,
alternatives, groups, ``[optional]``, the ``* + ?`` operators, and the
``%import`` / ``%ignore`` directives. Anything else is a ValueError naming the
line, so a change to the grammar that needs new support fails loudly.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Union

# ------------------------------------------------------------------ the model


@dataclass(frozen=True)
class Lit:
    text: str


@dataclass(frozen=True)
class Regex:
    pattern: str
    flags: str = ""


@dataclass(frozen=True)
class Ref:
    name: str

    @property
    def terminal(self) -> bool:
        return self.name.isupper()


@dataclass(frozen=True)
class Seq:
    items: tuple["Node", ...]


@dataclass(frozen=True)
class Alt:
    options: tuple["Node", ...]


@dataclass(frozen=True)
class Repeat:
    item: "Node"
    op: str  # "*", "+" or "?"


Node = Union[Lit, Regex, Ref, Seq, Alt, Repeat]


@dataclass(frozen=True)
class Rule:
    name: str
    body: Alt  # always an Alt of Seqs (one option per `|` alternative)
    inline: bool = False  # `?rule`: Lark inlines it when it has one child
    line: int = 0

    @property
    def terminal(self) -> bool:
        return self.name.isupper()


@dataclass
class Grammar:
    rules: dict[str, Rule] = field(default_factory=dict)  # in file order, terminals included
    imports: dict[str, str] = field(default_factory=dict)  # NAME -> "common.NAME"
    ignored: list[str] = field(default_factory=list)  # %ignore'd terminal names
    start: str = "start"

    def nonterminals(self) -> list[Rule]:
        return [r for r in self.rules.values() if not r.terminal]

    def terminals(self) -> list[Rule]:
        return [r for r in self.rules.values() if r.terminal]


# ------------------------------------------------------------------ reading

_TOKEN = re.compile(
    r"""
    (?P<comment>//[^\n]*)
  | (?P<nl>\n)
  | (?P<ws>[ \t\r]+)
  | (?P<string>"(?:\\.|[^"\\\n])*"i?)
  | (?P<regex>/(?:\\.|[^/\\\n])+/[imslux]*)
  | (?P<arrow>->)
  | (?P<directive>%[a-z]+)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)
  | (?P<punct>[:|()\[\]*+?~.,])
    """,
    re.X,
)


def _tokens(text: str) -> list[tuple[str, str, int]]:
    out = []
    pos, line = 0, 1
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            raise ValueError(f"grammar line {line}: cannot read {text[pos:pos + 20]!r}")
        kind = m.lastgroup
        value = m.group(0)
        if kind == "nl":
            out.append(("nl", value, line))
            line += 1
        elif kind not in ("ws", "comment"):
            out.append((kind, value, line))
        pos = m.end()
    out.append(("nl", "\n", line))
    return out


def _unquote(s: str) -> str:
    if s.endswith("i"):
        raise ValueError(f"case-insensitive literal {s} is not supported")
    body = s[1:-1]
    return re.sub(r"\\(.)", lambda m: {"n": "\n", "t": "\t", "\\": "\\", '"': '"'}.get(m.group(1), "\\" + m.group(1)), body)


class _Reader:
    def __init__(self, toks: list[tuple[str, str, int]]):
        self.toks = toks
        self.i = 0

    def peek(self, k: int = 0):
        j = self.i + k
        return self.toks[j] if j < len(self.toks) else ("eof", "", -1)

    def take(self):
        t = self.peek()
        self.i += 1
        return t

    def skip_nl(self):
        while self.peek()[0] == "nl":
            self.i += 1

    def at_definition(self) -> bool:
        """A new definition begins: `name:` or `?name:` at the start of a line."""
        k = 1 if self.peek()[1] == "?" else 0
        return self.peek(k)[0] == "name" and self.peek(k + 1)[1] == ":"

    def grammar(self) -> Grammar:
        g = Grammar()
        self.skip_nl()
        while self.peek()[0] != "eof":
            kind, value, line = self.peek()
            if kind == "directive":
                self.directive(g)
            elif self.at_definition():
                rule = self.definition()
                if rule.name in g.rules:
                    raise ValueError(f"grammar line {rule.line}: '{rule.name}' is defined twice")
                g.rules[rule.name] = rule
            else:
                raise ValueError(f"grammar line {line}: expected a rule, a terminal or a directive, got {value!r}")
            self.skip_nl()
        return g

    def directive(self, g: Grammar) -> None:
        _, d, line = self.take()
        args = []
        while self.peek()[0] != "nl":
            args.append(self.take()[1])
        if d == "%import" and len(args) == 1 and "." in args[0]:
            g.imports[args[0].rsplit(".", 1)[1]] = args[0]
        elif d == "%ignore" and len(args) == 1:
            g.ignored.append(args[0])
        else:
            raise ValueError(f"grammar line {line}: unsupported directive {d} {' '.join(args)}")

    def definition(self) -> Rule:
        inline = False
        if self.peek()[1] == "?":
            self.take()
            inline = True
        _, name, line = self.take()
        self.take()  # ":"
        options = [self.sequence()]
        while True:
            # an alternative may continue on the next line, starting with `|`
            j = self.i
            while j < len(self.toks) and self.toks[j][0] == "nl":
                j += 1
            if j < len(self.toks) and self.toks[j][1] == "|":
                self.i = j + 1
                options.append(self.sequence())
            else:
                break
        return Rule(name, Alt(tuple(options)), inline, line)

    def sequence(self) -> Seq:
        items: list[Node] = []
        while True:
            kind, value, line = self.peek()
            if kind in ("nl", "eof") or value in ("|", ")", "]"):
                break
            if kind == "arrow":  # `-> alias`: a tree-shaping name, dropped
                self.take()
                if self.take()[0] != "name":
                    raise ValueError(f"grammar line {line}: expected an alias name after ->")
                continue
            items.append(self.postfix())
        return Seq(tuple(items))

    def postfix(self) -> Node:
        node = self.atom()
        while self.peek()[1] in ("*", "+", "?"):
            node = Repeat(node, self.take()[1])
        if self.peek()[1] in ("~", ".."):
            raise ValueError(f"grammar line {self.peek()[2]}: '{self.peek()[1]}' is not supported")
        return node

    def atom(self) -> Node:
        kind, value, line = self.take()
        if kind == "string":
            return Lit(_unquote(value))
        if kind == "regex":
            body, _, flags = value[1:].rpartition("/")
            return Regex(body, flags)
        if kind == "name":
            return Ref(value)
        if value in ("(", "["):
            close = ")" if value == "(" else "]"
            options = [self.alternatives_inner()]
            while self.peek()[1] == "|":
                self.take()
                options.append(self.alternatives_inner())
            if self.take()[1] != close:
                raise ValueError(f"grammar line {line}: missing '{close}'")
            inner: Node = options[0] if len(options) == 1 else Alt(tuple(options))
            return Repeat(inner, "?") if value == "[" else _group(inner)
        raise ValueError(f"grammar line {line}: unexpected {value!r}")

    def alternatives_inner(self) -> Seq:
        # inside brackets, newlines are insignificant
        items: list[Node] = []
        while True:
            while self.peek()[0] == "nl":
                self.take()
            if self.peek()[1] in ("|", ")", "]") or self.peek()[0] == "eof":
                return Seq(tuple(items))
            items.append(self.postfix())


def _group(node: Node) -> Node:
    """A parenthesised group: a one-item sequence is just that item."""
    if isinstance(node, Seq) and len(node.items) == 1:
        return node.items[0]
    return node


def read_lark(text: str) -> Grammar:
    """Read Lark grammar text into a Grammar; a ValueError names what is not supported."""
    return _Reader(_tokens(text)).grammar()


# ------------------------------------------------------------------ transformations


def _is_self_first(seq: Seq, name: str) -> bool:
    return bool(seq.items) and seq.items[0] == Ref(name)


def eliminate_left_recursion(rule: Rule) -> tuple[list[Seq], list[Seq]] | None:
    """For ``a: a x | a y | b | c`` return ([b, c], [x, y]) so ``a ::= (b | c) (x | y)*``.

    None when the rule is not directly left-recursive."""
    rec = [o for o in rule.body.options if _is_self_first(o, rule.name)]
    if not rec:
        return None
    base = [o for o in rule.body.options if not _is_self_first(o, rule.name)]
    if not base:
        raise ValueError(f"rule '{rule.name}' is left-recursive with no base alternative")
    return base, [Seq(o.items[1:]) for o in rec]


def check_no_indirect_left_recursion(g: Grammar) -> None:
    """Raise if some rule can start with itself through other rules (not handled)."""
    nullable = _nullable(g)

    def firsts(node: Node) -> set[str]:
        if isinstance(node, Ref):
            return {node.name}
        if isinstance(node, Alt):
            return set().union(*(firsts(o) for o in node.options))
        if isinstance(node, Repeat):
            return firsts(node.item)
        if isinstance(node, Seq):
            out: set[str] = set()
            for it in node.items:
                out |= firsts(it)
                if not _node_nullable(it, nullable):
                    break
            return out
        return set()

    edges = {}
    for r in g.nonterminals():
        opts = [o for o in r.body.options if not _is_self_first(o, r.name)]
        edges[r.name] = {n for o in opts for n in firsts(o) if n in g.rules and not g.rules[n].terminal}
        # the tail of a directly left-recursive rule does not start the rule itself
    for start in edges:
        seen, stack = set(), list(edges[start])
        while stack:
            n = stack.pop()
            if n == start:
                raise ValueError(f"rule '{start}' is indirectly left-recursive; the GBNF exporter cannot handle that")
            if n not in seen:
                seen.add(n)
                stack.extend(edges.get(n, ()))


def _node_nullable(node: Node, nullable: set[str]) -> bool:
    if isinstance(node, Lit):
        return node.text == ""
    if isinstance(node, Regex):
        return False
    if isinstance(node, Ref):
        return node.name in nullable
    if isinstance(node, Seq):
        return all(_node_nullable(i, nullable) for i in node.items)
    if isinstance(node, Alt):
        return any(_node_nullable(o, nullable) for o in node.options)
    if isinstance(node, Repeat):
        return node.op in ("*", "?") or _node_nullable(node.item, nullable)
    return False


def _nullable(g: Grammar) -> set[str]:
    out: set[str] = set()
    changed = True
    while changed:
        changed = False
        for r in g.rules.values():
            if r.name not in out and _node_nullable(r.body, out):
                out.add(r.name)
                changed = True
    return out


# ------------------------------------------------------------------ readable EBNF

# Words for the regex terminals, shown to a reader instead of the regex.
TERMINAL_WORDS = {
    "NAME": "a letter or _, then letters, digits or _ (not a keyword)",
    "NUMBER": "a decimal number: 3, 0.5, .5, 2.0, 1e-6 (no sign; write -x for a negative)",
    "COMMENT": "# to the end of the line",
    "WS": "spaces, tabs and newlines",
}


def render_node(node: Node, top: bool = True) -> str:
    if isinstance(node, Lit):
        return '"' + node.text.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(node, Regex):
        return f"/{node.pattern}/"
    if isinstance(node, Ref):
        return node.name
    if isinstance(node, Seq):
        return " ".join(render_node(i, False) for i in node.items) or '""'
    if isinstance(node, Alt):
        text = " | ".join(render_node(o, True) for o in node.options)
        return text if top else f"( {text} )"
    if isinstance(node, Repeat):
        inner = node.item
        if node.op == "?":
            return f"[ {render_node(inner, True)} ]"
        text = render_node(inner, False)
        if isinstance(inner, Seq) and len(inner.items) > 1:
            text = f"( {text} )"
        return text + node.op
    raise TypeError(node)


def to_ebnf(g: Grammar) -> str:
    """A readable EBNF of the grammar: left recursion written as repetition,
    aliases and inlining marks dropped, regex terminals described in words."""
    lines = []
    width = max(len(r.name) for r in g.nonterminals())
    for r in g.nonterminals():
        if r.name == "stmt":  # a parser-internal entry point for error recovery
            continue
        lr = eliminate_left_recursion(r)
        if lr is not None:
            base, tails = lr
            head = render_node(Alt(tuple(base)), len(base) == 1)
            tail = render_node(Alt(tuple(tails)), len(tails) == 1)
            if len(tails) > 1:
                tail = f"( {' | '.join(render_node(t) for t in tails)} )"
            else:
                tail = f"( {tail} )" if len(tails[0].items) > 1 else tail
            body = f"{head} {tail}*"
            lines.append(f"{r.name:<{width}} := {body}")
            continue
        opts = [render_node(o) for o in r.body.options]
        lines.append(f"{r.name:<{width}} := {opts[0]}")
        for o in opts[1:]:
            lines.append(f"{'':<{width}}  | {o}")
    for t in g.terminals():
        if t.name in TERMINAL_WORDS:
            lines.append(f"{t.name:<{width}} := {TERMINAL_WORDS[t.name]}")
        else:
            lines.append(f"{t.name:<{width}} := {render_node(t.body)}")
    return "\n".join(lines)
