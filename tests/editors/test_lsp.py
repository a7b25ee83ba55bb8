"""End to end: start `hdslc lsp` as a subprocess and speak LSP to it over stdio."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hdsl.dsl.types import AGENT_FIELDS, SELF_FIELDS, VEC2_FIELDS

ROOT = Path(__file__).resolve().parents[2]
SERVER = [sys.executable, "-m", "hdsl", "lsp"]

BAD = """heuristic broken {
    param lead: float in 0.0..2.0 = 1.0

    let quarry = nearst(allocated, self.pos)
    let v = self.position
    seek 1.0
}
"""

GOOD = """# Lead pursuit.
heuristic lead_pursuit {
    param lead: float in 0.0..2.0 = 1.0

    let quarry = nearest(allocated, self.pos)
    let eta = dist(self.pos, quarry.pos) / max(self.max_speed, 1e-6)

    seek quarry.pos + quarry.vel * eta * lead
}
"""


def uri_of(path: Path) -> str:
    return path.resolve().as_uri()


def hdslc_check_json(path: Path) -> list[dict]:
    proc = subprocess.run([sys.executable, "-m", "hdsl", "check", "--json", str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode in (0, 1), proc.stderr
    return json.loads(proc.stdout)["diagnostics"]


def as_check(d: dict) -> dict:
    """An LSP diagnostic in `hdslc check --json`'s terms (ASCII text: columns are the same units)."""
    r = d["range"]
    return {
        "line": r["start"]["line"] + 1, "col": r["start"]["character"] + 1,
        "end_line": r["end"]["line"] + 1, "end_col": r["end"]["character"] + 1,
        "severity": {1: "error", 2: "warning", 3: "note"}[d["severity"]],
        "message": d["message"], "code": d["code"],
        "notes": [ri["message"] for ri in d.get("relatedInformation") or []],
    }


def open_and_wait(lsp, path: Path, text: str) -> list[dict]:
    uri = uri_of(path)
    lsp.open(uri, text)
    return lsp.diagnostics(uri, version=1)


# ------------------------------------------------------------------ lifecycle


def test_initialize_advertises_the_features(lsp):
    # the fixture initialized already; a second look at the capabilities through a fresh client
    from hdsl.lsp.client import LspClient

    with LspClient(SERVER, cwd=str(ROOT)) as c:
        caps = c.initialize(ROOT)["capabilities"]
    for key in ("hoverProvider", "definitionProvider", "referencesProvider", "documentSymbolProvider", "documentFormattingProvider"):
        assert caps[key] is True, key
    assert "." in caps["completionProvider"]["triggerCharacters"]
    assert caps["textDocumentSync"]["openClose"] is True


# ------------------------------------------------------------------ diagnostics


def test_misspelt_builtin_gives_the_diagnostic_hdslc_check_prints(lsp, tmp_path):
    path = tmp_path / "bad.hdsl"
    path.write_text(BAD)
    expected = hdslc_check_json(path)
    assert any(d["code"] == "unknown-builtin" and "nearst" in d["message"] for d in expected)
    got = open_and_wait(lsp, path, BAD)
    assert [as_check(d) for d in got] == [{k: v for k, v in e.items() if k != "path"} for e in expected]
    first = got[0]
    assert first["source"] == "hdslc"
    assert first["range"]["start"] == {"line": 3, "character": 17}
    assert [ri["message"] for ri in first["relatedInformation"]] == ["did you mean 'nearest'?", "see `hdslc builtins` for the list of builtins"]


@pytest.mark.parametrize("text", [
    "heuristic h {\n    let a = 1 +\n    let b = (2\n    seek vec(0, 0)\n}\n",  # several syntax errors, recovered per statement
    "heuristic h {\n    seek vec(0, 0)\n}\nheuristic h {\n    seek target\n}\n",  # a program defined twice
    "",  # an empty file
    "def f(x):\n    return x\n",  # Python
])
def test_diagnostics_are_those_of_hdslc_check(lsp, tmp_path, text):
    path = tmp_path / "case.hdsl"
    path.write_text(text)
    expected = hdslc_check_json(path)
    assert expected
    got = open_and_wait(lsp, path, text)
    assert [as_check(d) for d in got] == [{k: v for k, v in e.items() if k != "path"} for e in expected]


