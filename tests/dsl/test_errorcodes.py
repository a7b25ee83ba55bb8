"""The error-code registry (dsl/errorcodes.py): every code a diagnostic can carry is declared, and documented."""

from __future__ import annotations

import ast
from pathlib import Path

from hdsl.dsl.errorcodes import CODES, PHASES

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("dsl", "compiler", "runtime", "hdsl")
# where the code argument sits in each diagnostic-making call
CODE_ARG = {"Diagnostic": 3, "error": 2, "_diag": 3}


def used_codes() -> dict[str, set[str]]:
    """Every string literal passed as a diagnostic's code anywhere in the packages."""
    found: dict[str, set[str]] = {}
    for pkg in PACKAGES:
        for f in (ROOT / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
                values = []
                if isinstance(node, ast.Call):
                    name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", None)
                    if name in CODE_ARG and len(node.args) > CODE_ARG[name]:
                        values.append(node.args[CODE_ARG[name]])
                    values += [kw.value for kw in node.keywords if kw.arg == "code"]
                elif isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "code" for t in node.targets):
                    values.append(node.value)
                for v in values:
                    if isinstance(v, ast.Constant) and isinstance(v.value, str):
                        found.setdefault(v.value, set()).add(str(f.relative_to(ROOT)))
    return found


def test_every_code_used_is_registered():
    used = used_codes()
    assert {"syntax", "unknown-builtin", "redefinition", "io", "llm-policy"} <= set(used)  # the scan sees them
    missing = {code: sorted(where) for code, where in used.items() if code not in CODES}
    assert not missing, f"diagnostic codes used but not declared in dsl/errorcodes.py: {missing}"


def test_every_registered_code_is_used():
    unused = set(CODES) - set(used_codes())
    assert not unused, f"declared in dsl/errorcodes.py but never emitted: {sorted(unused)}"


def test_registry_entries_are_well_formed():
    for c in CODES.values():
        assert c.phase in PHASES
        assert c.description and "\n" not in c.description and not c.description.endswith(".")


def test_the_diagnostics_of_the_error_corpus_carry_registered_codes():
    from hdsl.dsl.frontend import check_paths

    files = sorted((ROOT / "tests" / "data" / "dsl").rglob("*.hdsl"))
    assert files
    codes = {d.code for d in check_paths(files).diagnostics}
    assert codes and codes <= set(CODES), codes - set(CODES)


def test_docs_list_every_code():
    doc = (ROOT / "docs" / "language.md").read_text(encoding="utf-8")
    section = doc[doc.index("### Error codes"):]
    for c in CODES.values():
        assert f"| `{c.code}` | {c.phase} |" in section, c.code
