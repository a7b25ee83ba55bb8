"""Hostile input: the front end never raises, and what it says is well located.

For every input: parse() and check() return (never raise); a module that did
not parse comes with at least one diagnostic; every diagnostic's line and
column lie inside the text (or one past the end of its line); render() of
every diagnostic works.
"""

from __future__ import annotations

import random

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hdsl.dsl import parser as P
from hdsl.dsl.checker import check
from hdsl.dsl.diagnostics import render
from hdsl.dsl.parser import MAX_SOURCE_BYTES, decode, parse
from hdsl.heuristics import attacker_paths, library_paths

SHIPPED = {p.stem: p.read_text(encoding="utf-8") for p in library_paths() + attacker_paths()}

# The grammar's own words: its literal terminals (keywords, operators, punctuation) and all
# keywords, then a few names, builtins, numbers and comments.
WORDS = sorted(set(P._terminal_literals().values()) | P._KEYWORDS) + [
    "#", "# note\n", "\n", "it", "self", "reds", "target", "pos", "x", "dist", "nearest", "rank", "uniform",
    "vec", "float(", "1", "0.5", "1e3", ".5", "2.", "-2", "foo", "heuristic h {", "seek target }"]


def assert_well_behaved(text: str, path: str = "fuzz.hdsl"):
    """The front end's contract on arbitrary text."""
    module, diags = parse(text, path)
    assert module is not None or diags, "a failed parse must say why"
    if module is not None and not diags:
        _, more = check(module)
        diags = list(diags) + list(more)
    lines = text.removeprefix("\ufeff").split("\n")
    for d in diags:
        assert d.path == path
        assert d.severity in ("error", "note")
        assert d.message and d.code
        assert 1 <= d.span.line <= len(lines), (d.header(), len(lines))
        assert 1 <= d.span.col <= len(lines[d.span.line - 1]) + 1, (d.header(), lines[d.span.line - 1][:80])
        out = render(d, text)
        assert out.startswith(d.header())
    return module, diags


# ---------------------------------------------------------------- random input


@given(st.binary(max_size=300))
def test_random_bytes(data):
    text, diags = decode(data, "fuzz.hdsl")
    if text is None:
        (d,) = diags
        assert d.code == "encoding"
        render(d, data.decode("utf-8", "replace"))
        return
    assert_well_behaved(text)


@given(st.text(max_size=200))
def test_random_text(text):
    assert_well_behaved(text)


@given(st.lists(st.sampled_from(WORDS), max_size=60), st.sampled_from([" ", "", "\n", "\t"]))
def test_token_soup(words, sep):
    assert_well_behaved(sep.join(words))


@given(st.lists(st.sampled_from(WORDS), max_size=30))
def test_token_soup_inside_a_program(words):
    assert_well_behaved("heuristic h {\n    let a = " + " ".join(words) + "\n    seek target\n}\n")


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_truncations_of_shipped_heuristics(name):
    text = SHIPPED[name]
    for cut in range(0, len(text), 7):
        module, diags = assert_well_behaved(text[:cut])
        if cut < len(text.rstrip()) - 1 and text[cut:].strip():
            # a strict prefix that drops real content never checks clean (the closing brace is missing)
            assert diags, repr(text[:cut])


def _mutate(text: str, rng: random.Random, n: int) -> str:
    chars = list(text)
    alphabet = "abcxyz019_.,:;=+-*/%<>!(){}[]#\"' \n\t\0é"
    for _ in range(n):
        op = rng.choice(("delete", "insert", "swap", "replace"))
        i = rng.randrange(max(1, len(chars)))
        if op == "delete" and chars:
            del chars[i]
        elif op == "insert":
            chars.insert(i, rng.choice(alphabet))
        elif op == "swap" and len(chars) > 1:
            j = rng.randrange(len(chars))
            chars[i], chars[j] = chars[j], chars[i]
        elif chars:
            chars[i] = rng.choice(alphabet)
    return "".join(chars)


@given(st.sampled_from(sorted(SHIPPED)), st.integers(0, 2**32 - 1), st.integers(1, 8))
def test_mutated_heuristics(name, seed, n):
    assert_well_behaved(_mutate(SHIPPED[name], random.Random(seed), n))


