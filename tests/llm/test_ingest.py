"""Ingest: recorded chat responses, canonical dedup, provenance, atomic writes, the CLI."""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import pytest

from hdsl.cli import main
from hdsl.dsl.checker import check_source
from hdsl.dsl.formatter import format_module
from hdsl.dsl.parser import parse
from hdsl.runtime import storage as storage_mod
from hdsl.llm.extract import extract
from hdsl.llm.ingest import ACCEPTED, DUPLICATE, REJECTED, Ingester, Provenance, canonical_key, content_hash

RESPONSES = sorted((Path(__file__).resolve().parents[1] / "data" / "llm" / "responses").glob("*.md"))


def _summary(outcomes):
    return [[o.candidate.index, o.candidate.line, o.status, o.name, sorted({d.code for d in o.diagnostics})] for o in outcomes]


def test_recorded_responses_match_the_expected_outcomes(data_dir, update_golden):
    """Golden: what ingest makes of each recorded response (rewrite with --update-golden)."""
    got = {}
    for path in RESPONSES:
        ing = Ingester(None, Provenance(path.name, "recorded"))
        got[path.stem] = _summary(ing.ingest_text(path.read_text(encoding="utf-8"), path.name))
    golden = data_dir / "expected.json"
    if update_golden:  # one line per candidate
        golden.write_text("{\n" + ",\n".join(f"  {json.dumps(k)}: [\n" + ",\n".join("    " + json.dumps(r) for r in v) + "\n  ]"
                                              for k, v in got.items()) + "\n}\n")
    assert got == json.loads(golden.read_text())


def test_recorded_responses_cover_the_typical_mistakes():
    codes_and_notes = []
    for path in RESPONSES:
        for o in Ingester(None, Provenance(path.name)).ingest_text(path.read_text(encoding="utf-8"), path.name):
            codes_and_notes += [d.code for d in o.diagnostics] + [n for d in o.diagnostics for n in d.notes] + [d.message for d in o.diagnostics]
    text = "\n".join(codes_and_notes)
    for habit in ("np.linalg.norm(v) is norm(v)", "hdsl has no return", "hdsl has no if statements", "no field 'position'",
                  "ends with exactly one output", "compare vectors by distance", "comments start with #", "this is Python, not hdsl",
                  "count(set)", "true and false", "power operator"):
        assert habit in text, habit


def test_diagnostics_point_into_the_response_file():
    checked = []
    for path in RESPONSES:
        text = path.read_text(encoding="utf-8")
        lines = text.splitlines()
        for o in Ingester(None, Provenance(path.name)).ingest_text(text, path.name):
            for d in o.diagnostics:
                assert d.path == path.name
                assert lines[d.span.line - 1] == o.candidate.located().split("\n")[d.span.line - 1].rstrip() or o.candidate.col > 1
                m = re.match(r"unexpected '(.+?)'", d.message)
                if m:  # the column points at the offending token, in the response itself
                    assert lines[d.span.line - 1][d.span.col - 1:].startswith(m.group(1)), (path.name, d.header())
                    checked.append(d)
    assert len(checked) >= 8


def test_the_local_rendering_is_numbered_from_the_block():
    path = next(p for p in RESPONSES if p.stem == "claude_style")
    outs = Ingester(None, Provenance(path.name)).ingest_text(path.read_text(), path.name)
    o = next(o for o in outs if o.name == "velocity_match")
    assert o.rendered.startswith(f"{path.name}:{o.candidate.line + 6}:42:")
    assert o.rendered_local.startswith("candidate-3.hdsl:7:42:") and "self.position" in o.rendered_local


# ------------------------------------------------------------------ canonical dedup

BASE = """# Guard.
heuristic guard_ring {
    param r: float in 0.1..0.5 = 0.3
    let p = target + from_angle(t) * r
    seek p
}
"""


