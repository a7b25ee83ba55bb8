"""`hdslc llm screen DIR --marginal`: each candidate's lift to the library, its table and
JSON, exit 0 when one helps, 1 when none does, 2 on usage errors (never a traceback)."""

from __future__ import annotations

import json

import pytest

from hdsl.cli import main
from hdsl.runtime import marginal
from hdsl.runtime.marginal import CandidateLift, MarginalResult, MarginalSettings

HUNTER = """heuristic hunter {
    param lead: float in 0.0..0.5 = 0.1

    let foe = nearest(allocated, self.pos)

    seek foe.pos + foe.vel * lead
}
"""
RING = "heuristic ring_guard {\n    param r: float in 0.1..0.5 = 0.3\n\n    seek target + from_angle(t) * r\n}\n"
TINY = ["--cells", "2x3", "--population", "8", "--generations", "2", "--episodes", "4", "--heldout", "16", "--replicates", "2"]


@pytest.fixture
def cand_dir(tmp_path):
    d = tmp_path / "cands"
    d.mkdir()
    (d / "hunter.hdsl").write_text(HUNTER)
    (d / "ring_guard.hdsl").write_text(RING)
    (d / "broken.hdsl").write_text("heuristic broken { seek nope }\n")
    return d


def _lift(name, lift, lo, hi, verdict):
    return CandidateLift(name, lift, lo, hi, 0.5, verdict, [{"cell": "2x3", "with": 0.5, "without": 0.5 - lift, "lift": lift,
                                                            "lo": lo, "hi": hi, "pick_rate": 0.5}])


@pytest.fixture
def fake_screen(monkeypatch):
    """marginal_screen replaced by a canned answer (set `verdicts`); records its calls."""
    calls = []
    state = {"verdicts": {}}

    def fake(table, base, candidates, sim, red_table, settings, progress=None):
        calls.append({"names": table.names, "base": list(base), "candidates": list(candidates), "settings": settings,
                      "scenario": sim.scenario})
        if progress:
            progress("start", arms=1 + len(candidates), runs=3, episodes=settings.episodes_for(len(candidates)))
            progress("run", arm="base", cell=(2, 3), replicate=0, index=0, total=3)
            progress("done", seconds=0.0)
        lifts = [_lift(c, *state["verdicts"].get(c, (0.0, -0.1, 0.1, "no-lift"))) for c in candidates]
        base_cell = {"cell": "2x3", "top10": 0.4, "best": 0.5, "usage": {n: 1.0 / len(base) for n in base}}
        return MarginalResult({"names": list(base), "top10": 0.4, "best": 0.5, "cells": [base_cell],
                               "usage": base_cell["usage"]}, lifts, settings.episodes_for(len(candidates)), settings)

    monkeypatch.setattr(marginal, "marginal_screen", fake)
    return calls, state


def test_exit_0_when_a_candidate_helps_and_1_when_none_does(cand_dir, fake_screen, capsys):
    calls, state = fake_screen
    state["verdicts"] = {"hunter": (0.3, 0.1, 0.5, "helps")}
    assert main(["llm", "screen", str(cand_dir), "--marginal", "--replicates", "3", "--seed", "5"]) == 0
    cap = capsys.readouterr()
    assert "+0.300 [+0.100, +0.500]" in cap.out and "helps" in cap.out and "no-lift" in cap.out
    assert "1 of 2 candidates help" in cap.out
    assert "broken.hdsl" in cap.out and "name 'nope' is not defined" in cap.err  # the rejected file is still shown
    (call,) = calls
    assert call["candidates"] == ["hunter", "ring_guard"] and "chase" in call["base"] and "hunter" not in call["base"]
    s = call["settings"]
    assert (s.replicates, s.seed, s.cells, s.population, s.episodes) == (3, 5, MarginalSettings().cells, 32, 16)
    assert call["scenario"] == "paper-fit"  # SimConfig's default

    state["verdicts"] = {"hunter": (-0.2, -0.3, -0.1, "hurts")}
    assert main(["llm", "screen", str(cand_dir), "--marginal", "--json"]) == 1
    data = json.loads(capsys.readouterr().out)
    assert [c["verdict"] for c in data["marginal"]["candidates"]] == ["hurts", "no-lift"]
    assert data["marginal"]["settings"]["cells"] == ["2x3", "3x4", "4x6"]
    assert {f["status"] for f in data["files"]} == {"ok", "rejected"}


