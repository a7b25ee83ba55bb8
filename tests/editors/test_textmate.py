"""The VS Code extension: its TextMate grammar is generated from the parser's and
the op table's word lists (and cannot drift), and VS Code's own tokeniser
(vscode-textmate + vscode-oniguruma, run by node) gives every keyword, builtin,
field, number and comment of the shipped heuristics its scope.

The node packages are pinned in tests/editors/node/package-lock.json; CI installs
them (`npm ci --prefix tests/editors/node`, in .ci/run). Without node or them the
tests that run the tokeniser are skipped, and under CI=true they fail (ci_tool,
tests/conftest.py)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from hdsl.dsl.highlight import KEYWORD_ROLES, textmate_json
from hdsl.dsl.ops import OPS
from hdsl.dsl.parser import _KEYWORDS, _parser, grammar_text
from hdsl.dsl.types import CONSTANTS, OBSERVATIONS
from hdsl.lsp.analysis import to_units

ROOT = Path(__file__).resolve().parents[2]
EXT = ROOT / "editors" / "vscode"
GRAMMAR = EXT / "syntaxes" / "hdsl.tmLanguage.json"
NODE_DIR = Path(__file__).resolve().parent / "node"


def shipped() -> list[Path]:
    return sorted((ROOT / "heuristics").glob("*.hdsl")) + sorted((ROOT / "heuristics" / "attackers").glob("*.hdsl"))


# ------------------------------------------------------------------ no drift


def test_shipped_grammar_is_the_generated_one():
    assert GRAMMAR.read_text(encoding="utf-8") == textmate_json(), (
        "editors/vscode/syntaxes/hdsl.tmLanguage.json is stale: regenerate it with\n"
        "  python -m hdsl.dsl.highlight textmate > editors/vscode/syntaxes/hdsl.tmLanguage.json")


def test_keyword_lists_agree_with_the_lark_grammar():
    # the NAME terminal of grammar.lark reserves the keywords; the parser's list and the highlighters' must match it
    m = re.search(r"^NAME: /\(\?!\(([^)]*)\)\\b\)", grammar_text(), re.M)
    assert m, "cannot find the reserved words in grammar.lark's NAME terminal"
    reserved = set(m.group(1).split("|"))
    assert reserved == set(_KEYWORDS)
    assert {w for ws in KEYWORD_ROLES.values() for w in ws} == reserved


def test_the_grammar_names_every_builtin_and_keyword():
    text = GRAMMAR.read_text(encoding="utf-8")
    for word in list(OPS) + sorted(_KEYWORDS):
        assert re.search(r"[|(:]" + re.escape(word) + r"[|)]", text), word


def test_extension_manifest():
    pkg = json.loads((EXT / "package.json").read_text())
    (lang,) = pkg["contributes"]["languages"]
    assert lang["id"] == "hdsl" and lang["extensions"] == [".hdsl"]
    (gram,) = pkg["contributes"]["grammars"]
    assert gram["scopeName"] == "source.hdsl" and (EXT / gram["path"]).resolve() == GRAMMAR
    conf = json.loads((EXT / lang["configuration"]).read_text())
    assert conf["comments"]["lineComment"] == "#"
    assert ["{", "}"] in conf["brackets"] and ["(", ")"] in conf["brackets"]
    assert "vscode-languageclient" in pkg["dependencies"]
    lock = json.loads((EXT / "package-lock.json").read_text())
    assert lock["packages"][""]["dependencies"] == pkg["dependencies"]  # the lock file is this manifest's
    client = (EXT / pkg["main"]).read_text()
    assert '"hdslc"' in client and '["lsp"]' in client and pkg["contributes"]["configuration"]["properties"]["hdsl.server.args"]["default"] == ["lsp"]


# ------------------------------------------------------------------ VS Code's tokeniser


def expected_scopes(text: str) -> list[tuple[int, int, int, str, str]]:
    """(line, start, end, what, scope prefix) for each keyword, builtin, field, observation,
    number and comment, found by the parser's own lexer (columns in UTF-16 units)."""
    role_scope = {
        "program": "storage.type.program", "declaration": "storage.type.declaration", "output": "keyword.control.output",
        "conditional": "keyword.control.conditional", "word_operator": "keyword.operator.logical", "type": "storage.type.primitive",
        "range": "keyword.other.range", "boolean": "constant.language.boolean",
    }
    role_of = {w: role for role, ws in KEYWORD_ROLES.items() for w in ws}
    observations = {n for kind in OBSERVATIONS.values() for n in kind} - {"self"}
    lines = text.split("\n")
    out = []
    toks = list(_parser().lex(text))
    for k, tok in enumerate(toks):
        s = str(tok)
        line = tok.line - 1
        a = to_units(lines[line], tok.column - 1, "utf-16")
        b = to_units(lines[line], tok.column - 1 + len(s), "utf-16")
        prev = str(toks[k - 1]) if k else ""
        nxt = str(toks[k + 1]) if k + 1 < len(toks) else ""
        if s in _KEYWORDS:
            scope = "support.function.builtin" if s == "float" and nxt == "(" else role_scope[role_of[s]]
            out.append((line, a, b, f"keyword {s}", scope))
        elif tok.type == "NUMBER":
            out.append((line, a, b, f"number {s}", "constant.numeric"))
        elif tok.type == "NAME" and prev == ".":
            out.append((line, a, b, f"field {s}", "support.variable.property"))
        elif tok.type == "NAME" and s in OPS:
            out.append((line, a, b, f"builtin {s}", "support.function.builtin"))
        elif tok.type == "NAME" and s in observations:
            out.append((line, a, b, f"observation {s}", "support.variable.observation"))
        elif tok.type == "NAME" and s in ("self", "it"):
            out.append((line, a, b, f"variable {s}", "variable.language"))
        elif tok.type == "NAME" and s in CONSTANTS:
            out.append((line, a, b, f"constant {s}", "constant.language"))
    for m in re.finditer(r"#[^\n]*", text):  # hdsl has no strings: every '#' starts a comment
        line = text.count("\n", 0, m.start())
        col = m.start() - (text.rfind("\n", 0, m.start()) + 1)
        out.append((line, to_units(lines[line], col, "utf-16"), to_units(lines[line], col + len(m.group()), "utf-16"), "comment", "comment.line"))
    return out


