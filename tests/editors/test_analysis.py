"""What the language server knows about a document (hdsl/lsp/analysis.py), without a server."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from hdsl.dsl.ops import OPS
from hdsl.dsl.types import AGENT_FIELDS, SELF_FIELDS, VEC2_FIELDS
from hdsl.lsp.analysis import Analysis, Index, check_text, from_units, span_range, to_units

ROOT = Path(__file__).resolve().parents[2]

TWO = """heuristic h {
    param speed: float in 0.0..1.0 = 0.5
    let q = nearest(reds, self.pos)
    let v = q.vel * speed
    seek q.pos + v
}

attacker a {
    let b = nearest(blues, self.pos)
    seek b.pos
}
"""


def at(text: str, needle: str, offset: int = 0, occurrence: int = 0) -> tuple[int, int]:
    i = -1
    for _ in range(occurrence + 1):
        i = text.index(needle, i + 1)
    i += offset
    line = text.count("\n", 0, i)
    return line, i - (text.rfind("\n", 0, i) + 1)


def analysed(text: str) -> Analysis:
    r = check_text(text, "t.hdsl")
    return Analysis(text, r.binding_types)


def labels(an: Analysis, text: str, needle: str, offset: int | None = None) -> list[str]:
    line, col = at(text, needle, len(needle) if offset is None else offset)
    return [i["label"] for i in an.complete(line, col)]


@pytest.mark.parametrize("enc,units", [("utf-16", [0, 1, 3, 4]), ("utf-8", [0, 1, 5, 6]), ("utf-32", [0, 1, 2, 3])])
def test_position_units(enc, units):
    line = "a\U0001F600b"
    assert [to_units(line, c, enc) for c in range(4)] == units
    assert [from_units(line, u, enc) for u in units] == [0, 1, 2, 3]
    assert to_units(line, 5, enc) == units[-1] + 2  # past the end of the line: one unit per column
    assert from_units(line, 99, enc) == 3


def test_span_range_keeps_the_checker_columns():
    from hdsl.dsl.diagnostics import Span

    assert span_range(Span(2, 3, 2, 7), ["x", "abcdefgh"]) == ((1, 2), (1, 6))
    assert span_range(Span(9, 1, 9, 2), ["only"]) == ((0, 0), (0, 1))  # a line past the end: the last line


def test_check_text_is_hdslc_checks_driver():
    text = (ROOT / "heuristics" / "chase.hdsl").read_text()
    r = check_text(text, "chase.hdsl")
    assert r.diagnostics == [] and "chase" in r.binding_types
    r = check_text(text.replace("rank(", "rnak("), "chase.hdsl")
    assert "unknown-builtin" in [d.code for d in r.diagnostics] and r.binding_types is None


def test_field_completion_follows_types():
    an = analysed(TWO)
    assert sorted(labels(an, TWO, "nearest(reds, self.")) == sorted(SELF_FIELDS)
    assert sorted(labels(an, TWO, "q.")) == sorted(AGENT_FIELDS)  # q: agent, from the checker
    text = TWO.replace("seek q.pos + v", "seek nearest(reds, self.pos).")
    assert sorted(labels(Analysis(text, an.types), text, "self.pos).")) == sorted(AGENT_FIELDS)  # a builtin's result type
    text = TWO.replace("seek q.pos + v", "seek q.pos.")
    assert sorted(labels(Analysis(text, an.types), text, "q.pos.")) == sorted(VEC2_FIELDS)
    assert labels(Analysis(text, an.types), text, "q.pos.", len("q.pos.") - 1) != []  # before the second dot: q's fields
    text = TWO.replace("seek q.pos + v", "seek speed.")
    assert labels(Analysis(text, an.types), text, "speed.") == []  # a float has no fields
    text = TWO.replace("seek q.pos + v", "seek unknown_thing.")
    assert set(labels(Analysis(text, an.types), text, "unknown_thing.")) == set(SELF_FIELDS) | set(VEC2_FIELDS)


def test_completion_offers_each_name_once():
    an = analysed(TWO)
    here = labels(an, TWO, "seek q.pos", len("seek "))
    assert len(here) == len(set(here)), sorted(n for n in set(here) if here.count(n) > 1)
    (item,) = [i for i in an.complete(*at(TWO, "seek q.pos", len("seek "))) if i["label"] == "float"]
    assert item["kind"] == "function" and "float(x: float) -> float" in item["doc"] and "(keyword)" in item["doc"]


@pytest.mark.parametrize("line, want", [
    ("    seek |", False),
    ("    let a = argmin(reds, |", True),
    ("    let a = argmin(reds, dist(|", True),
    ("    let a = argmin(reds, dist(it.pos, |", True),
    ("    let a = argmin(|", False),  # the set, not the per-element key
    ("    let a = rank(reds, |", False),  # k
    ("    let a = rank(reds, 2, |", True),
    ("    let a = nearest(reds, |", False),
    ("    let a = argmin(reds, dist(it.pos, self.pos)) + |", False),  # after the call
    ("    let a = sum(filter(reds, it.alive), |", True),
    ("    let a = sum(filter(reds, |", True),
    ("    let a = sum(filter(|", False),
    ("    let a = any(reds, # it\n        |", True),  # across lines and comments
])
def test_it_is_offered_only_in_a_per_element_argument(line, want):
    text = "heuristic h {\n" + line.replace("|", "") + "\n    seek target\n}\n"
    row = 1 + line[: line.index("|")].count("\n")
    col = len(line[: line.index("|")].split("\n")[-1])
    assert ("it" in [i["label"] for i in Analysis(text).complete(row, col)]) is want


def test_name_completion_by_place():
    an = analysed(TWO)
    here = labels(an, TWO, "seek q.pos", len("seek "))
    assert {"q", "v", "speed", "reds", "allocated", "nearest", "if", "pi"} <= set(here) and "blues" not in here
    there = labels(an, TWO, "seek b.pos", len("seek "))
    assert {"b", "blues"} <= set(there) and not {"q", "reds", "allocated"} & set(there)
    assert set(OPS) <= set(here)
    assert labels(an, TWO, "let v", len("let ")) == []  # naming a new binding
    assert "v" not in labels(an, TWO, "let v = q.vel", len("let v = "))  # not in scope in its own definition
    assert labels(an, TWO, "heuristic h", 0) == ["heuristic", "attacker"]  # outside any program
    text = "heuristic h {\n    param p: \n    seek target\n}\n"
    assert labels(Analysis(text), text, "param p: ") == ["float", "int"]
    text = "heuristic h {\n    # self.\n    seek target\n}\n"
    assert labels(Analysis(text), text, "# self.") == []  # in a comment


def test_hover_and_navigation():
    an = analysed(TWO)
    h = an.hover(*at(TWO, "speed\n", 1))
    assert h.text.startswith("(param) **speed**: `float`")
    assert "(field of agent) **vel**" in an.hover(*at(TWO, "vel")).text
    assert "(observation) **blues**: `agent set`" in an.hover(*at(TWO, "blues")).text
    assert an.hover(*at(TWO, "float")).text.startswith("(keyword) **float**")
    text = "heuristic h {\n    let x = float(1)\n    seek vec(x, x)\n}\n"
    assert "float(x: float) -> float" in Analysis(text).hover(*at(text, "float(")).text
    # references of the param `speed` are the name, never a `.speed` field
    text = TWO.replace("let v = q.vel * speed", "let v = q.vel * speed * q.speed")
    an2 = Analysis(text)
    refs = an2.references(*at(text, "speed:"))
    assert [(t.line, t.col) for t in refs] == [at(text, "speed:"), at(text, "speed *")]
    # definitions are per program
    assert an.definition(*at(TWO, "b.pos")) == an.index.programs[1].decls[0].tok
    assert an.definition(*at(TWO, "nearest")) is None


def test_navigation_works_while_the_file_does_not_parse():
    text = "heuristic h {\n    let far = dist(self.pos, target)\n    let y = far +\n    seek vec(far, \n}\n"
    assert check_text(text, "t.hdsl").diagnostics  # a syntax error
    an = Analysis(text)
    assert an.definition(*at(text, "far, ")).line == 1
    assert len(an.references(*at(text, "far +"))) == 3
    assert [s["name"] for s in an.symbols()[0]["children"]] == ["far", "y", "seek"]


def test_outline():
    syms = analysed(TWO).symbols()
    assert [(s["name"], s["kind"]) for s in syms] == [("h", "heuristic"), ("a", "attacker")]
    assert [(c["name"], c["detail"]) for c in syms[0]["children"]] == [("speed", "param: float"), ("q", "let: agent"), ("v", "let: vec2"), ("seek", "output")]
    assert syms[0]["range"] == ((0, 0), (5, 1))
    assert syms[0]["children"][2]["range"] == ((3, 4), (3, 25))


def test_the_index_is_bounded_on_hostile_text():
    big = "#" * 1_000_001
    ix = Index(big)
    assert ix.too_large and ix.toks == [] and ix.programs == []
    assert Analysis(big).complete(0, 5) == [] and Analysis(big).hover(0, 5) is None
    t = time.monotonic()
    deep = "heuristic h {\n    let x = " + "(" * 10_000 + "1" + ")" * 10_000 + "\n    seek vec(x, x)\n}\n"
    an = Analysis(deep)
    an.complete(1, 5000)
    an.hover(1, 20)
    an.symbols()
    binary = "".join(chr(c) for c in range(0, 0x3000)) + "\udcff"
    Analysis(binary).symbols()
    # one very long line: the searches before the cursor must not backtrack over all of it
    for line in ("a" * 300_000 + "(", "a" * 300_000 + "(.", "a." * 150_000, "(a)." * 75_000):
        text = "heuristic h {\n    let x = " + line + "\n    seek target\n}\n"
        an = Analysis(text)
        n = len(text.split("\n")[1])
        an.complete(1, n)
        an.hover(1, n - 1)
        an.definition(1, n // 2)
    assert time.monotonic() - t < 60  # a correctness bound: linear work, no hang
