"""docs/make_results.py's paper-budget GA table: a resumed GA's hours say how many
generations they cover, since the invocation that finished it ran only the last ones."""

from __future__ import annotations

import importlib.util
from pathlib import Path


def _make_results():
    path = Path(__file__).resolve().parents[2] / "docs" / "make_results.py"
    spec = importlib.util.spec_from_file_location("make_results", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _row(seconds, timed=None):
    method = {"top10_mean": 0.5, "best": 0.6}
    diff = {"diff": -0.1, "ci95": [-0.2, -0.05], "verdict": "<"}
    row = {"ga_seconds": seconds, "curve": [{"generation": g} for g in range(128)],
           "methods": {m: method for m in ("ga_paper", "stage3", "stage4")},
           "comparisons": {c: {"best": diff} for c in ("stage3-ga_paper", "stage4-ga_paper")}}
    return row if timed is None else {**row, "ga_generations_timed": timed}


def test_the_hours_name_the_generations_they_cover():
    mr = _make_results()
    lines = mr.paper_ga_section({"A": _row(7200, 128), "B": _row(3600, 116), "C": _row(1800)}, None)
    assert "GA hours, last invocation" in lines[0]
    cells = {line.split("|")[1].strip(): line.rsplit("|", 2)[1].strip() for line in lines[2:]}
    assert cells == {"A": "2.00", "B": "1.00 (116 of 128 generations)", "C": "0.50"}


def test_the_paper_table_sets_the_paper_budget_ga_beside_the_papers_ga_baseline():
    mr = _make_results()
    summary = {"paper": [{"what": "GA baseline, best", "scenario": "R=10, B/R=1.5", "paper": "0.328",
                          "hdsl": {"value": 0.26, "ci95": [0.22, 0.30]}, "hdsl_scenario": "R=10, B/R=1.5"}]}
    row = _row(3600)
    row["methods"] = {**row["methods"], "ga_paper": {"top10_mean": 0.8, "best": 0.859, "best_ci95": [0.8266, 0.8868]}}
    assert mr.paper_section(summary) == mr.paper_section(summary, {})  # without bench/paper_ga.py's results, no row
    lines = mr.paper_section(summary, {"R10_B15": row})
    assert len(lines) == 4
    assert lines[-1] == "| GA baseline at the paper's budget, best | R=10, B/R=1.5 | 0.328 | 0.859 [0.83, 0.89] | R=10, B/R=1.5 |"