@pytest.fixture(scope="module")
def node_tokens(ci_tool):
    node = shutil.which("node")
    ci_tool("node", node is not None, "your system's nodejs and npm packages")
    ci_tool("the TextMate test's node packages", (NODE_DIR / "node_modules" / "vscode-textmate").is_dir(),
            "npm ci --prefix tests/editors/node")
    files = [str(p) for p in shipped()]
    proc = subprocess.run([node, str(NODE_DIR / "tokenize.mjs"), str(GRAMMAR), *files], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_every_shipped_heuristic_gets_its_scopes(node_tokens):
    missing = []
    counted = {"keyword": 0, "builtin": 0, "field": 0, "number": 0, "comment": 0}
    for path in shipped():
        text = path.read_text(encoding="utf-8")
        lines = node_tokens[str(path)]
        assert len(lines) == len(text.split("\n"))
        for line, a, b, what, scope in expected_scopes(text):
            covering = [t for t in lines[line] if t["start"] < b and t["end"] > a]
            ok = covering and all(any(s.startswith(scope + ".") or s == scope for s in t["scopes"]) for t in covering)
            if not ok:
                missing.append(f"{path.name}:{line + 1}:{a + 1}: {what}: want {scope}, got {[t['scopes'] for t in covering]}")
            counted[what.split()[0]] = counted.get(what.split()[0], 0) + 1
    assert not missing, "\n".join(missing[:20])
    assert all(n > 0 for n in counted.values()), counted  # the shipped library exercises each kind


def test_tokeniser_sees_a_misspelt_builtin_as_a_plain_name(tmp_path, node_tokens):
    # the grammar is not a catch-all: a name that is not a builtin is not coloured as one
    node = shutil.which("node")
    f = tmp_path / "x.hdsl"
    f.write_text("heuristic h {\n    let q = nearst(reds, self.pos)\n    seek q.pos\n}\n")
    proc = subprocess.run([node, str(NODE_DIR / "tokenize.mjs"), str(GRAMMAR), str(f)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    line = json.loads(proc.stdout)[str(f)][1]
    (tok,) = [t for t in line if t["start"] == 12]
    assert "support.function.builtin.hdsl" not in tok["scopes"] and "variable.other.hdsl" in tok["scopes"]
