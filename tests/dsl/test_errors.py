"""Error files in mypy's test-data style (tests/data/dsl/errors/*.hdsl).

Each offending line carries its expectations in trailing comments:

    let a = sinn(1.0)  # E: unknown builtin 'sinn'  [unknown-builtin]  # N: did you mean 'sin'?

``# E: TEXT  [code]`` expects one error on that line whose message contains
TEXT and whose code is `code`; ``# N: TEXT`` expects a note containing TEXT on
one of that line's errors. Exactly the annotated lines get diagnostics, as many
as they have ``E:`` annotations, and no other line gets any. The comments are
hdsl comments, so the files are also valid input in every other respect.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pytest

from hdsl.dsl.checker import check
from hdsl.dsl.diagnostics import Diagnostic, render, summary
from hdsl.dsl.parser import parse

ERRORS = Path(__file__).resolve().parents[1] / "data" / "dsl" / "errors"
FILES = sorted(ERRORS.glob("*.hdsl"))

_ANNOTATION = re.compile(r"#\s*(E|N):\s*(.*?)\s*(?:\[([a-z-]+)\])?\s*(?=#\s*[EN]:|$)")
_HEADER = re.compile(r"^(?P<path>.+?):(?P<line>\d+):(?P<col>\d+): error: (?P<message>.+)  \[(?P<code>[a-z-]+)\]$")


@dataclass(frozen=True)
class Expect:
    line: int
    kind: str  # "E" | "N"
    text: str
    code: str | None


def expectations(text: str) -> list[Expect]:
    out = []
    for n, line in enumerate(text.split("\n"), 1):
        at = line.find("# E:")
        if at < 0:
            at = line.find("# N:")
        if at < 0:
            continue
        for m in _ANNOTATION.finditer(line, at):
            kind, msg, code = m.groups()
            assert kind == "N" or code, f"line {n}: an E: annotation needs a [code]"
            out.append(Expect(n, kind, msg, code))
    return out


def diagnose(text: str, path: str) -> list[Diagnostic]:
    """Everything the front end says about a file: syntax errors, else check errors."""
    module, diags = parse(text, path)
    if module is not None and not diags:
        _, diags = check(module)
    return diags


def _match(line: int, errors: list[Expect], notes: list[Expect], diags: list[Diagnostic]) -> list[str]:
    """Problems matching one line's expectations against its diagnostics (empty when all is well)."""
    problems = []
    left = list(diags)
    for e in errors:
        hit = next((d for d in left if e.text in d.message and d.code == e.code), None)
        if hit is None:
            problems.append(f"line {line}: expected error containing {e.text!r} [{e.code}]")
        else:
            left.remove(hit)
    for d in left:
        problems.append(f"line {line}: unexpected {d.message!r} [{d.code}]")
    for n in notes:
        if not any(n.text in note for d in diags for note in d.notes):
            problems.append(f"line {line}: expected a note containing {n.text!r}")
    return problems


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_error_file(path):
    text = path.read_text(encoding="utf-8")
    expects = expectations(text)
    # several errors per file, all reported at once (a file of pure Python stops at its first line)
    assert sum(e.kind == "E" for e in expects) >= (1 if path.stem == "python" else 2)
    diags = diagnose(text, path.name)
    by_line: dict[int, list[Diagnostic]] = {}
    for d in diags:
        by_line.setdefault(d.span.line, []).append(d)
    lines = {e.line for e in expects} | set(by_line)
    problems = []
    for line in sorted(lines):
        errs = [e for e in expects if e.line == line and e.kind == "E"]
        notes = [e for e in expects if e.line == line and e.kind == "N"]
        problems += _match(line, errs, notes, by_line.get(line, []))
    assert not problems, "\n".join(problems + ["", "got:"] + [render(d, text) for d in diags])


def test_there_are_error_files_for_every_phase():
    codes = {e.code for p in FILES for e in expectations(p.read_text(encoding="utf-8")) if e.code}
    assert {"syntax", "unknown-builtin", "field", "name-defined", "operator", "call", "arg-type", "type",
            "param-range", "draw-scope", "random-scope", "redefinition", "literal"} <= codes


def test_annotation_parser():
    line = "    let a = x  # E: unknown builtin 'sinn'  [unknown-builtin]  # N: did you mean 'sin'?  # E: two  [type]"
    assert expectations(line) == [
        Expect(1, "E", "unknown builtin 'sinn'", "unknown-builtin"),
        Expect(1, "N", "did you mean 'sin'?", None),
        Expect(1, "E", "two", "type"),
    ]
    assert expectations("let x = 1  # an ordinary comment") == []


