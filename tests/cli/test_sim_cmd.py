"""hdslc sim renders an engagement; bad teams are usage errors."""

import json

from hdsl.cli import main


def test_sim_renders_pngs_and_reports(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["sim", "--reds", "2", "--team", "chase:0, predictive_interception:1", "--no-gif", "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {"win", "cause", "end_step", "team", "files"} <= set(data)
    assert [a["heuristic"] for a in data["team"]] == ["chase", "predictive_interception"]
    assert (out / "episode_launch.png").stat().st_size > 1000
    assert (out / "episode_later.png").stat().st_size > 1000


def test_sim_team_errors_are_located(tmp_path, capsys):
    assert main(["sim", "--reds", "2", "--team", "chse:0", "--out", str(tmp_path)]) == 2
    assert "did you mean 'chase'" in capsys.readouterr().err
    assert main(["sim", "--reds", "2", "--team", "chase:99", "--out", str(tmp_path)]) == 2
    assert main(["sim", "--reds", "0", "--random", "--blues", "2", "--out", str(tmp_path)]) == 2
    bad = tmp_path / "team.json"
    bad.write_text('{"agents": [{"heuristic": "chase", "params": {"pick": 9}}]}')
    assert main(["sim", "--reds", "2", "--team-file", str(bad), "--out", str(tmp_path)]) == 2
    assert f"{bad}: agents[0]: param pick: expected an integer in 0..4, got 9" in capsys.readouterr().err
    # A value of the wrong type: a located usage error (exit 2), not a crash with a traceback (exit 3).
    bad.write_text('{"agents": [{"heuristic": "chase"}, {"heuristic": "chase", "params": {"pick": "one"}}]}')
    assert main(["sim", "--reds", "3", "--team-file", str(bad), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: agents[1]: param pick: expected an integer in 0..4, got 'one'" in err and "Traceback" not in err
    for team, want in (('{"agents": [{"heuristic": "chase", "warehouse": "0"}]}', "agents[0]: warehouse must be an integer"),
                       ('{"agents": [{"heuristic": "chase", "params": [1]}]}', "'params' must be an object"),
                       ('{"agents": [{"heuristic": "chase"}], "groups": [1, "2"]}', "groups: expected a non-empty list"),
                       ('{"agents": [{"heuristic": 3}]}', "agents[0]: a heuristic is named by a string")):
        bad.write_text(team)
        assert main(["sim", "--reds", "3", "--team-file", str(bad), "--out", str(tmp_path)]) == 2, team
        assert want in capsys.readouterr().err, team


def test_sim_loads_extra_heuristics(tmp_path, capsys):
    """--heuristics DIR adds a folder's heuristics to the table, as hdslc run does; without it the name is unknown."""
    from pathlib import Path

    extra = tmp_path / "extra"
    extra.mkdir()
    src = Path(__file__).resolve().parents[2] / "examples" / "heuristics" / "pincer.hdsl"
    (extra / "pincer.hdsl").write_text(src.read_text())
    args = ["sim", "--reds", "2", "--team", "pincer:0, chase:1", "--no-gif", "--out", str(tmp_path / "sim")]
    assert main(args) == 2
    assert "unknown heuristic 'pincer'" in capsys.readouterr().err
    assert main(args + ["--heuristics", str(extra), "--json"]) == 0
    assert [a["heuristic"] for a in json.loads(capsys.readouterr().out)["team"]] == ["pincer", "chase"]
    assert main(args + ["--heuristics", str(tmp_path / "missing")]) == 2  # refused before anything compiles
    assert "missing: no such file or directory" in capsys.readouterr().err
