"""The hdslc entry point: exit codes, no tracebacks, and the installed console script."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from hdsl.cli import main

GOOD = """heuristic ok {
    param pick: int in 0..4 = 0

    let q = rank(allocated, pick, dist(self.pos, it.pos))

    seek q.pos
}
"""
BAD = """heuristic broken {
    let q = nearst(allocated, self.pos)
    let v = self.position
    seek 1.0
}
"""


@pytest.fixture
def files(tmp_path):
    (tmp_path / "good.hdsl").write_text(GOOD)
    (tmp_path / "bad.hdsl").write_text(BAD)
    return tmp_path


def test_check_good_is_clean(files, capsys):
    assert main(["check", str(files / "good.hdsl")]) == 0
    assert "Success" in capsys.readouterr().out


def test_check_reports_every_error_with_location(files, capsys):
    assert main(["check", str(files / "bad.hdsl")]) == 1
    err = capsys.readouterr().err
    assert f"{files / 'bad.hdsl'}:2:13: error: unknown builtin 'nearst'  [unknown-builtin]" in err
    assert "did you mean 'nearest'?" in err
    assert "self has no field 'position'" in err and "did you mean 'pos'?" in err
    assert "seek needs a point (vec2), got float" in err
    assert "Found 3 errors in 1 file" in err
    assert "Traceback" not in err


def test_a_misspelt_set_builtin_is_one_error(tmp_path, capsys):
    # its per-element argument's `it` is not reported a second time: one mistake, one error
    f = tmp_path / "typo.hdsl"
    f.write_text("heuristic typo {\n    let q = argmn(reds, dist(it.pos, self.pos))\n    seek q.pos\n}\n")
    assert main(["check", str(f)]) == 1
    err = capsys.readouterr().err
    assert f"{f}:2:13: error: unknown builtin 'argmn'  [unknown-builtin]" in err and "did you mean 'argmin'?" in err
    assert "'it' is only defined" not in err and "Found 1 error in 1 file" in err


def test_check_json(files, capsys):
    assert main(["check", "--json", str(files / "bad.hdsl")]) == 1
    data = json.loads(capsys.readouterr().out)
    assert {d["code"] for d in data["diagnostics"]} >= {"unknown-builtin", "type"}


def test_check_warns_of_unused_bindings_and_strict_fails_on_them(tmp_path, capsys):
    f = tmp_path / "spare.hdsl"
    f.write_text(GOOD.replace("    seek q.pos", "    let spare = q.pos * 2.0\n    seek q.pos"))
    assert main(["check", str(f)]) == 0
    err, out = capsys.readouterr()[::-1]
    assert f"{f}:6:9: warning: let 'spare' is never used  [unused]" in err
    assert "Success: no errors in 1 file, 1 warning" in out
    assert main(["check", "--strict", str(f)]) == 1
    assert "no errors in 1 file, 1 warning" in capsys.readouterr().err
    assert main(["check", "-q", str(f)]) == 0
    assert capsys.readouterr().err == ""  # -q prints only errors
    assert main(["check", "--json", str(f)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["diagnostics"] == [] and [w["code"] for w in data["warnings"]] == ["unused"]
    assert main(["compile", str(f), "-o", str(tmp_path / "spare.py")]) == 0  # a warning never stops a build


@pytest.mark.parametrize("argv", [["frobnicate"], ["check", "/no/such/file.hdsl"], ["check"], ["compile", "--nonsense"], ["fmt", "--check", "--write", "x"]])
def test_usage_errors_exit_2(argv, capsys):
    assert main(argv) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_fmt_check_and_write(files, capsys, tmp_path):
    messy = tmp_path / "messy.hdsl"
    messy.write_text("heuristic m {  let a=1+2   seek vec(a,a) }")
    assert main(["fmt", "--check", str(messy)]) == 1
    assert main(["fmt", "--write", str(messy)]) == 0
    assert main(["fmt", "--check", str(messy)]) == 0
    assert "let a = 1 + 2" in messy.read_text()


def test_compile_writes_a_module(files, tmp_path, capsys):
    out = tmp_path / "t.py"
    assert main(["compile", str(files / "good.hdsl"), "-o", str(out), "--certify", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["programs"][0]["name"] == "ok"
    assert all(c["ok"] for c in data["certificates"])
    assert "def h_ok(obs, ig, fg, key, ekey):" in out.read_text()


def test_compile_bad_file_exits_1_and_writes_nothing(files, tmp_path):
    out = tmp_path / "t.py"
    assert main(["compile", str(files / "bad.hdsl"), "-o", str(out)]) == 1
    assert not out.exists()


def test_builtins_json_lists_the_op_table(capsys):
    from hdsl.dsl.ops import OPS

    assert main(["builtins", "--json"]) == 0
    names = {b["name"] for b in json.loads(capsys.readouterr().out)}
    assert names == set(OPS)


def test_grammar_prints_lark(capsys):
    assert main(["grammar"]) == 0
    assert "program:" in capsys.readouterr().out


def test_installed_console_script(files):
    exe = shutil.which("hdslc", path=str(Path(sys.executable).parent)) or shutil.which("hdslc")
    assert exe, "the hdslc console script is not installed"
    res = subprocess.run([exe, "check", str(files / "bad.hdsl")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1
    assert "unknown builtin 'nearst'" in res.stderr
    res = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "examples:" in res.stdout


@pytest.mark.parametrize("command", ["run", "evolve"])
def test_a_bad_device_count_is_a_usage_error(command, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HDSL_CPU_DEVICES", "two")
    assert main([command, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "HDSL_CPU_DEVICES='two'" in err and "Traceback" not in err
    assert not (tmp_path / "r").exists()