def test_unused_binding_is_a_warning_as_hdslc_check_prints_it(lsp, tmp_path):
    text = GOOD.replace("    seek quarry.pos", "    let spare = eta * 2.0\n    seek quarry.pos")
    path = tmp_path / "spare.hdsl"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "hdsl", "check", "--json", str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr  # a warning does not fail the check
    expected = json.loads(proc.stdout)["warnings"]
    assert [w["code"] for w in expected] == ["unused"] and "'spare'" in expected[0]["message"]
    got = open_and_wait(lsp, path, text)
    assert [d["severity"] for d in got] == [2]  # DiagnosticSeverity.Warning
    assert [as_check(d) for d in got] == [{k: v for k, v in e.items() if k != "path"} for e in expected]


def test_clean_file_has_no_diagnostics_and_edits_are_rechecked(lsp, tmp_path):
    path = tmp_path / "good.hdsl"
    uri = uri_of(path)
    assert open_and_wait(lsp, path, GOOD) == []
    lsp.change(uri, 2, text=GOOD.replace("max(", "mx("))
    diags = lsp.diagnostics(uri, version=2)
    assert [d["code"] for d in diags] == ["unknown-builtin"]
    # an incremental edit back: replace "mx" by "max"
    line = GOOD.split("\n").index("    let eta = dist(self.pos, quarry.pos) / max(self.max_speed, 1e-6)")
    col = "    let eta = dist(self.pos, quarry.pos) / ".__len__()
    lsp.change(uri, 3, edits=[{"range": {"start": {"line": line, "character": col}, "end": {"line": line, "character": col + 2}}, "text": "max"}])
    assert lsp.diagnostics(uri, version=3) == []


def test_rapid_edits_publish_the_last_version(lsp, tmp_path):
    path = tmp_path / "fast.hdsl"
    uri = uri_of(path)
    assert open_and_wait(lsp, path, GOOD) == []
    for v in range(2, 12):
        lsp.change(uri, v, text=GOOD.replace("lead", "lead" + "x" * v, 1) if v < 11 else GOOD.replace("nearest(", "nearst("))
    diags = lsp.diagnostics(uri, version=11)
    assert [d["code"] for d in diags] == ["unknown-builtin"]


def test_columns_are_utf16_units(lsp, tmp_path):
    # U+1F600 is two UTF-16 units; the parser's column counts it as one character
    text = "heuristic h {\n    seek \U0001F600 + vec(0, 0)\n}\n"
    path = tmp_path / "emoji.hdsl"
    path.write_bytes(text.encode("utf-8"))
    expected = hdslc_check_json(path)
    got = open_and_wait(lsp, path, text)
    assert len(got) == len(expected) == 1
    assert got[0]["message"] == expected[0]["message"]
    start, end = got[0]["range"]["start"], got[0]["range"]["end"]
    assert start == {"line": 1, "character": expected[0]["col"] - 1}
    assert end == {"line": 1, "character": start["character"] + 2}


def test_utf32_when_the_client_prefers_it(tmp_path):
    pytest.importorskip("pygls")
    from hdsl.lsp.client import LspClient

    text = "heuristic h {\n    seek \U0001F600 + vec(0, 0)\n}\n"
    with LspClient(SERVER, cwd=str(ROOT)) as c:
        assert c.initialize(ROOT, position_encodings=["utf-32", "utf-16"])["capabilities"]["positionEncoding"] == "utf-32"
        uri = uri_of(tmp_path / "e.hdsl")
        c.open(uri, text)
        d = c.diagnostics(uri, version=1)[0]
    assert d["range"]["end"]["character"] == d["range"]["start"]["character"] + 1


def test_closing_a_file_clears_its_diagnostics(lsp, tmp_path):
    path = tmp_path / "bad.hdsl"
    uri = uri_of(path)
    assert open_and_wait(lsp, path, BAD)
    lsp.notify("textDocument/didClose", {"textDocument": {"uri": uri}})
    assert lsp.diagnostics(uri) == []


# ------------------------------------------------------------------ requests


def position_of(text: str, needle: str, occurrence: int = 0, offset: int = 0) -> tuple[int, int]:
    at = -1
    for _ in range(occurrence + 1):
        at = text.index(needle, at + 1)
    at += offset
    line = text.count("\n", 0, at)
    return line, at - (text.rfind("\n", 0, at) + 1)