@given(st.sampled_from(sorted(SHIPPED)), st.integers(0, 2**32 - 1))
def test_mutated_heuristics_as_bytes(name, seed):
    """Byte-level damage, including invalid UTF-8, goes through decode() first."""
    rng = random.Random(seed)
    data = bytearray(SHIPPED[name].encode())
    for _ in range(rng.randint(1, 5)):
        data[rng.randrange(len(data))] = rng.randrange(256)
    text, diags = decode(bytes(data), "fuzz.hdsl")
    if text is None:
        assert diags[0].code == "encoding" and diags[0].span.line >= 1
    else:
        assert_well_behaved(text)


# ---------------------------------------------------------------- hand-picked hostile input


def test_ten_thousand_nested_parentheses():
    text = "heuristic h {\n    seek " + "(" * 10_000 + "target" + ")" * 10_000 + "\n}\n"
    module, diags = assert_well_behaved(text)
    assert module is None
    assert diags[0].code == "too-deep"
    assert diags[0].span.line == 2


@pytest.mark.parametrize("form", ["sum", "neg", "not", "if", "call", "each", "field"])
def test_deep_expressions_are_rejected_or_compile(form):
    """Any depth either gets a located too-deep diagnostic or compiles to valid Python
    (CPython limits nesting to 200 levels and indentation to 100)."""
    from hdsl.compiler.table import build_table

    def make(k):
        return {
            "sum": "+".join(["1.0"] * k),
            "neg": "-" * k + "1.0",
            "not": "if " + "not " * k + "true then 1.0 else 0.0",
            "if": "if true then 1.0 else " * k + "2.0",
            "call": "abs(" * k + "1.0" + ")" * k,
            "each": "sum(reds, " * k + "it.speed" + ")" * k,
            "field": "nearest(reds, " * k + "self.pos" + ").pos" * k + ".x",
        }[form]

    accepted = rejected = 0
    for k in (10, 33, 150, 196, 197, 198, 199, 201, 250, 1000):
        text = f"heuristic h {{\n    let a = {make(k)}\n    seek vec(a, a)\n}}\n"
        module, diags = assert_well_behaved(text)
        if diags:
            assert {d.code for d in diags} <= {"too-deep"}, [d.header() for d in diags]
            rejected += 1
        else:
            build_table(sources=[("deep.hdsl", text)])  # must not raise SyntaxError/IndentationError/RecursionError
            accepted += 1
    assert accepted and rejected


def test_long_flat_programs_are_fine():
    """Many statements is not depth: 2,000 lets parse, check and format."""
    from hdsl.dsl.formatter import format_module

    body = "\n".join(f"    let v{i} = v{i - 1} + 1.0" for i in range(1, 2000))
    text = "heuristic h {\n    let v0 = 0.0\n" + body + "\n    seek vec(v1999, 0.0)\n}\n"
    module, diags = assert_well_behaved(text)
    assert not diags
    assert parse(format_module(module))[0] == module


@pytest.fixture(scope="module")
def huge_line() -> str:
    return "heuristic h { seek target } " + "#" * 100_000_000  # one 100 MB line (a comment)


def test_hundred_megabyte_line_is_rejected_by_the_size_guard(huge_line, monkeypatch):
    def no_parse():
        raise AssertionError("the size guard should reject this before the parser runs")

    monkeypatch.setattr(P, "_parser", no_parse)
    module, diags = parse(huge_line, "huge.hdsl")
    assert module is None
    (d,) = diags
    assert d.code == "too-large" and (d.span.line, d.span.col) == (1, 1)
    assert f"{MAX_SOURCE_BYTES:,}" in d.message
    out = render(d, huge_line)  # the shown line is a window, not 100 MB
    assert len(out) < 1000


def test_hundred_megabyte_bytes_decode(huge_line):
    text, diags = decode(huge_line.encode(), "huge.hdsl")
    assert not diags and len(text) == len(huge_line)


def test_just_under_the_size_limit_parses():
    text = "heuristic h { seek target }\n" + "#" * (MAX_SOURCE_BYTES - 40) + "\n"
    module, diags = assert_well_behaved(text)
    assert not diags


