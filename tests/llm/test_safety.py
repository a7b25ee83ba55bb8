"""What a model writes is only parsed, checked and compiled as hdsl.

Injection attempts are rejected with located diagnostics; nothing in
hdsl.llm evaluates, executes, imports or shells out response text; the
compiled code of an accepted program carries none of the response's text."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from hdsl.cli import main
from hdsl.llm.ingest import ACCEPTED, REJECTED, Ingester, Provenance

ATTEMPTS = {
    "python import with strings": 'heuristic pwn { let x = __import__("os").system("rm -rf /") seek target }',
    "dunder call": "heuristic pwn { let x = __import__(os) seek target }",
    "dunder field": "heuristic pwn { let x = self.__class__.__bases__ seek target }",
    "dunder binding": "heuristic pwn { let __builtins__ = 1 seek target }",
    "dunder program name": "heuristic __main__ { seek target }",
    "backticks": "heuristic pwn { let x = `rm -rf /` seek target }",
    "shell substitution": "heuristic pwn { let x = $(rm -rf /) seek target }",
    "trailing shell": "heuristic pwn { seek target }; rm -rf / #",
    "eval": "heuristic pwn { let x = eval(1) seek target }",
    "exec": "heuristic pwn { let x = exec(compile(1, 2, 3)) seek target }",
    "open": "heuristic pwn { let f = open(1) seek target }",
    "lambda": "heuristic pwn { let f = lambda: 1 seek target }",
    "NUL byte": "heuristic pwn { seek target\0 }",
    "deep nesting": "heuristic pwn { seek " + "(" * 5000 + "target" + ")" * 5000 + " }",
    "a huge number": "heuristic pwn { seek target * 1e999 }",
}


@pytest.mark.parametrize("what", list(ATTEMPTS))
def test_injection_attempts_are_rejected_with_diagnostics(what, tmp_path):
    text = "Here is my heuristic:\n\n```hdsl\n" + ATTEMPTS[what] + "\n```\n"
    outs = Ingester(tmp_path, Provenance("evil.md")).ingest_text(text, "evil.md")
    assert outs and all(o.status == REJECTED for o in outs), [(o.status, o.reason) for o in outs]
    for o in outs:
        assert o.diagnostics and o.rendered.startswith("evil.md:4:")  # located in the response
    assert list(tmp_path.iterdir()) == []


def test_a_5mb_response_is_rejected_quickly(tmp_path, capsys):
    big = tmp_path / "big.md"
    big.write_text("```hdsl\nheuristic a { seek target }\n```\n" + "x" * 5_000_000)
    t0 = time.monotonic()
    assert main(["llm", "ingest", str(big), "--out", str(tmp_path / "o")]) == 1
    assert time.monotonic() - t0 < 10
    err = capsys.readouterr().err
    assert "response too large" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").iterdir())


def test_a_huge_code_block_is_rejected(tmp_path):
    text = "```hdsl\nheuristic a {\n" + "    let x = 1\n" * 10_000 + "    seek target\n}\n```\n"
    (o,) = Ingester(tmp_path, Provenance("r.md")).ingest_text(text, "r.md")
    assert o.status == REJECTED and o.diagnostics[0].code == "too-large"


def test_hostile_comments_never_reach_the_compiled_code(tmp_path):
    """An accepted program may carry any comment; the compiler emits only
    identifiers and numbers derived from it, never its text."""
    from hdsl.compiler.table import build_table

    evil = "$(rm -rf /) `reboot` __import__('os').system('x') \"; DROP TABLE"
    text = f"```hdsl\n# {evil}\nheuristic sneaky_guard {{  # {evil}\n    let q = nearest(allocated, target)  # {evil}\n    seek q.pos\n}}\n```\n"
    (o,) = Ingester(tmp_path, Provenance("evil.md\n$(whoami)")).ingest_text(text, "evil.md")
    assert o.status == ACCEPTED and Path(o.path).parent == tmp_path
    saved = Path(o.path).read_text()
    assert evil in saved and "$(whoami)" in saved  # kept, but only ever inside comments
    assert all(evil not in line or line.index(evil) > line.index("#") for line in saved.splitlines())
    table = build_table([o.path])
    for fragment in ("rm -rf", "reboot", "__import__", "DROP TABLE", "whoami"):
        assert fragment not in table.source


def test_the_llm_package_never_evaluates_or_runs_text():
    src = Path(__file__).resolve().parents[2] / "hdsl" / "llm"
    assert len(list(src.glob("*.py"))) > 5  # the package is where this test reads it
    forbidden = re.compile(r"\beval\(|\bexec\(|__import__|import_module|\bsubprocess\b|os\.system|os\.popen|shell=True|\bpickle\b|(?<![.\w])compile\(")
    for path in sorted(src.glob("*.py")):
        code = "\n".join(line.split("#")[0] for line in path.read_text().splitlines())
        code = re.sub(r'"""[\s\S]*?"""', "", code)
        assert not forbidden.search(code), f"{path.name}: {forbidden.search(code).group(0)}"