def test_duplicates_are_found_by_canonical_form_not_text(tmp_path):
    same = "heuristic other_name { param r: float in 0.1..0.5 = 0.3   # a comment\n let p = target + from_angle(t)*r seek p }"
    different = BASE.replace("from_angle(t)", "from_angle(2.0 * t)")
    ing = Ingester(tmp_path, Provenance("r.md"))
    (a,) = ing.ingest_text("```hdsl\n" + BASE + "```", "r.md")
    (b,) = ing.ingest_text("```hdsl\n" + same + "\n```", "r.md")
    (c,) = ing.ingest_text(different, "r.md")
    assert (a.status, b.status, c.status) == (ACCEPTED, DUPLICATE, ACCEPTED)
    assert b.duplicate_of == str(tmp_path / "guard_ring.hdsl")
    assert c.name == "guard_ring_v2" and c.renamed_from == "guard_ring"
    # a fresh ingester sees the directory's files
    (d,) = Ingester(tmp_path, Provenance("again.md")).ingest_text(same, "again.md")
    assert d.status == DUPLICATE


def test_a_shipped_heuristic_renamed_is_a_duplicate_and_a_taken_name_is_renamed(tmp_path):
    chase = (Path(__file__).resolve().parents[2] / "heuristics" / "chase.hdsl").read_text()
    ing = Ingester(tmp_path, Provenance("r.md"))
    (a,) = ing.ingest_text(chase.replace("heuristic chase", "heuristic my_chase"), "r.md")
    assert a.status == DUPLICATE and a.duplicate_of == "shipped heuristic 'chase'"
    (b,) = ing.ingest_text("heuristic chase { seek target }", "r.md")
    assert b.status == ACCEPTED and b.name == "chase_v2"
    assert "renamed: from 'chase'" in (tmp_path / "chase_v2.hdsl").read_text()


def test_canonical_key_ignores_name_comments_and_layout():
    m1, _ = parse(BASE, "a")
    m2, _ = parse(BASE.replace("guard_ring", "x").replace("# Guard.", "# other words"), "b")
    assert canonical_key(m1.programs[0]) == canonical_key(m2.programs[0])


# ------------------------------------------------------------------ the written file


def test_an_accepted_file_is_canonical_checked_and_carries_provenance(tmp_path):
    ing = Ingester(tmp_path, Provenance("chat/reply.md", "gpt-4o\nfake", date="2026-01-02T03:04:05Z"))
    (o,) = ing.ingest_text("Sure!\n```hdsl\n" + BASE.replace("    ", "  ") + "```\nEnjoy.", "chat/reply.md")
    text = Path(o.path).read_text()
    module, diags = parse(text, o.path)
    assert not diags and format_module(module) == text  # canonical: hdslc fmt --check passes
    _, diags = check_source(text, o.path)
    assert not diags
    head = text.splitlines()[:6]
    assert head[0].startswith("# provenance:")
    assert "source: chat/reply.md (candidate 1: ```hdsl block at line 3)" in head[1]
    assert head[2].endswith("model: gpt-4o?fake")  # control characters never break the comment
    assert head[3].endswith("date: 2026-01-02T03:04:05Z")
    original, _ = parse(BASE, "x")
    assert f"sha256: {content_hash(original.programs[0])}" in head[4]
    assert "# Guard." in text  # the model's own description stays
    assert [p.name for p in tmp_path.iterdir()] == ["guard_ring.hdsl"]  # no temp files left


