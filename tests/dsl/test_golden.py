"""Golden files for the parser (AST dump, spans included), the checker (the type
of every binding) and the formatter, over every shipped heuristic and the
hand-written files in tests/data/dsl/golden/.

    tests/data/dsl/golden/NAME.hdsl          hand-written input
    tests/data/dsl/golden/NAME.{ast,types,fmt}
    tests/data/dsl/golden/library/NAME.{ast,types,fmt}   for heuristics/**.hdsl

Regenerate after an intended change with ``pytest tests/dsl --update-golden``
and review the diff.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hdsl.dsl import ast as A
from hdsl.dsl.checker import check
from hdsl.dsl.formatter import format_module
from hdsl.dsl.parser import parse
from hdsl.heuristics import attacker_paths, library_paths

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "dsl" / "golden"
LIBRARY = [(p, GOLDEN / "library" / p.stem) for p in library_paths() + attacker_paths()]
HAND = [(p, p.with_suffix("")) for p in sorted(GOLDEN.glob("*.hdsl"))]
CASES = LIBRARY + HAND


def _id(case) -> str:
    src, stem = case
    return ("library/" if stem.parent.name == "library" else "") + src.stem


def _types(checked) -> str:
    """The typed part of the tree: every binding's type, and each output's operand types."""
    lines = []
    for cp in checked.programs:
        lines.append(f"{cp.kind} {cp.name}")
        for d in cp.program.decls:
            lines.append(f"  {type(d).__name__.lower():5s} {d.name}: {cp.binding_types[d.name]}")
        out = cp.program.output
        operands = [getattr(out, f) for f in ("point", "velocity", "turn", "accel") if hasattr(out, f)]
        lines.append(f"  {type(out).__name__.lower():5s} " + ", ".join(str(cp.type_of(e)) for e in operands))
    return "\n".join(lines) + "\n"


def _compare(path: Path, actual: str, update: bool) -> None:
    if update:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(actual, encoding="utf-8")
        return
    assert path.exists(), f"missing golden file {path}; run pytest with --update-golden"
    expected = path.read_text(encoding="utf-8")
    assert actual == expected, f"{path} is out of date (rerun with --update-golden if the change is intended)"


@pytest.fixture(params=CASES, ids=_id)
def case(request):
    src, stem = request.param
    text = src.read_text(encoding="utf-8")
    module, diags = parse(text, src.name)
    assert not diags, [d.header() for d in diags]
    return src, stem, text, module


def test_ast_golden(case, update_golden):
    _src, stem, _text, module = case
    _compare(stem.with_suffix(".ast"), A.dump(module), update_golden)


def test_types_golden(case, update_golden):
    _src, stem, _text, module = case
    checked, diags = check(module)
    assert not diags, [d.header() for d in diags]
    _compare(stem.with_suffix(".types"), _types(checked), update_golden)


def test_format_golden(case, update_golden):
    _src, stem, _text, module = case
    _compare(stem.with_suffix(".fmt"), format_module(module), update_golden)


def test_format_round_trips(case):
    """parse(format(m)) == m (spans aside), and formatting is idempotent."""
    _src, _stem, _text, module = case
    text = format_module(module)
    again, diags = parse(text, "formatted.hdsl")
    assert not diags, [d.header() for d in diags]
    assert again == module
    assert format_module(again) == text


@pytest.mark.parametrize("src", [p for p, _ in LIBRARY], ids=lambda p: p.stem)
def test_shipped_heuristics_are_canonically_formatted(src):
    text = src.read_text(encoding="utf-8")
    module, _ = parse(text, src.name)
    assert format_module(module) == text, f"run `hdslc fmt` on {src}"


def test_every_golden_file_has_an_input():
    """No stale golden outputs left behind by a renamed or deleted input."""
    inputs = {stem for _, stem in CASES}
    for f in GOLDEN.rglob("*"):
        if f.suffix in (".ast", ".types", ".fmt"):
            assert f.with_suffix("") in inputs, f"stale golden file {f}"


def test_hand_written_files_cover_every_syntax_form():
    """The hand-written golden inputs use every node kind, operator, output and comment position."""
    kinds, ops, outputs, comment_spots = set(), set(), set(), set()

    def walk(e):
        kinds.add(type(e).__name__)
        if isinstance(e, (A.Binary, A.Unary)):
            ops.add(e.op)
        for c in A.children(e):
            walk(c)

    for src, _ in HAND:
        module, _ = parse(src.read_text(encoding="utf-8"), src.name)
        if module.end_comments:
            comment_spots.add("end")
        for p in module.programs:
            outputs.add(type(p.output).__name__)
            comment_spots |= {"program"} if p.comments else set()
            comment_spots |= {"program-trailing"} if p.trailing else set()
            comment_spots |= {"closing"} if p.closing_comments else set()
            for s in list(p.decls) + [p.output]:
                kinds.add(type(s).__name__)
                comment_spots |= {"stmt"} if s.comments else set()
                comment_spots |= {"stmt-trailing"} if s.trailing else set()
                for f in ("expr", "point", "velocity", "turn", "accel"):
                    if hasattr(s, f):
                        walk(getattr(s, f))
    assert {"Num", "Bool", "Name", "Field", "Call", "Unary", "Binary", "If", "Param", "Draw", "Let"} <= kinds
    assert ops == set(A.BinOp) | set(A.UnOp)
    assert outputs == {"Seek", "Move", "Steer"}
    assert comment_spots == {"end", "program", "program-trailing", "closing", "stmt", "stmt-trailing"}