@pytest.fixture
def good(lsp, tmp_path):
    path = tmp_path / "good.hdsl"
    assert open_and_wait(lsp, path, GOOD) == []
    return lsp, uri_of(path)


def hover_text(lsp, uri, text, needle, occurrence=0, offset=1) -> str:
    line, col = position_of(text, needle, occurrence, offset)
    h = lsp.at("textDocument/hover", uri, line, col)
    assert h is not None, needle
    assert h["contents"]["kind"] == "markdown"
    return h["contents"]["value"]


def test_hover(good):
    lsp, uri = good
    nearest = hover_text(lsp, uri, GOOD, "nearest(")
    assert "nearest(set: agent set, p: vec2) -> agent" in nearest and "the member of set nearest to point p" in nearest
    assert "null agent" in nearest  # the documented edge case
    eta = hover_text(lsp, uri, GOOD, "eta", 1)
    assert "(let) **eta**: `float`" in eta and "let eta = dist(self.pos, quarry.pos) / max(self.max_speed, 1e-6)" in eta
    lead = hover_text(lsp, uri, GOOD, "lead\n")
    assert "(param) **lead**: `float`" in lead and "param lead: float in 0.0..2.0 = 1.0" in lead
    assert "(observation) **allocated**: `agent set`" in hover_text(lsp, uri, GOOD, "allocated")
    assert "(field of self) **max_speed**: `float` — the agent's top speed" in hover_text(lsp, uri, GOOD, "max_speed")
    assert "(field of agent) **vel**: `vec2`" in hover_text(lsp, uri, GOOD, "vel")
    assert "(keyword) **seek**" in hover_text(lsp, uri, GOOD, "seek")
    line, col = position_of(GOOD, "# Lead", 0, 3)
    assert lsp.at("textDocument/hover", uri, line, col) is None  # a comment
    h = lsp.at("textDocument/hover", uri, *position_of(GOOD, "nearest(", 0, 2))
    line, col = position_of(GOOD, "nearest(")
    assert h["range"] == {"start": {"line": line, "character": col}, "end": {"line": line, "character": col + 7}}


def completion_labels(lsp, uri, line, col) -> list[str]:
    res = lsp.at("textDocument/completion", uri, line, col)
    items = res["items"] if isinstance(res, dict) else res
    return [i["label"] for i in items]


def test_complete_after_self_dot(good):
    lsp, uri = good
    text = GOOD.replace("seek quarry.pos + quarry.vel * eta * lead", "seek self.")
    lsp.change(uri, 2, text=text)
    assert lsp.diagnostics(uri, version=2)  # the half-typed line does not parse
    line, col = position_of(text, "seek self.", 0, len("seek self."))
    labels = completion_labels(lsp, uri, line, col)
    assert sorted(labels) == sorted(SELF_FIELDS)
    # a field of a let whose type the checker inferred (from the last clean version): an agent
    text3 = text.replace("seek self.", "seek quarry.p")
    lsp.change(uri, 3, text=text3)
    line, col = position_of(text3, "seek quarry.p", 0, len("seek quarry.p"))
    assert sorted(completion_labels(lsp, uri, line, col)) == sorted(AGENT_FIELDS)
    # a field of a field: vec2
    text4 = text.replace("seek self.", "seek self.pos.")
    lsp.change(uri, 4, text=text4)
    line, col = position_of(text4, "seek self.pos.", 0, len("seek self.pos."))
    assert sorted(completion_labels(lsp, uri, line, col)) == sorted(VEC2_FIELDS)


def test_complete_names_in_scope(good):
    lsp, uri = good
    line, col = position_of(GOOD, "seek quarry", 0, len("seek q"))
    labels = completion_labels(lsp, uri, line, col)
    for name in ("nearest", "intercept", "allocated", "reds", "self", "lead", "quarry", "eta", "if", "pi"):
        assert name in labels, name
    assert "blues" not in labels  # an attacker's observation
    assert "it" not in labels and len(labels) == len(set(labels))  # not in a per-element argument; `float` once
    # at the first let, later lets are not in scope yet
    line, col = position_of(GOOD, "nearest(allocated")
    labels = completion_labels(lsp, uri, line, col)
    assert "lead" in labels and "eta" not in labels