@pytest.mark.parametrize("where", ["start", "middle", "comment", "end"])
def test_nul_byte(where):
    base = "heuristic h {\n    let a = 1.0  # note\n    seek target\n}\n"
    at = {"start": 0, "middle": base.index("1.0"), "comment": base.index("note"), "end": len(base)}[where]
    text = base[:at] + "\0" + base[at:]
    module, diags = assert_well_behaved(text)
    assert module is None
    assert any("NUL" in d.message for d in diags)
    line = text.count("\n", 0, at) + 1
    assert diags[0].span.line == line


PYTHON_HEURISTIC = '''\
import numpy as np


class ChaseHeuristic:
    """Fly at the nearest attacker (what the paper's LLM prompt asked for)."""

    def __init__(self, param):
        self.param = param

    def get_action(self, obs):
        me = obs["self"]
        reds = obs["reds"]
        if len(reds) == 0:
            return np.zeros(2)
        d = np.linalg.norm(reds[:, :2] - me[:2], axis=1)
        target = reds[np.argmin(d), :2]
        heading = np.arctan2(*(target - me[:2])[::-1])
        return np.array([np.clip(heading - me[2], -1, 1), 1.0])
'''


def test_python_code_is_rejected_with_a_hint():
    module, diags = assert_well_behaved(PYTHON_HEURISTIC)
    assert module is None
    assert diags[0].span.line == 1
    assert any("looks like Python" in n for d in diags for n in d.notes)


def test_python_code_inside_a_program():
    body = "\n".join("    " + line for line in PYTHON_HEURISTIC.splitlines()[3:])
    module, diags = assert_well_behaved("heuristic h {\n" + body + "\n    seek target\n}\n")
    assert module is None and diags


@pytest.mark.parametrize("data, line, col", [
    (b"\xff\xfeheuristic h { seek target }", 1, 1),
    (b"heuristic h {\n    let a = 1.0 \xc3\n    seek target\n}\n", 2, 17),
    (b"heuristic h { seek target } # caf\xe9", 1, 34),
    (b"heuristic h { seek target } # caf\xc3\xa9 \xff", 1, 36),  # columns count characters, not bytes
    (b"heuristic h {\n\n\n    seek \xed\xa0\x80 }", 4, 10),  # an encoded surrogate is not UTF-8
])
def test_invalid_utf8_is_located(data, line, col):
    text, diags = decode(data, "bad.hdsl")
    assert text is None
    (d,) = diags
    assert d.code == "encoding" and (d.span.line, d.span.col) == (line, col)
    render(d, data.decode("utf-8", "replace"))


def test_bom_and_crlf_are_accepted():
    text = "\ufeffheuristic h {\r\n    let a = 1.0  # crlf\r\n    seek target\r\n}\r\n"
    module, diags = assert_well_behaved(text)
    assert not diags
    assert module.programs[0].decls[0].trailing == " crlf"


@pytest.mark.parametrize("text", [
    "", " ", "\n\n\n", "# only a comment", "}", "{", "heuristic", "heuristic h", "heuristic h {", "heuristic h { }",
    "heuristic h { seek }", "attacker", "\t\t\t", "\r", "\x0c", "\u2028heuristic h { seek target }",
    "heuristic h { seek target }\x0cheuristic h { seek t }", "heuristic h { seek target } }",
    "heuristic h { let a = 1 \x0b seek target }", "heuristic h {\r let a = \r seek target }",
])
def test_odd_little_inputs(text):
    assert_well_behaved(text)


def test_form_feed_and_other_line_breaks_keep_lines_aligned():
    """Only \\n ends a line for the parser, so the rendered source line must be the same one."""
    text = "heuristic h {\x0c let a = 1.0\r\n  \r  let b = sinn(a)\n    seek target\n}\n"
    module, diags = parse(text, "f.hdsl")
    _, diags = check(module)
    (d,) = diags
    assert d.span.line == 2
    shown = render(d, text).split("\n")[1]
    assert "sinn(a)" in shown


def test_many_programs_and_many_errors():
    text = "\n".join(f"heuristic h{i} {{\n    let a = nope{i}(1.0)\n    seek target\n}}" for i in range(300))
    module, diags = assert_well_behaved(text)
    assert len(diags) == 300
    assert [d.span.line for d in diags] == [2 + 4 * i for i in range(300)]
