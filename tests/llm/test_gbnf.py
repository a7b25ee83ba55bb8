"""GBNF export: structure, and a tiny GBNF matcher that runs the exported grammar.

The matcher below is a memoised recursive-descent interpreter of the GBNF
subset to_gbnf emits (rules, strings, character classes, groups, | * + ?). It
computes the set of end positions of each rule at each position, so it
explores every alternative the way a GBNF engine does, and it refuses left
recursion (which llama.cpp cannot run either).
"""

from __future__ import annotations

import importlib.util
import re
import sys
from functools import lru_cache
from pathlib import Path

import pytest
from hypothesis import given, settings

from hdsl.cli import main
from hdsl.dsl.formatter import format_module
from hdsl.dsl.parser import grammar_text, parse
from hdsl.heuristics import attacker_paths, library_paths
from hdsl.llm.ebnf import read_lark
from hdsl.llm.gbnf import gbnf_name, to_gbnf

# ------------------------------------------------------------------ the matcher

_TOK = re.compile(r'(?P<nl>\n)|[ \t\r]+|#[^\n]*|(?P<def>::=)|(?P<str>"(?:\\.|[^"\\])*")|(?P<cls>\[(?:\\.|[^\]\\])*\])|(?P<name>[A-Za-z][A-Za-z0-9-]*)|(?P<op>[()|*+?])')
_ESC = {"n": "\n", "t": "\t", "r": "\r", "\\": "\\", '"': '"', "]": "]", "[": "[", "^": "^", "-": "-"}


def _unescape(s: str) -> str:
    return re.sub(r"\\(.)", lambda m: _ESC[m.group(1)], s)


def _tokens(text):
    pos, out = 0, []
    while pos < len(text):
        m = _TOK.match(text, pos)
        assert m, f"GBNF: cannot read {text[pos:pos + 30]!r}"
        if m.lastgroup:
            out.append((m.lastgroup, m.group(m.lastgroup)))
        pos = m.end()
    return out


def _class(body: str):
    neg = body.startswith("^")
    body = body[1:] if neg else body
    chars = []
    i = 0
    while i < len(body):
        c = body[i]
        if c == "\\":
            c = _ESC[body[i + 1]]
            i += 1
        chars.append(c)
        i += 1
    ranges, i = [], 0
    while i < len(chars):
        if i + 2 < len(chars) and chars[i + 1] == "-":
            ranges.append((chars[i], chars[i + 2]))
            i += 3
        else:
            ranges.append((chars[i], chars[i]))
            i += 1
    return neg, tuple(ranges)


def parse_gbnf(text: str) -> dict:
    """Parse GBNF with llama.cpp's layout rules: a newline ends a rule, except
    right after `::=` or `|` and inside parentheses."""
    toks = _tokens(text)
    rules, i = {}, 0

    def skip_nl():
        nonlocal i
        while i < len(toks) and toks[i][0] == "nl":
            i += 1

    def alt(nested: bool):
        nonlocal i
        opts = [seq(nested)]
        while i < len(toks) and toks[i] == ("op", "|"):
            i += 1
            skip_nl()
            opts.append(seq(nested))
        return ("alt", tuple(opts))

    def seq(nested: bool):
        nonlocal i
        items = []
        while i < len(toks):
            if nested:
                skip_nl()
            kind, v = toks[i]
            if kind == "nl":
                break  # the end of the rule
            if kind == "op" and v in "|)":
                break
            assert kind != "def", f"GBNF: '::=' inside a rule (a rule not ended by a newline?) at token {i}"
            items.append(postfix(nested))
        return ("seq", tuple(items))

    def postfix(nested: bool):
        nonlocal i
        node = atom()
        while i < len(toks) and toks[i][0] == "op" and toks[i][1] in "*+?":
            node = ("rep", node, toks[i][1])
            i += 1
        return node

    def atom():
        nonlocal i
        kind, v = toks[i]
        i += 1
        if kind == "str":
            return ("str", _unescape(v[1:-1]))
        if kind == "cls":
            return ("cls",) + _class(v[1:-1])
        if kind == "name":
            return ("ref", v)
        assert v == "(", f"GBNF: unexpected {v!r}"
        node = alt(True)
        skip_nl()
        assert toks[i] == ("op", ")"), "GBNF: missing )"
        i += 1
        return node

    skip_nl()
    while i < len(toks):
        kind, name = toks[i]
        assert kind == "name" and toks[i + 1][0] == "def", f"GBNF: expected a rule at token {i}: {toks[i]}"
        i += 2
        skip_nl()
        assert name not in rules, f"GBNF: rule {name} defined twice"
        rules[name] = alt(False)
        assert i >= len(toks) or toks[i][0] == "nl", f"GBNF: expected a newline after rule {name}, got {toks[i]}"
        skip_nl()
    return rules


