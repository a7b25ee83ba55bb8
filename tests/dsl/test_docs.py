"""docs/language.md: its generated reference is fresh, complete, and its examples are true."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from hdsl.dsl import reference_doc as R
from hdsl.dsl.checker import check_source
from hdsl.dsl.diagnostics import render
from hdsl.dsl.ops import BINARY_SIGS, OPS, UNARY_SIGS
from hdsl.dsl.types import OBSERVATIONS, SELF_FIELDS

DOC = Path(__file__).resolve().parents[2] / "docs" / "language.md"


@pytest.fixture(scope="module")
def doc() -> str:
    return DOC.read_text(encoding="utf-8")


def test_generated_reference_is_fresh(doc):
    assert R.splice(doc) == doc, "docs/language.md is stale: run python -m hdsl.dsl.reference_doc --write docs/language.md"


def test_generated_reference_covers_the_tables():
    md = R.render_builtins_markdown()
    for op in OPS.values():
        for sig in op.signature_text().split(" | "):
            assert f"`{sig}`" in md, sig
        assert op.doc.replace("|", "\\|") in md
        if op.edge:
            assert op.edge.replace("|", "\\|") in md
    for sym in list(BINARY_SIGS) + list(UNARY_SIGS):
        assert f"| `{sym}" in md
    for values in OBSERVATIONS.values():
        for name in values:
            assert f"| `{name}` |" in md
    for name in SELF_FIELDS:
        assert f"| `{name}` |" in md


def test_splice_replaces_only_between_the_markers():
    doc = f"intro\n{R.BEGIN}\nold stuff\n{R.END}\noutro\n"
    out = R.splice(doc, "NEW\n")
    assert out == f"intro\n{R.BEGIN}\nNEW\n{R.END}\noutro\n"
    assert R.splice(out, "NEW\n") == out
    assert R.generated_part(out) == "NEW\n"
    with pytest.raises(ValueError):
        R.splice("no markers here")


def test_script_mode_writes_and_checks(tmp_path):
    stale = tmp_path / "language.md"
    stale.write_text(f"# doc\n\n{R.BEGIN}\nold\n{R.END}\n", encoding="utf-8")
    run = lambda *a: subprocess.run([sys.executable, "-m", "hdsl.dsl.reference_doc", *a], capture_output=True, text=True)  # noqa: E731
    assert run("--check", str(stale)).returncode == 1
    assert run("--write", str(stale)).returncode == 0
    assert run("--check", str(stale)).returncode == 0
    assert R.generated_part(stale.read_text(encoding="utf-8")) == R.render_builtins_markdown()
    assert run("--check", str(tmp_path / "missing.md")).returncode == 2
    printed = run()
    assert printed.returncode == 0 and printed.stdout == R.render_builtins_markdown()


def test_reference_doc_does_not_import_jax():
    code = "import sys, hdsl.dsl.reference_doc as r; r.render_builtins_markdown(); print('jax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def _code_blocks(doc: str) -> list[str]:
    return re.findall(r"```\n(.*?)```", doc, re.S)


def test_example_programs_in_the_doc_check_clean(doc):
    programs = [b for b in _code_blocks(doc) if re.match(r"(#[^\n]*\n)*(heuristic|attacker) [a-z_]+ \{", b) and "poss" not in b]
    assert len(programs) >= 2
    for block in programs:
        checked, diags = check_source(block, "doc.hdsl")
        assert not diags, [d.header() for d in diags] + [block]


def test_the_error_example_is_what_the_checker_says(doc):
    blocks = _code_blocks(doc)
    i = next(i for i, b in enumerate(blocks) if "self.poss" in b and b.startswith("heuristic"))
    source, shown = blocks[i], blocks[i + 1]
    _, diags = check_source(source, "circle.hdsl")
    assert "\n".join(render(d, source) for d in diags) + "\n" == shown


def test_keywords_listed_in_the_doc_are_the_grammars(doc):
    from hdsl.dsl.parser import _KEYWORDS

    block = doc.split("The keywords are reserved", 1)[1].split("Neither", 1)[0]
    assert set(block.split()) & _KEYWORDS == _KEYWORDS
