"""Every example runs on its own and exits 0, writing only where it is told."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SCRIPTS = sorted(EXAMPLES.glob("[0-9][0-9]_*.py"))


def test_there_are_examples_and_the_readme_lists_each():
    assert len(SCRIPTS) >= 7
    readme = (EXAMPLES / "README.md").read_text(encoding="utf-8")
    for script in SCRIPTS:
        assert f"`{script.name}`" in readme, script.name


@pytest.mark.parametrize("script", SCRIPTS, ids=[s.stem for s in SCRIPTS])
def test_example_opens_with_a_titled_docstring(script):
    doc = ast.get_docstring(ast.parse(script.read_text(encoding="utf-8")))
    assert doc, script.name
    title = doc.splitlines()[0]
    assert title.startswith(script.name[:2] + " — ") and len(title) > 10, title
    assert f"python examples/{script.name}" in doc


@pytest.mark.parametrize("script", SCRIPTS, ids=[s.stem for s in SCRIPTS])
def test_example_runs(script, tmp_path):
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, str(script), str(out)], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, f"{script.name} failed:\n{p.stdout}\n{p.stderr}"
    assert p.stdout.strip(), "an example says what it did"
    assert "Traceback" not in p.stderr
    assert {x.name for x in tmp_path.iterdir()} <= {"out"}, "wrote outside the directory it was given"
    for phrase in SAYS.get(script.stem, ()):
        assert phrase in p.stdout, f"{script.name} no longer says {phrase!r}"


#: What an example must say so its numbers are not misread.
SAYS = {
    # P(2, 3) is the held-out rate smoothed, not a second measurement; a generation's best is on its own episodes
    "04_ga_one_cell": ["smoothed as", "(on this generation's own"],
}