def test_go_to_definition_and_references(good):
    lsp, uri = good
    line, col = position_of(GOOD, "quarry.vel")
    loc = lsp.at("textDocument/definition", uri, line, col + 1)
    dl, dc = position_of(GOOD, "quarry = ")
    assert loc == {"uri": uri, "range": {"start": {"line": dl, "character": dc}, "end": {"line": dl, "character": dc + 6}}}
    refs = lsp.at("textDocument/references", uri, line, col, context={"includeDeclaration": True})
    starts = sorted((r["range"]["start"]["line"], r["range"]["start"]["character"]) for r in refs)
    assert starts == sorted(position_of(GOOD, "quarry", k) for k in range(4))
    refs = lsp.at("textDocument/references", uri, line, col, context={"includeDeclaration": False})
    assert len(refs) == 3
    # a param, from its use
    loc = lsp.at("textDocument/definition", uri, *position_of(GOOD, "lead\n"))
    assert loc["range"]["start"] == dict(zip(("line", "character"), position_of(GOOD, "lead:")))
    # a builtin or a field has no definition in the file
    assert lsp.at("textDocument/definition", uri, *position_of(GOOD, "nearest(")) is None
    assert lsp.at("textDocument/definition", uri, *position_of(GOOD, "max_speed")) is None


def test_format_document_is_hdslc_fmt(lsp, tmp_path):
    messy = "heuristic   lead_pursuit{param lead:float in 0.0..2.0=1.0\n  let quarry=nearest(allocated,self.pos)  # who\n seek (quarry.pos)+quarry.vel*lead}"
    path = tmp_path / "messy.hdsl"
    path.write_text(messy)
    fmt = subprocess.run([sys.executable, "-m", "hdsl", "fmt", str(path)], capture_output=True, text=True, timeout=120)
    assert fmt.returncode == 0, fmt.stderr
    uri = uri_of(path)
    lsp.open(uri, messy)
    edits = lsp.request("textDocument/formatting", {"textDocument": {"uri": uri}, "options": {"tabSize": 4, "insertSpaces": True}})
    assert len(edits) == 1
    assert edits[0]["range"]["start"] == {"line": 0, "character": 0}
    assert edits[0]["range"]["end"] == {"line": 2, "character": len(messy.split("\n")[2])}
    assert edits[0]["newText"] == fmt.stdout
    # formatted text needs no edits; text that does not parse gets none (its diagnostics say why)
    lsp.change(uri, 2, text=fmt.stdout)
    assert lsp.request("textDocument/formatting", {"textDocument": {"uri": uri}, "options": {"tabSize": 4, "insertSpaces": True}}) == []
    lsp.change(uri, 3, text="heuristic h { seek }")
    assert lsp.request("textDocument/formatting", {"textDocument": {"uri": uri}, "options": {"tabSize": 4, "insertSpaces": True}}) is None


def test_document_outline(good):
    lsp, uri = good
    syms = lsp.request("textDocument/documentSymbol", {"textDocument": {"uri": uri}})
    assert [s["name"] for s in syms] == ["lead_pursuit"]
    prog = syms[0]
    assert prog["detail"] == "heuristic"
    assert [(c["name"], c["detail"]) for c in prog["children"]] == [
        ("lead", "param: float"), ("quarry", "let: agent"), ("eta", "let: float"), ("seek", "output")]
    assert prog["range"]["start"] == {"line": 1, "character": 0}
    assert prog["range"]["end"] == {"line": 8, "character": 1}


# ------------------------------------------------------------------ hostile input


def _nested(n: int) -> str:
    return "heuristic h {\n    let x = " + "(" * n + "1" + ")" * n + "\n    seek vec(x, x)\n}\n"