# ---------------------------------------------------------------- the rendered form


def _rendered(text: str, path: str = "bad.hdsl") -> list[tuple[Diagnostic, list[str]]]:
    return [(d, render(d, text).split("\n")) for d in diagnose(text, path)]


def underlined(text: str, d: Diagnostic) -> str:
    """The source text that the caret line of d's rendering marks."""
    out = render(d, text).split("\n")
    source, marker = out[1], out[2]
    start = marker.index("^")
    end = len(marker.rstrip())
    return source[start:end]


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_rendered_form(path):
    """`path:line:col: error: message  [code]`, the source line, a caret at the column, then notes."""
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    for d, out in _rendered(text, path.name):
        m = _HEADER.match(out[0])
        assert m, out[0]
        assert (m["path"], int(m["line"]), int(m["col"]), m["message"], m["code"]) == (path.name, d.span.line, d.span.col, d.message, d.code)
        assert out[1] == "    " + lines[d.span.line - 1].replace("\t", " ")
        marker = out[2]
        assert re.fullmatch(r" *\^~*", marker), marker
        assert marker.index("^") == 4 + d.span.col - 1
        if d.span.end_line == d.span.line:
            assert len(marker) - marker.index("^") == max(1, min(d.span.end_col, len(lines[d.span.line - 1]) + 1) - d.span.col)
        assert out[3:] == [f"{path.name}:{d.span.line}:{d.span.col}: note: {n}" for n in d.notes]


@pytest.mark.parametrize("source, underline", [
    ("heuristic h {\n    let a = sinn(1.0)\n    seek target\n}\n", "sinn"),
    ("heuristic h {\n    let a = self.poss\n    seek target\n}\n", "poss"),
    ("heuristic h {\n    let a = 1.0 + trget.x\n    seek target\n}\n", "trget"),
    ("heuristic h {\n    let if = 1.0\n    seek target\n}\n", "if"),
    ("heuristic h {\n    let a = vec(1.0, 2.0) + 1.0\n    seek target\n}\n", "vec(1.0, 2.0) + 1.0"),
    ("heuristic h {\n    seek norm(self.pos)\n}\n", "norm(self.pos)"),
    ("heuristic h {\n    let a = dist(reds, target)\n    seek target\n}\n", "reds"),
    ("heuristic h {\n\tlet a = sinn(1.0)\n    seek target\n}\n", "sinn"),  # a tab counts as one column
    ("heuristic h {\n    let a = 1 +\n    seek target\n}\n", "seek"),
])
def test_caret_marks_the_offending_text(source, underline):
    diags = diagnose(source, "bad.hdsl")
    assert len(diags) == 1, [d.header() for d in diags]
    assert underlined(source, diags[0]) == underline


def test_all_errors_of_a_file_are_reported_in_order():
    text = (ERRORS / "names.hdsl").read_text(encoding="utf-8")
    diags = diagnose(text, "names.hdsl")
    assert len(diags) == sum(e.kind == "E" for e in expectations(text)) >= 15
    assert [(d.span.line, d.span.col) for d in diags] == sorted((d.span.line, d.span.col) for d in diags)
    assert summary(diags, 1) == f"Found {len(diags)} errors in 1 file (checked 1 file)"


def test_an_error_does_not_cascade():
    """An ill-typed let is reported once; its uses are not reported again."""
    text = "heuristic h {\n    let a = vec(1.0, 2.0) + 1.0\n    let b = a * 2.0 + norm(a)\n    seek a + target\n}\n"
    diags = diagnose(text, "bad.hdsl")
    assert [d.span.line for d in diags] == [2]


def test_end_of_file_error_points_at_the_last_line():
    text = "heuristic h {\n    let a = 1.0\n    seek target\n\n# trailing comment\n"
    (d,) = diagnose(text, "bad.hdsl")
    assert (d.span.line, d.span.col) == (3, 16)
    assert "unexpected end of file; expected '}'" in d.message
    out = render(d, text).split("\n")
    assert out[1] == "        seek target" and out[2] == " " * 19 + "^"


def test_unclosed_program_before_another_is_located_in_it():
    text = "heuristic a {\n    seek target\n\nheuristic b {\n    let y = (2\n    seek target\n}\n"
    diags = diagnose(text, "bad.hdsl")
    assert [(d.span.line, d.span.col) for d in diags] == [(2, 16), (4, 1), (6, 5)]
    assert "end of program; expected '}'" in diags[0].message
