"""The GBNF export, run by llguidance: the grammar engine behind several LLM
servers (vLLM, SGLang, llama.cpp's LLGUIDANCE build), so the real check.

The grammar is read the way those servers read a GBNF grammar
(``llguidance.grammar_from("gbnf", ...)``) and matched byte by byte with a
byte-level tokenizer (token i is byte i, plus an end-of-sequence token), so a
text is accepted exactly when a constrained model could write it and then stop.

llguidance comes with the ``llm`` and ``dev`` extras. Without it these tests
are skipped, except under CI (CI=true), which installs the dev extra and so
must run them.
"""

from __future__ import annotations

import os
import re
from functools import lru_cache
from pathlib import Path

import pytest

try:
    import llguidance
except ImportError as exc:  # pragma: no cover - depends on the environment
    if os.environ.get("CI", "").lower() == "true":
        raise ImportError(f"llguidance is not importable under CI, which installs the dev extra: {exc}") from exc
    pytest.skip(f"llguidance is not installed (pip install -e '.[llm]'): {exc}", allow_module_level=True)

from hdsl.dsl.formatter import format_module
from hdsl.dsl.parser import grammar_text, parse
from hdsl.heuristics import attacker_paths, library_paths
from hdsl.llm.extract import extract
from hdsl.llm.gbnf import to_gbnf

DATA = Path(__file__).resolve().parents[1] / "data"
EOS = 256


class _Bytes:
    """A byte-level tokenizer for llguidance.TokenizerWrapper: 256 byte tokens and EOS."""

    eos_token_id = EOS
    bos_token_id = None
    tokens = [bytes([i]) for i in range(256)] + [b"\xff<eos>"]  # a leading 0xff marks a special token
    special_token_ids = [EOS]

    def __call__(self, text):
        return list(text if isinstance(text, bytes) else text.encode("utf-8"))


@lru_cache(maxsize=1)
def tokenizer():
    return llguidance.LLTokenizer(llguidance.TokenizerWrapper(_Bytes()))


@lru_cache(maxsize=1)
def grammar() -> str:
    return llguidance.grammar_from("gbnf", to_gbnf(grammar_text()))


def fresh():
    m = llguidance.LLMatcher(tokenizer(), grammar(), log_level=0)
    assert not m.is_error(), m.get_error()
    return m


def run(text: str) -> tuple[int, bool]:
    """(how many bytes the engine took before refusing one, whether it may then stop)."""
    m = fresh()
    data = text.encode("utf-8")
    for i, b in enumerate(data):
        if not m.consume_token(b):
            return i, False
    return len(data), _allowed(m, EOS) and m.consume_token(EOS)


def accepts(text: str) -> bool:
    return run(text) == (len(text.encode("utf-8")), True)