class Matcher:
    def __init__(self, rules: dict):
        self.rules = rules

    def accepts(self, text: str, start: str = "root") -> bool:
        self.text = text
        self.memo: dict = {}
        self.active: set = set()
        return len(text) in self.ends(("ref", start), 0)

    def ends(self, node, pos) -> frozenset:
        kind = node[0]
        text = self.text
        if kind == "str":
            return frozenset([pos + len(node[1])]) if text.startswith(node[1], pos) else frozenset()
        if kind == "cls":
            if pos >= len(text):
                return frozenset()
            c = text[pos]
            inside = any(lo <= c <= hi for lo, hi in node[2])
            return frozenset([pos + 1]) if inside != node[1] else frozenset()
        if kind == "ref":
            key = (node[1], pos)
            if key in self.memo:
                return self.memo[key]
            assert key not in self.active, f"left recursion through rule {node[1]}"
            self.active.add(key)
            got = self.ends(self.rules[node[1]], pos)
            self.active.discard(key)
            self.memo[key] = got
            return got
        if kind == "alt":
            out = set()
            for o in node[1]:
                out |= self.ends(o, pos)
            return frozenset(out)
        if kind == "seq":
            cur = {pos}
            for item in node[1]:
                nxt = set()
                for p in cur:
                    nxt |= self.ends(item, p)
                cur = nxt
                if not cur:
                    break
            return frozenset(cur)
        if kind == "rep":
            item, op = node[1], node[2]
            if op == "?":
                return frozenset({pos} | self.ends(item, pos))
            first = set(self.ends(item, pos))
            seen = set(first) | ({pos} if op == "*" else set())
            frontier = [p for p in first if p != pos]
            while frontier:
                p = frontier.pop()
                for q in self.ends(item, p):
                    if q not in seen:
                        seen.add(q)
                        frontier.append(q)
            return frozenset(seen)
        raise AssertionError(node)


@lru_cache(maxsize=1)
def gbnf_text() -> str:
    return to_gbnf(grammar_text())


@lru_cache(maxsize=1)
def matcher() -> Matcher:
    return Matcher(parse_gbnf(gbnf_text()))


# ------------------------------------------------------------------ structure


def test_every_grammar_rule_and_terminal_has_a_gbnf_rule():
    g = read_lark(grammar_text())
    rules = parse_gbnf(gbnf_text())
    for name in g.rules:
        assert gbnf_name(name) in rules, name
    assert {"root", "ws", "ws1", "ws-end"} <= set(rules)
    assert "start" not in rules  # llguidance's GBNF reader keeps `start` for itself (it renames root to it)
    for name, node in rules.items():  # every reference resolves
        for ref in re.findall(r"\('ref', '([^']+)'\)", repr(node)):
            assert ref in rules, f"{name} refers to undefined {ref}"


def test_the_matcher_enforces_llama_cpp_layout():
    with pytest.raises(AssertionError):
        parse_gbnf('root ::= "a"\n     | "b"\n')  # a continuation line outside parentheses
    assert Matcher(parse_gbnf('root ::= (\n  "a"\n  | "b"\n)\n')).accepts("b")


