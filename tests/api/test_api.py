"""The public API (hdsl/api.py): cheap to import, documented, and the same front end as the CLI."""

from __future__ import annotations

import inspect
import subprocess
import sys

import pytest

import hdsl
from hdsl.dsl.diagnostics import DiagnosticError

GOOD = "heuristic towards_target {\n    seek target\n}\n"
BAD = "heuristic bad_one {\n    let q = nearst(allocated, self.pos)\n    seek q.pos\n}\n"


def test_import_hdsl_loads_neither_jax_nor_the_parser():
    code = "import sys, hdsl; print(sorted(m for m in ('jax', 'lark', 'numpy', 'pydantic') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_every_public_name_is_documented():
    for name in hdsl.api.__all__:
        obj = getattr(hdsl, name)
        assert inspect.getdoc(obj), name


def test_docs_api_md_is_current():
    from hdsl.docs_api import default_path, main, render

    assert main(["--check"]) == 0, "docs/api.md is stale: run python -m hdsl.docs_api"
    text = default_path().read_text(encoding="utf-8")
    for name in hdsl.api.__all__:
        assert f"### `hdsl.{name}`" in text
    assert render() == text


def test_load_returns_diagnostics_as_values(tmp_path):
    (tmp_path / "good.hdsl").write_text(GOOD)
    (tmp_path / "bad.hdsl").write_text(BAD)
    lib = hdsl.load(tmp_path)  # a directory: every .hdsl under it
    assert lib.names == ("towards_target",)
    assert not lib.ok and [d.code for d in lib.diagnostics] == ["unknown-builtin"]
    assert "did you mean 'nearest'?" in lib.report() and "Found 1 error in 1 file (checked 2 files)" in lib.report()
    with pytest.raises(DiagnosticError) as exc:
        lib.compile()
    assert isinstance(exc.value, hdsl.UserError)


def test_load_matches_hdslc_check(tmp_path, capsys):
    from hdsl.cli import main

    (tmp_path / "bad.hdsl").write_text(BAD)
    assert main(["check", str(tmp_path / "bad.hdsl")]) == 1
    err = capsys.readouterr().err
    assert hdsl.load([tmp_path / "bad.hdsl"]).report().strip() == err.strip()


def test_names_are_unique_across_files_and_the_library():
    lib = hdsl.load(sources=[("a.hdsl", GOOD), ("b.hdsl", GOOD.replace("towards_target", "chase"))], builtin=True)
    assert [d.code for d in lib.diagnostics] == ["redefinition"]
    assert "already defined in" in lib.diagnostics[0].message and lib.diagnostics[0].path == "b.hdsl"


def test_check_and_compile():
    assert hdsl.check(GOOD) == []
    assert [d.code for d in hdsl.check(BAD, "x.hdsl")] == ["unknown-builtin"]
    table = hdsl.compile(sources=[("t.hdsl", GOOD)])
    assert table.names == ("towards_target",) and table.kind == "heuristic"
    assert "def h_towards_target" in hdsl.source(table)
    assert hdsl.compile().names[:2] == ("straight", "chase")  # no input: the shipped library
    assert hdsl.compile(kind="attacker").names == ("sinusoid",)
    with pytest.raises(hdsl.UserError, match=r"no attacker programs to compile in the 1 file read \(t.hdsl\): "
                                             "they hold only defender heuristics") as caught:
        hdsl.compile(sources=[("t.hdsl", GOOD)], kind="attacker")
    assert ":1:1" not in str(caught.value)  # not pinned on the file's first line
    with pytest.raises(hdsl.UserError, match="kind must be 'heuristic' \\(defenders\\) or 'attacker', got 'defender'"):
        hdsl.compile(kind="defender")
    with pytest.raises(hdsl.UserError, match="kind must be"):
        hdsl.load(sources=[("t.hdsl", GOOD)]).compile("defender")


def test_user_errors_from_the_api():
    with pytest.raises(hdsl.UserError, match="ga.population"):
        hdsl.config("quick", overrides=["ga.population=1"])
    with pytest.raises(hdsl.UserError, match="no such attacker"):
        hdsl.attacker("nonexistent")
    with pytest.raises(hdsl.UserError, match="no allocation|need"):
        hdsl.allocate([[0.5]], reds=3, blues=1)
    cfg = hdsl.config("quick", overrides=["stage1.reds=[1,2]"])
    with pytest.raises(hdsl.UserError, match="outside the configured grid"):
        hdsl.evolve(cfg, "/nonexistent/never-written", cells=[(3, 1)])