def test_the_flags_reach_the_settings_and_base_picks_the_library(cand_dir, fake_screen, capsys):
    calls, _ = fake_screen
    main(["llm", "screen", str(cand_dir), "--marginal", "--base", "straight,circle", *TINY, "--scenario", "wide-ring", "-q"])
    (call,) = calls
    assert call["scenario"] == "wide-ring"
    assert call["base"] == ["straight", "circle"]
    assert call["names"] == ("straight", "circle", "hunter", "ring_guard")  # the table holds only what is screened
    s = call["settings"]
    assert (s.cells, s.population, s.generations, s.episodes, s.heldout_episodes, s.replicates) == (((2, 3),), 8, 2, 4, 16, 2)


def test_no_candidate_is_exit_1_without_simulating(tmp_path, fake_screen, capsys):
    calls, _ = fake_screen
    (tmp_path / "broken.hdsl").write_text("heuristic broken { seek nope }\n")
    assert main(["llm", "screen", str(tmp_path), "--marginal"]) == 1
    assert "nothing to screen" in capsys.readouterr().err and calls == []


@pytest.mark.parametrize("argv, words", [
    (["--population", "8"], "--population needs --marginal"),
    (["--replicates", "3"], "--replicates needs --marginal"),
    (["--marginal", "--replicates", "1"], "--replicates: expected an integer >= 2"),
    (["--marginal", "--replicates", "0"], "--replicates"),
    (["--marginal", "--cells", "20x3"], "--cells: 20x3 is outside the screening range"),
    (["--marginal", "--cells", "2x3,2x3"], "--cells: 2x3 is given twice"),
    (["--marginal", "--population", "1"], "--population: expected an integer >= 2"),
    (["--marginal", "--seed", "-1"], "--seed"),
    (["--marginal", "--base", "straight,nope"], "--base: 'nope' is not a shipped heuristic"),
    (["--marginal", "--base", "chase,chase"], "given twice"),
    (["--marginal", "--base", "chase,"], "--base"),
    (["--marginal", "--scenario", "nosuch"], "--scenario: no scenario \"nosuch\""),
])
def test_usage_errors_exit_2(cand_dir, fake_screen, capsys, argv, words):
    assert main(["llm", "screen", str(cand_dir), *argv]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err
    assert fake_screen[0] == []


def test_missing_folder_exits_2(tmp_path, capsys):
    assert main(["llm", "screen", str(tmp_path / "nope"), "--marginal"]) == 2
    assert "no such directory" in capsys.readouterr().err


def test_a_real_tiny_screen(cand_dir, capsys):
    """The whole path, simulator included, on one tiny cell: JSON, and the exit code follows the verdicts."""
    rc = main(["llm", "screen", str(cand_dir), "--marginal", "--base", "straight,circle", *TINY, "--json"])
    data = json.loads(capsys.readouterr().out)
    m = data["marginal"]
    assert [c["name"] for c in m["candidates"]] == ["hunter", "ring_guard"]
    assert rc == (0 if any(c["verdict"] == "helps" for c in m["candidates"]) else 1)
    assert m["episodes"] == MarginalSettings(cells=((2, 3),), population=8, generations=2, episodes=4, heldout_episodes=16,
                                             replicates=2).episodes_for(2) == 3 * 2 * (2 * 8 * 4 + 1 * 16)
    for c in m["candidates"]:
        assert c["lo"] <= c["lift"] <= c["hi"] and 0 <= c["pick_rate"] <= 1 and c["verdict"] in marginal.VERDICTS
    assert m["base"]["names"] == ["straight", "circle"] and len(m["base"]["cells"]) == 1