def test_quotes_and_parentheses_balance():
    for line in gbnf_text().splitlines():
        if line.lstrip().startswith("#") or not line.strip():
            continue
        code = re.sub(r'"(?:\\.|[^"\\])*"', '""', line)  # strings out
        code = re.sub(r"\[(?:\\.|[^\]\\])*\]", "[]", code)  # classes out
        assert '"' not in code.replace('""', ""), line
        depth = 0
        for ch in code.split("#")[0]:
            depth += {"(": 1, ")": -1}.get(ch, 0)
            assert depth >= 0, line
        assert depth == 0, line


def test_no_rule_is_left_recursive_and_aliases_are_gone():
    text = gbnf_text()
    code = "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))
    assert "->" not in code and "?" + "expr" not in code and "%ignore" not in code and "_" not in code.replace("[A-Za-z_]", "").replace("[A-Za-z0-9_]", "")
    for name, node in parse_gbnf(text).items():
        first = node[1][0][1][0] if node[1][0][1] else None
        assert first != ("ref", name), f"{name} is left-recursive"


def test_the_keyword_approximation_is_documented():
    text = gbnf_text()
    assert "approximation" in text and "keywords" in text


# ------------------------------------------------------------------ the matcher runs it


def _sources():
    return [(p.name, p.read_text(encoding="utf-8")) for p in list(library_paths()) + list(attacker_paths())]


@pytest.mark.parametrize("name,text", _sources(), ids=[n for n, _ in _sources()])
def test_gbnf_accepts_every_shipped_program(name, text):
    assert matcher().accepts(text), name


@pytest.mark.parametrize("name,text", _sources()[:4], ids=[n for n, _ in _sources()[:4]])
def test_gbnf_accepts_the_canonical_form_too(name, text):
    module, diags = parse(text, name)
    assert not diags
    assert matcher().accepts(format_module(module))


GOOD = [
    "heuristic a { seek target }",
    "heuristic a {\n  let x = if t > 1.0 then 2 else -3 # c\n  move vec(x, x)\n}\n",
    "heuristic a { param k: float in -1.5..2e-3 = 0.0 steer 0.5, -1 }",
    "heuristic a { seek target } # unterminated comment at the end",
    "heuristic a { seek target }\n#",
    "heuristic a {seek target}",  # no decl: no space needed after `{`
    "attacker b{move vec(0, 0)}",
]
BAD = [
    "",  # the parser reads it (and reports "file defines no heuristic"); a constrained model must write a program
    "  # only a comment\n",
    "heuristic a { let x = 1 }",  # no output
    "heuristic a { seek target",  # unclosed
    "heuristic a { seek np.linalg.norm(target) }",  # a call on a field
    "def a(): return 1",  # Python
    "heuristic a { let x = [1, 2] seek target }",  # a list
    "heuristic a { seek target // comment\n}",  # a JS comment
    "heuristic a { let x = a ? b : c seek target }",  # a ternary
    "heuristic a { let x = b then c seek target }",
    "heuristic a { seek if x then y }",  # if without else
    "heuristic a { param k: float in 0..1 seek target }",  # param without default
]


@pytest.mark.parametrize("text", GOOD)
def test_gbnf_accepts(text):
    assert matcher().accepts(text), text
    _, diags = parse(text, "x")
    assert not [d for d in diags if d.code == "syntax"], text  # the parser agrees


@pytest.mark.parametrize("text", BAD)
def test_gbnf_rejects(text):
    assert not matcher().accepts(text), text
    _, diags = parse(text, "x")
    assert diags, text  # the parser agrees


# Keywords glued to a name. The GBNF refuses them; the parser's contextual lexer
# (keywords are string terminals matched where a keyword is expected) reads
# `letx` as `let x`, so it accepts them. The GBNF is deliberately the stricter.
GLUED = ["heuristic a { letx = 1 seek target }", "heuristicx { seek target }", "heuristic a { seektarget }"]