HOSTILE = {
    "one_megabyte": ("heuristic h {\n" + "    let a = 1 + 2  # padding\n" * 40000 + "    seek vec(0, 0)\n}\n", "too-large"),
    "nested_parens": (_nested(10_000), "too-deep"),
    "binary": ("\x00\x01\x02\xff\ufffd\x7f\x1b[31m" + "".join(chr(c) for c in range(0, 0x800, 7)) + "\udcff" * 3, "syntax"),
    "long_line": ("heuristic h {\n    let x = " + "a" * 300_000 + "(\n    seek target\n}\n", "syntax"),
    "long_operator_chain": ("heuristic h {\n    let x = " + " + ".join(["1"] * 30_000) + "\n    seek vec(x, x)\n}\n", "too-deep"),
}


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_hostile_input_is_a_diagnostic_in_bounded_time(lsp, tmp_path, name):
    text, code = HOSTILE[name]
    uri = uri_of(tmp_path / f"{name}.hdsl")
    t0 = time.monotonic()
    lsp.open(uri, text)
    diags = lsp.diagnostics(uri, version=1, timeout=30)
    assert code in [d["code"] for d in diags], diags[:3]
    # the server still answers every request on that document, at the end of its longest line
    lines = text.split("\n")
    line = max(range(len(lines)), key=lambda i: len(lines[i]))
    col = sum(2 if ord(c) > 0xFFFF else 1 for c in lines[line])  # UTF-16 units
    lsp.at("textDocument/hover", uri, line, col - 1)
    lsp.at("textDocument/completion", uri, line, col)
    lsp.at("textDocument/definition", uri, line, col // 2)
    lsp.at("textDocument/references", uri, line, col // 2, context={"includeDeclaration": True})
    lsp.request("textDocument/documentSymbol", {"textDocument": {"uri": uri}})
    assert lsp.request("textDocument/formatting", {"textDocument": {"uri": uri}, "options": {"tabSize": 4, "insertSpaces": True}}) is None
    assert time.monotonic() - t0 < 30, "a correctness bound: hostile input must not hang the server"
    # and keeps working on a normal file afterwards
    good = uri_of(tmp_path / "after.hdsl")
    lsp.open(good, GOOD)
    assert lsp.diagnostics(good, version=1) == []


# ------------------------------------------------------------------ the command


def test_without_pygls_hdslc_lsp_says_how_to_install_it():
    code = "import sys; sys.modules['pygls'] = None; from hdsl.cli import main; sys.exit(main(['lsp']))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2
    assert "pip install 'hdsl[lsp]'" in proc.stderr
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_lsp_help():
    proc = subprocess.run([sys.executable, "-m", "hdsl", "lsp", "--help"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and "language server" in proc.stdout


def test_the_server_does_not_import_jax(tmp_path):
    pytest.importorskip("pygls")
    code = (
        "import sys\n"
        "from hdsl.lsp.server import make_server\n"
        "from hdsl.lsp import analysis\n"
        f"r = analysis.check_text(open({str(ROOT / 'heuristics' / 'chase.hdsl')!r}).read(), 'chase.hdsl')\n"
        "assert r.diagnostics == [] and r.binding_types\n"
        "make_server()\n"
        "print(sorted(m for m in sys.modules if m == 'jax' or m.startswith('jax.')))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_server_answers_while_a_large_file_is_checked(lsp, tmp_path):
    # just under the 1 MB limit and valid: the parse takes seconds; it runs off the event loop
    big = "heuristic h {\n" + "".join(f"    let a{i} = {i} + 2.5\n" for i in range(34_000)) + "    seek vec(0, 0)\n}\n"
    assert 900_000 < len(big) < 1_000_000
    big_uri = uri_of(tmp_path / "big.hdsl")
    small = tmp_path / "small.hdsl"
    lsp.open(big_uri, big)
    lsp.open(uri_of(small), GOOD)
    t0 = time.monotonic()
    h = lsp.request("textDocument/hover", {"textDocument": {"uri": uri_of(small)}, "position": dict(zip(("line", "character"), position_of(GOOD, "nearest(")))}, timeout=20)
    assert "nearest(set: agent set" in h["contents"]["value"]
    assert time.monotonic() - t0 < 20, "a correctness bound: requests are not stuck behind a check"
    diags = lsp.diagnostics(big_uri, version=1, timeout=120)
    assert len(diags) == 34_000 and {(d["severity"], d["code"]) for d in diags} == {(2, "unused")}  # no error: each let only warned of
    assert lsp.diagnostics(uri_of(small), version=1, timeout=120) == []
    syms = lsp.request("textDocument/documentSymbol", {"textDocument": {"uri": big_uri}}, timeout=60)
    assert len(syms[0]["children"]) == 34_001
