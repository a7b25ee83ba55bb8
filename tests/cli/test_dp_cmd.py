"""``hdslc dp``: exit codes, JSON shape, and errors that never show a traceback."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hdsl.cli import main
from hdsl.runtime.dp import solve, value_curve

P = np.clip(np.sort(np.random.default_rng(1).uniform(0, 1, (5, 8)), axis=1), 0.01, 0.99)


@pytest.fixture
def table(tmp_path):
    path = tmp_path / "ptable.json"
    path.write_text(json.dumps({"p": P.tolist()}))
    return path


def run_dp(capsys, *args):
    code = main(["dp", *map(str, args)])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return code, out, err


def test_json_output_has_exactly_the_documented_shape(capsys, table):
    code, out, err = run_dp(capsys, "--table", table, "--reds", 10, "--blues", 13, "--top", 4, "--json")
    assert code == 0, err
    doc = json.loads(out)
    assert list(doc) == ["value", "groups", "top", "unmeasured"] and doc["unmeasured"] == []
    want = solve(P, 10, 13, top=4)
    assert doc["value"] == pytest.approx(want[0].value)
    assert doc["groups"] == [list(g) for g in want[0].groups]
    assert doc["top"] == [a.to_json() for a in want]
    assert all(set(item) == {"value", "groups"} for item in doc["top"])


def test_json_curve(capsys, table):
    code, out, _ = run_dp(capsys, "--table", table, "--reds", 10, "--blues", 13, "--curve", "1-6", "--json")
    assert code == 0
    doc = json.loads(out)
    assert list(doc) == ["value", "groups", "top", "unmeasured", "curve"]
    assert [c["blues"] for c in doc["curve"]] == [1, 2, 3, 4, 5, 6]
    assert doc["curve"][0] == {"blues": 1, "value": None, "groups": None}  # 10 reds need 2 groups
    expected = value_curve(P, 10, range(2, 7))
    assert [c["value"] for c in doc["curve"][1:]] == pytest.approx([a.value for _, a in expected])


def test_human_output_lists_ranked_allocations(capsys, table):
    code, out, _ = run_dp(capsys, "--table", table, "--reds", 10, "--blues", 13, "--top", 3)
    assert code == 0
    best = solve(P, 10, 13)[0]
    assert best.describe() in out
    assert f"best value: {best.value:.4f}" in out
    assert "rank" in out and "R×" in out


def test_human_curve_and_quiet(capsys, table):
    code, out, _ = run_dp(capsys, "--table", table, "--reds", 4, "--blues", 6, "--curve", "1-3")
    assert code == 0 and "best value vs defenders" in out
    code, out, _ = run_dp(capsys, "--table", table, "--reds", 4, "--blues", 6, "--quiet")
    assert code == 0 and out == ""


def test_run_directory_and_smoothed_counts(capsys, tmp_path):
    (tmp_path / "stage1").mkdir()
    wins = np.full((2, 2), 3)
    (tmp_path / "stage1" / "ptable.json").write_text(json.dumps({"wins": wins.tolist(), "episodes": 8}))
    code, out, _ = run_dp(capsys, "--table", tmp_path, "--reds", 2, "--blues", 2, "--json")
    assert code == 0
    assert json.loads(out)["value"] == pytest.approx(0.4)  # (3+1)/(8+2): one 2R×2B group beats 2 × (1R×1B) = 0.16


def test_allow_idle(capsys, table):
    code, _, err = run_dp(capsys, "--table", table, "--reds", 2, "--blues", 30)
    assert code == 2 and "--allow-idle" in err
    code, out, _ = run_dp(capsys, "--table", table, "--reds", 2, "--blues", 30, "--allow-idle", "--json")
    assert code == 0
    assert sum(b for _, b in json.loads(out)["groups"]) <= 16


@pytest.mark.parametrize(
    "args, message",
    [
        (["--reds", 0, "--blues", 3], "--reds must be at least 1"),
        (["--reds", 3, "--blues", 0], "--blues must be at least 1"),
        (["--reds", 3, "--blues", 3, "--top", -1], "--top must be at least 1"),
        (["--reds", 3, "--blues", 3, "--top", 0], "--top must be at least 1"),
        (["--reds", 100, "--blues", 150, "--top", 10**6], "ask for fewer allocations"),
        (["--reds", 3, "--blues", 3, "--k", 9], "k=9 but the table only has 5 rows"),
        (["--reds", 3, "--blues", 3, "--b-max", 0], "--b-max must be at least 1"),
        (["--reds", 11, "--blues", 2], "11 attackers need at least 3 groups of at most 5"),
        (["--reds", 3, "--blues", 3, "--curve", "5-2"], "--curve"),
        (["--reds", 3, "--blues", 3, "--curve", "a-b"], "--curve"),
        (["--reds", "x", "--blues", 3], "--reds"),
        (["--blues", 3], "--reds"),
    ],
)
def test_usage_errors_exit_2(capsys, table, args, message):
    code, out, err = run_dp(capsys, "--table", table, *args)
    assert code == 2
    assert message in err
    assert out == ""


@pytest.mark.parametrize(
    "content, message",
    [
        ('{"p": [[0.1, 0.2],\n [0.3, ]]}', "bad.json:2:8: invalid JSON"),
        ('{"p": [[0.1, 0.2], [0.3]]}', "bad.json: row 2 has 1 entries, expected 2"),
        ('{"p": [[0.1, 2.0]]}', "outside [0, 1]"),
        ('{"p": [[NaN]]}', "not a finite number"),
    ],
)
def test_bad_table_files_exit_2_without_traceback(capsys, tmp_path, content, message):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    code, out, err = run_dp(capsys, "--table", bad, "--reds", 1, "--blues", 1)
    assert code == 2
    assert message in err
    assert out == ""


def test_missing_table_and_empty_run_dir_exit_2(capsys, tmp_path):
    code, _, err = run_dp(capsys, "--table", tmp_path / "nope.json", "--reds", 1, "--blues", 1)
    assert code == 2 and "no such file" in err
    code, _, err = run_dp(capsys, "--table", tmp_path, "--reds", 1, "--blues", 1)
    assert code == 2 and "stage1/ptable.json" in err


def test_errors_with_json_flag_still_go_to_stderr(capsys, tmp_path):
    code, out, err = run_dp(capsys, "--table", tmp_path / "nope.json", "--reds", 1, "--blues", 1, "--json")
    assert code == 2 and out == "" and "no such file" in err


def test_help_shows_examples(capsys):
    code = main(["dp", "--help"])
    out = capsys.readouterr().out
    assert code == 0
    assert "examples:" in out and "hdslc dp --table" in out


def test_unmeasured_cells_are_left_out_and_named(capsys, tmp_path):
    # A run where only cell (2, 3) was measured: every other cell has 0 episodes. Before, smoothing
    # scored each (0+1)/(0+2) = 0.5 and the DP used them without a word.
    (tmp_path / "stage1").mkdir()
    wins, n = np.zeros((10, 13)), np.zeros((10, 13))
    wins[1, 2], n[1, 2] = 30, 40
    (tmp_path / "stage1" / "ptable.json").write_text(json.dumps({"p": np.zeros((10, 13)).tolist(), "wins": wins.tolist(),
                                                                 "episodes": n.tolist()}))
    code, _, err = run_dp(capsys, "--table", tmp_path, "--reds", 10, "--blues", 13)
    assert code == 2
    assert "129 cells never measured (0 episodes) left out of the DP" in err and "only these were measured: 2R×3B" in err
    assert "could only be served by cells that were never measured" in err
    code, out, err = run_dp(capsys, "--table", tmp_path, "--reds", 4, "--blues", 6, "--json")
    assert code == 0 and json.loads(out)["groups"] == [[2, 3], [2, 3]]
    assert len(json.loads(out)["unmeasured"]) == 129 and "left out" in err


def test_a_binary_table_says_a_json_table_or_a_run_folder_is_expected(capsys, tmp_path):
    f = tmp_path / "library.npz"
    np.savez(f, wins=np.zeros(3))
    code, _, err = run_dp(capsys, "--table", f, "--reds", 2, "--blues", 2)
    assert code == 2 and "expected a JSON win-rate table" in err and "or a run folder" in err and "UTF-8" not in err