def _allowed(m, token: int) -> bool:
    mask = m.compute_bitmask()
    return bool(mask[token // 8] >> (token % 8) & 1)


def _shipped():
    return [(p.name, p.read_text(encoding="utf-8")) for p in list(library_paths()) + list(attacker_paths())]


SHIPPED = _shipped()
IDS = [n for n, _ in SHIPPED]


def test_the_export_loads_with_no_errors_or_warnings():
    assert llguidance.LLMatcher.validate_grammar_with_warnings(grammar(), tokenizer()) == (False, [])
    assert tokenizer().vocab_size == 257


def test_there_are_shipped_programs_of_both_kinds():
    assert len(list(library_paths())) >= 5 and len(list(attacker_paths())) >= 1


@pytest.mark.parametrize("name,text", SHIPPED, ids=IDS)
def test_every_shipped_program_is_accepted_whole(name, text):
    assert run(text) == (len(text.encode("utf-8")), True), name


@pytest.mark.parametrize("name,text", SHIPPED, ids=IDS)
def test_the_canonical_form_is_accepted(name, text):
    module, diags = parse(text, name)
    assert not diags
    assert accepts(format_module(module)), name


@pytest.mark.parametrize("name,text", SHIPPED, ids=IDS)
def test_a_truncated_program_is_a_prefix_but_not_a_program(name, text):
    body = text.rstrip()
    assert body.endswith("}")
    cut = body[:-1]
    assert run(cut) == (len(cut.encode("utf-8")), False), name  # every byte allowed, but it may not stop
    half = body[: len(body) // 2]
    assert run(half) == (len(half.encode("utf-8")), False), name


@pytest.mark.parametrize("name,text", SHIPPED, ids=IDS)
def test_an_unbalanced_brace_is_refused_where_it_is(name, text):
    body = text.rstrip()
    extra = body + "\n}"
    assert run(extra) == (len(extra.encode("utf-8")) - 1, False), name  # the stray `}` itself is refused
    first = body.index("{")
    unopened = body[:first] + body[first + 1:]
    data = unopened.encode("utf-8")
    at = len(body[:first].encode("utf-8"))
    at += re.compile(rb"(?:\s|#[^\n]*\n)*").match(data, at).end() - at  # past whitespace and comments
    assert run(unopened) == (at, False), name  # refused at the first token where the `{` should be


PYTHON = [
    "def seek(target):\n    return target.pos\n",
    "import numpy as np\n",
    "heuristic a:\n    seek target\n",
    "heuristic a { return np.linalg.norm(target) }",
    "heuristic a { let x = [1, 2] seek target }",
    "heuristic a { let x = a if b else c seek target }",
    "heuristic a { seek target } // done",
]


@pytest.mark.parametrize("text", PYTHON)
def test_python_and_other_languages_are_refused(text):
    assert not accepts(text), text
    assert parse(text, "x")[1], text  # the parser refuses them too


@pytest.mark.parametrize("text", ["", " ", "\n\n", "# a comment\n", "# a comment with no newline"])
def test_no_program_is_refused(text):
    assert run(text) == (len(text), False), repr(text)


def test_a_constrained_model_cannot_stop_before_a_program():
    m = fresh()
    allowed = {i for i in range(EOS + 1) if _allowed(m, i)}
    assert EOS not in allowed
    assert allowed == set(b" \t\r\n#ha")  # whitespace, a comment, or `heuristic` / `attacker`
    assert m.consume_tokens(list(b"heuristic a { seek target }"))
    assert _allowed(m, EOS)


GOOD = [
    "heuristic a { seek target }",
    "attacker b { move vec(0, 0) }\nheuristic a { seek target }\n",
    "heuristic a { param k: int in 0..4 = 0 seek target }",  # `0..4` is not `0.` `.4`
    "heuristic a { param k: float in -1.5..2e-3 = 0.0 steer 0.5, -1 }",
    "heuristic a {\n  let x = if t >= 1.0 then 2 else -3 # c\n  move vec(x, x)\n}\n",
    "heuristic a { seek target } # a comment ending the file without a newline",
    "heuristic a { seek target }\n#",
    "heuristic a {seek target}",
    "attacker b{move vec(0, 0)}",
]


@pytest.mark.parametrize("text", GOOD)
def test_accepts(text):
    assert accepts(text), text
    assert not parse(text, "x")[1], text


def _response_blocks():
    out = []
    for path in sorted((DATA / "llm" / "responses").glob("*.md")):
        for c in extract(path.read_text(encoding="utf-8")):
            out.append((f"{path.stem}-{c.index}", c.text))
    return out


BLOCKS = _response_blocks()


@pytest.mark.parametrize("name,text", BLOCKS, ids=[n for n, _ in BLOCKS])
def test_the_engine_agrees_with_the_parser_on_recorded_llm_replies(name, text):
    """The code in recorded LLM replies: accepted exactly when the parser finds no syntax error."""
    _, diags = parse(text, name)
    syntax_ok = not [d for d in diags if d.code in ("syntax", "empty")]
    assert accepts(text) == syntax_ok, name


def test_the_recorded_replies_hold_both_kinds():
    verdicts = {not [d for d in parse(t, n)[1] if d.code == "syntax"] for n, t in BLOCKS}
    assert verdicts == {True, False} and len(BLOCKS) >= 20


@pytest.mark.parametrize("name", ["every_form.hdsl", "layout.hdsl", "precedence.hdsl"])
def test_the_golden_files_are_accepted(name):
    text = (DATA / "dsl" / "golden" / name).read_text(encoding="utf-8")
    assert not parse(text, name)[1]
    assert accepts(text), name


@pytest.mark.parametrize("name", ["syntax.hdsl", "python.hdsl", "python_inside.hdsl"])
def test_the_syntax_error_files_are_refused(name):
    text = (DATA / "dsl" / "errors" / name).read_text(encoding="utf-8")
    assert [d for d in parse(text, name)[1] if d.code == "syntax"]
    assert not accepts(text), name