def test_a_failed_write_leaves_nothing_behind(tmp_path, monkeypatch):
    def boom(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(storage_mod.os, "replace", boom)
    with pytest.raises(OSError):
        Ingester(tmp_path, Provenance("r.md")).ingest_text(BASE, "r.md")
    assert list(tmp_path.iterdir()) == []


def test_policy_refuses_attackers_and_dunder_names(tmp_path):
    ing = Ingester(tmp_path, Provenance("r.md"))
    (a,) = ing.ingest_text("attacker swoop { seek target }", "r.md")
    (b,) = ing.ingest_text("heuristic __init__ { seek target }", "r.md")
    (c,) = ing.ingest_text("heuristic ok_name { let __class__ = 1 seek target }", "r.md")
    assert [x.status for x in (a, b, c)] == [REJECTED] * 3
    assert all(x.diagnostics[0].code == "llm-policy" for x in (a, b, c))
    assert "only defender heuristics" in a.reason and "__class__" in c.rendered
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ the CLI


def test_cli_ingest_writes_reports_and_exits_0(tmp_path, capsys):
    src = next(p for p in RESPONSES if p.stem == "gpt4o_style")
    out = tmp_path / "acc"
    assert main(["llm", "ingest", str(src), "--out", str(out), "--model", "gpt-4o"]) == 0
    cap = capsys.readouterr()
    assert "first_arrival_intercept" in cap.out and "accepted" in cap.out and "4 accepted, 1 rejected" in cap.out
    assert f"{src}:" in cap.err and "np.linalg.norm" in cap.err and "Traceback" not in cap.err
    assert sorted(p.name for p in out.glob("*.hdsl")) == sorted(
        ["first_arrival_intercept.hdsl", "slot_split_pursuit.hdsl", "inner_ring_guard.hdsl", "threat_pressure_weave.hdsl"])
    assert main(["check", str(out)]) == 0
    capsys.readouterr()
    # again: everything is now a duplicate, nothing is accepted
    assert main(["llm", "ingest", str(src), "--out", str(out), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert data["counts"] == {"accepted": 0, "rejected": 1, "duplicate": 4, "ignored": 0}
    assert {c["status"] for c in data["candidates"]} == {"duplicate", "rejected"}


def test_cli_ingest_json_and_exit_1_when_nothing_is_accepted(tmp_path, capsys):
    src = next(p for p in RESPONSES if p.stem == "python_instead")
    assert main(["llm", "ingest", str(src), "--out", str(tmp_path / "o"), "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert data["counts"] == {"accepted": 0, "rejected": 2, "duplicate": 0, "ignored": 1}
    assert all(c["reason"] == "this is Python, not hdsl" for c in data["candidates"] if c["status"] == "rejected")
    assert data["candidates"][0]["diagnostics"][0]["code"] == "not-hdsl"


def test_cli_ingest_dry_run_and_stdin(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("sys.stdin", io.TextIOWrapper(io.BytesIO(("```hdsl\n" + BASE + "```").encode())))
    assert main(["llm", "ingest", "-", "--dry-run", "-q"]) == 0
    assert not (tmp_path / "llm_accepted").exists()
    assert capsys.readouterr().out == ""


def test_cli_ingest_usage_and_io_errors(tmp_path, capsys):
    assert main(["llm", "ingest", str(tmp_path / "missing.md")]) == 2
    assert "cannot read" in capsys.readouterr().err
    f = tmp_path / "r.md"
    f.write_text(BASE)
    (tmp_path / "afile").write_text("x")
    assert main(["llm", "ingest", str(f), "--out", str(tmp_path / "afile")]) == 2
    assert "not a directory" in capsys.readouterr().err
    assert main(["llm", "ingest"]) == 2
    assert main(["llm"]) == 2


def test_cli_ingest_non_utf8_is_a_warning_not_a_crash(tmp_path, capsys):
    f = tmp_path / "r.md"
    f.write_bytes(b"caf\xe9\n```hdsl\n" + BASE.encode() + b"```\n")
    assert main(["llm", "ingest", str(f), "--out", str(tmp_path / "o")]) == 0
    assert "not valid UTF-8" in capsys.readouterr().err


def test_cli_ingest_unwritable_dir_is_exit_2(tmp_path, capsys, monkeypatch):
    f = tmp_path / "r.md"
    f.write_text(BASE)

    def boom(src, dst):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(storage_mod.os, "replace", boom)
    assert main(["llm", "ingest", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and "Traceback" not in err


def test_every_recorded_response_extracts_something():
    for path in RESPONSES:
        assert extract(path.read_text()), path.name
    assert len(RESPONSES) >= 8


def test_cli_ingest_table_is_readable_when_piped(tmp_path):
    """Not a tty: every row on one line, paths whole (no wrapping at 80 columns)."""
    import subprocess
    import sys

    src = next(p for p in RESPONSES if p.stem == "gpt4o_style")
    out = tmp_path / "a_rather_long_directory_name_for_accepted_candidates" / "and_another_level"
    p = subprocess.run([sys.executable, "-m", "hdsl", "llm", "ingest", str(src), "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    for name in ("first_arrival_intercept", "slot_split_pursuit", "inner_ring_guard", "threat_pressure_weave"):
        path = str(out / f"{name}.hdsl")
        assert len(path) > 80
        assert any(path in line for line in p.stdout.splitlines()), f"{path} is not whole on one line:\n{p.stdout}"
