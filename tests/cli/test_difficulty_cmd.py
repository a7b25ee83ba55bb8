"""hdslc difficulty: arguments refused before any work, and the JSON rows it prints."""

from __future__ import annotations

import json

import pytest

from hdsl.cli import main


@pytest.mark.parametrize("args,message", [
    (["--reds", "5,x"], "--reds '5,x': 'x' is not a number"),
    (["--reds", "5,0"], "every value must be positive"),
    (["--ratios", "1.5,1.5"], "a value is repeated"),
    (["--ratios", "nan"], "every value must be positive"),
    (["--population", "0"], "expected a positive integer"),
    (["--episodes", "many"], "expected a positive integer"),
    (["--set", "sim.blue_radius=-1"], "sim.blue_radius"),
    (["--set", "sim.scenario=nosuch"], "no scenario \"nosuch\" (known: paper-fit, wide-ring, dense-ring)"),
    (["--heuristics", "/nosuch/dir"], "--heuristics /nosuch/dir: no such file or folder"),
])
def test_bad_arguments_exit_2_with_a_located_message(capsys, args, message):
    assert main(["difficulty", *args]) == 2
    assert message in capsys.readouterr().err


def test_a_small_curve_as_json(capsys, tmp_path):
    png = tmp_path / "curve.png"
    code = main(["difficulty", "--reds", "2,3", "--ratios", "1.5", "--population", "3", "--episodes", "4",
                 "--json", "--png", str(png)])
    assert code == 0
    rows = json.loads(capsys.readouterr().out)
    assert {"reds", "blues", "ratio", "policy", "win", "lo", "hi", "kills_per_loss", "steps"} <= set(rows[0])
    assert {(r["reds"], r["blues"]) for r in rows} == {(2, 3), (3, 4)}
    assert {"random mean", "random top-10%", "random best", "chase", "predictive_interception"} <= {r["policy"] for r in rows}
    assert png.read_bytes()[:4] == b"\x89PNG"
