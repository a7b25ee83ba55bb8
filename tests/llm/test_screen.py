"""screen: compile candidates next to the library; degrade clearly without the simulator."""

from __future__ import annotations

import json
import sys
import types

import pytest

from hdsl.cli import main
from hdsl.heuristics import PAPER_ORDER
from hdsl.llm.screen import SimulatorUnavailable, build_screen_table, parse_cells, screen_candidates

GOOD = "heuristic ring_guard {\n    param r: float in 0.1..0.5 = 0.3\n\n    seek target + from_angle(t) * r\n}\n"


@pytest.fixture
def cand_dir(tmp_path):
    d = tmp_path / "cands"
    d.mkdir()
    (d / "ring_guard.hdsl").write_text(GOOD)
    (d / "broken.hdsl").write_text("heuristic broken { seek nope }\n")
    (d / "chase.hdsl").write_text("heuristic chase { seek target }\n")
    (d / "raider.hdsl").write_text("attacker raider { seek target }\n")
    return d


@pytest.fixture
def no_simulator(monkeypatch):
    monkeypatch.setitem(sys.modules, "hdsl.runtime.sim", None)  # `import` now raises ImportError


@pytest.fixture
def fake_simulator(monkeypatch):
    calls = []

    def evaluate_table_homogeneous(table, reds, blues, episodes, seed, config=None):
        calls.append((reds, blues, episodes, seed, config and config.scenario))
        return [0.1 * (i % 10) for i in range(len(table.names))]

    mod = types.ModuleType("hdsl.runtime.sim")
    mod.evaluate_table_homogeneous = evaluate_table_homogeneous
    monkeypatch.setitem(sys.modules, "hdsl.runtime.sim", mod)
    return calls


def test_parse_cells():
    assert parse_cells("1x1, 2X3,4×5") == [(1, 1), (2, 3), (4, 5)]
    for bad in ("", "1", "0x1", "1x999", "axb", "1x1,,2x2"):
        with pytest.raises(ValueError):
            parse_cells(bad)


def test_build_reports_each_candidate_and_compiles_the_good_ones(cand_dir):
    build = build_screen_table(cand_dir)
    status = {f.path.rsplit("/", 1)[1]: f.status for f in build.files}
    assert status == {"broken.hdsl": "rejected", "chase.hdsl": "clash", "raider.hdsl": "not-a-heuristic", "ring_guard.hdsl": "ok"}
    assert build.table is not None and build.table.names == tuple(PAPER_ORDER) + ("ring_guard",)
    assert build.candidates == ("ring_guard",)
    broken = next(f for f in build.files if f.status == "rejected")
    assert "name 'nope' is not defined" in broken.rendered and ":1:25:" in broken.rendered


def test_screen_without_the_simulator_says_so(cand_dir, no_simulator):
    build = build_screen_table(cand_dir)
    with pytest.raises(SimulatorUnavailable, match="the simulator is not available yet"):
        screen_candidates(build.table, [(1, 1)], 8, 0, build.candidates)


def test_screen_with_a_simulator(cand_dir, fake_simulator):
    build = build_screen_table(cand_dir)
    rows = screen_candidates(build.table, [(1, 1), (2, 2)], 8, 3, build.candidates)
    assert fake_simulator == [(1, 1, 8, 3, None), (2, 2, 8, 3, None)]  # config None: the simulator's default
    assert [r.origin for r in rows].count("candidate") == 1 and rows[-1].name == "ring_guard"
    assert len(rows[0].win_rates) == 2


def test_cli_screen_without_the_simulator(cand_dir, no_simulator, capsys):
    assert main(["llm", "screen", str(cand_dir)]) == 2
    cap = capsys.readouterr()
    assert "ring_guard" in cap.out and "the simulator is not available yet" in cap.err and "Traceback" not in cap.err
    assert main(["llm", "screen", str(cand_dir), "--json"]) == 2
    data = json.loads(capsys.readouterr().out)
    assert data["simulator"] == "unavailable" and "ring_guard" in data["compiled"]


def test_cli_screen_with_a_simulator(cand_dir, fake_simulator, capsys):
    assert main(["llm", "screen", str(cand_dir), "--cells", "1x1", "--episodes", "4", "--json"]) == 1  # broken files -> 1
    data = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in data["rows"]} >= {"ring_guard", "chase"} and data["cells"] == ["1x1"]
    for f in ("broken.hdsl", "chase.hdsl", "raider.hdsl"):
        (cand_dir / f).unlink()
    assert main(["llm", "screen", str(cand_dir), "--cells", "1x1,2x2"]) == 0
    out = capsys.readouterr().out
    assert "ring_guard" in out and "candidate" in out


def test_cli_screen_scenario_reaches_the_simulator(cand_dir, fake_simulator, capsys):
    assert main(["llm", "screen", str(cand_dir), "--cells", "1x1", "--episodes", "4", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["scenario"] == "paper-fit" and fake_simulator[-1][-1] == "paper-fit"
    assert main(["llm", "screen", str(cand_dir), "--cells", "1x1", "--episodes", "4", "--scenario", "wide-ring", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["scenario"] == "wide-ring" and fake_simulator[-1] == (1, 1, 4, 0, "wide-ring")


def test_cli_screen_usage_errors(tmp_path, fake_simulator, capsys):
    assert main(["llm", "screen", str(tmp_path / "nope")]) == 2
    assert main(["llm", "screen", str(tmp_path), "--cells", "3"]) == 2
    assert "--cells" in capsys.readouterr().err
    assert main(["llm", "screen", str(tmp_path), "--scenario", "nosuch"]) == 2
    err = capsys.readouterr().err
    assert "--scenario: no scenario \"nosuch\" (known: paper-fit, wide-ring, dense-ring)" in err and "Traceback" not in err
    assert fake_simulator == []  # refused before any work