@pytest.mark.parametrize("text", GLUED)
def test_gbnf_refuses_glued_keywords(text):
    assert not matcher().accepts(text), text
    assert matcher().accepts(re.sub(r"(let|heuristic|seek)(x|target)", r"\1 \2", text))


def _roundtrip_strategies():
    """The DSL tests' generator of well-typed programs, when it is there."""
    path = Path(__file__).resolve().parents[1] / "dsl" / "test_roundtrip.py"
    try:
        spec = importlib.util.spec_from_file_location("_hdsl_roundtrip_for_gbnf", path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = mod  # dataclasses look their module up
        spec.loader.exec_module(mod)
        return mod.modules
    except Exception:  # noqa: BLE001 - another suite's helper; skip if it moved
        return None


_MODULES = _roundtrip_strategies()


@pytest.mark.skipif(_MODULES is None, reason="tests/dsl/test_roundtrip.py's program generator is not available")
@settings(max_examples=30, deadline=None)
@given(_MODULES(max_programs=2, comments=True, kinds=("heuristic", "attacker")) if _MODULES else None)
def test_gbnf_accepts_generated_programs(module):
    text = format_module(module)
    assert matcher().accepts(text), text


# ------------------------------------------------------------------ refusals


def test_an_unknown_regex_terminal_is_refused():
    with pytest.raises(ValueError, match="FLOATY"):
        to_gbnf(grammar_text() + '\nFLOATY: /[0-9]+f/\n')


def test_a_changed_number_regex_is_refused():
    with pytest.raises(ValueError, match="NUMBER"):
        to_gbnf(grammar_text().replace(r"NUMBER: /(\d+\.(?!\.)\d*|\.\d+|\d+)([eE][+-]?\d+)?/", r"NUMBER: /\d+/"))


def test_indirect_left_recursion_is_refused():
    with pytest.raises(ValueError, match="left-recursive"):
        to_gbnf('start: a\na: b "x" | "y"\nb: a "z"\n')


def test_direct_left_recursion_becomes_repetition():
    out = to_gbnf('start: s\ns: s "+" t | t\nt: "1"\n')
    assert 's ::= t ( ws "+" ws t )*' in out
    m = Matcher(parse_gbnf(out))
    assert m.accepts("1 + 1+1") and not m.accepts("1 +") and not m.accepts("+1")


def test_the_separator_after_a_left_out_item_is_the_one_its_neighbours_need():
    out = to_gbnf('start: p+\np: "{" d* "x" "}"\nd: "y"\n')
    m = Matcher(parse_gbnf(out))
    assert m.accepts("{x}") and m.accepts("{ y y x }") and m.accepts("{y x}")
    assert not m.accepts("{yx}") and not m.accepts("{y yx}")


def test_reserved_rule_names_are_renamed():
    out = to_gbnf('start: root+\nroot: "r" | start_x\nstart_x: "x"\n')
    rules = parse_gbnf(out)
    assert {"root", "lark-start", "lark-root", "start-x"} <= set(rules) and "start" not in rules
    assert rules["root"][1][0][1][1] == ("ref", "lark-start")  # llama.cpp's root still starts at the Lark start rule
    m = Matcher(parse_gbnf(out))
    assert m.accepts("r x") and m.accepts("x") and not m.accepts("")


def test_two_rules_with_one_gbnf_name_are_refused():
    with pytest.raises(ValueError, match="lark-start"):
        to_gbnf('start: lark_start\nlark_start: "a"\n')
    with pytest.raises(ValueError, match="own rule"):
        to_gbnf('start: ws_end\nws_end: "a"\n')


def test_the_start_rule_must_match_something():
    m = Matcher(parse_gbnf(to_gbnf('start: a*\na: "a"\n')))
    assert m.accepts("a a") and not m.accepts("") and not m.accepts(" ")
    with pytest.raises(ValueError, match="empty string"):
        to_gbnf('start: a?\na: "a"\n')


def test_cli_grammar_gbnf_prints_it(capsys):
    assert main(["grammar", "--format", "gbnf"]) == 0
    assert capsys.readouterr().out.strip() == gbnf_text().strip()
