"""The report page and its figures, as a reader sees them (runtime/report.py), on made-up results:
no simulation, so each check is quick."""

from __future__ import annotations

import html
import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from hdsl.runtime import report
from hdsl.runtime.pipeline import METHODS
from hdsl.runtime.selection import COMPARISONS
from hdsl.runtime.runconfig import load_run_config


def _interval(diff, half):
    lo, hi = diff - half, diff + half
    return {"diff": diff, "ci95": [lo, hi], "verdict": ">" if lo > 0 else "<" if hi < 0 else "≈"}


def made_up_results(reds=(10, 20, 30), ratios=(1.0, 1.3, 1.5)) -> dict:
    """The shape pipeline.py gives index_html: one entry per (R, B/R) scenario."""
    rng = np.random.default_rng(0)
    out = {}
    for r in reds:
        for x in ratios:
            methods = {}
            for k, m in enumerate(METHODS):
                best, top = 0.1 + 0.15 * k, 0.05 + 0.15 * k
                methods[m] = {"best": best, "top10_mean": top, "best_ci95": [best - 0.05, best + 0.05],
                              "top10_ci95": [top - 0.05, top + 0.05], "top_heuristics": [[0, 1], [1, 2]]}
            comparisons = {f"{a}-{b}": {"best": _interval(float(rng.uniform(-0.2, 0.4)), 0.05),
                                        "top10": _interval(float(rng.uniform(-0.2, 0.4)), 0.05)} for a, b in COMPARISONS}
            out[(r, x)] = {
                "reds": r, "blues": int(round(r * x)), "methods": methods, "comparisons": comparisons, "ordering_holds": True,
                # the quick preset's proportions: Stage 1's share ~48,000 episodes, the baselines' budget ~3,000
                "rounds": [{"episodes": e, "best": 0.5 + e / 1e4, "top10": 0.4 + e / 1e4} for e in (600, 1200, 1800, 2400, 3000)],
                "ga_curve": [{"episodes": e, "best": 0.2 + e / 1e4, "top10": 0.1 + e / 1e4} for e in range(300, 3001, 300)],
                "flat_ga_curve": [{"episodes": e, "best": 0.3 + e / 1e4, "top10": 0.2 + e / 1e4} for e in range(300, 3001, 300)],
            }
    return out


def page_of(tmp_path, results, names=("straight", "chase", "intercept"), figures=()) -> str:
    cfg = load_run_config("quick")
    rows = []
    path = report.index_html(cfg, results, list(names), list(figures), tmp_path, rows, 12.0, {"Stage 1": 48_000})
    return Path(path).read_text(encoding="utf-8")


def test_the_heuristic_list_is_numbered_once(tmp_path):
    page = page_of(tmp_path, made_up_results())
    m = re.search(r"<h2>Heuristics[^<]*</h2>\s*<(\w+)[^>]*>(.*?)</\1>", page, re.S)
    assert m, "no heuristic list"
    tag, items = m.groups()
    assert re.findall(r"<li>(.*?)</li>", items) == ["#0 straight", "#1 chase", "#2 intercept"]
    assert tag == "ul"  # an <ol> would number them again: "0. #0 straight"
    assert re.search(r"ul\.h\{[^}]*list-style:none", page)


def test_the_comparisons_are_a_matrix_with_the_full_table_folded(tmp_path):
    results = made_up_results()
    page = page_of(tmp_path, results)
    section = page[page.index("<h2>Paired comparisons</h2>"): page.index("<h2>The paper's numbers")]
    before_fold, fold = section.split("<details>", 1)
    matrix = re.findall(r"<tr>.*?</tr>", before_fold, re.S)
    assert len(matrix) == 1 + len(results)  # a header and one row per scenario, not one per pair and scenario
    head = re.findall(r"<th>(.*?)</th>", matrix[0])
    assert head[:3] == ["R", "B", "B/R"] and len(head) == 3 + len(COMPARISONS)
    c = results[(20, 1.3)]["comparisons"]["stage4-stage3"]
    want = f"{c['top10']['diff']:+.3f} {c['top10']['verdict']} / {c['best']['diff']:+.3f} {c['best']['verdict']}"
    assert html.escape(want) in re.findall(r"<tr><td>20</td><td>26</td><td>1.3</td>(.*?)</tr>", before_fold)[0]
    # the full table, every pair with its intervals, is behind the fold
    assert fold.startswith("<summary>") and "</details>" in fold
    assert len(re.findall(r"<tr>", fold)) == 1 + len(results) * len(COMPARISONS)
    lo, hi = c["top10"]["ci95"]
    assert f"[{lo:+.3f}, {hi:+.3f}]" in fold and f"[{lo:+.3f}, {hi:+.3f}]" not in before_fold


def test_a_matrix_cell_is_shaded_by_its_verdicts():
    res = {(10, 1.0): {"blues": 10, "comparisons": {
        "stage4-stage3": {"top10": _interval(0.2, 0.05), "best": _interval(0.3, 0.05)},
        "stage3-ga": {"top10": _interval(0.2, 0.05), "best": _interval(0.0, 0.05)},
        "ga-random": {"top10": _interval(-0.2, 0.05), "best": _interval(0.3, 0.05)}}}}
    cells = re.findall(r"<td( class=\"\w+\")?>([^<]*)</td>", report.comparison_matrix(res))[3:]
    assert [(cls, html.unescape(text)) for cls, text in cells] == [
        (' class="gt"', "+0.200 > / +0.300 >"), ("", "+0.200 > / +0.000 ≈"), (' class="lt"', "-0.200 < / +0.300 >")]


def test_each_engagement_picture_has_its_own_caption(tmp_path):
    tr = SimpleNamespace(end_step=200, dt=0.1, cause=1, red_pos=np.zeros((400, 3, 2)))
    paths = [tmp_path / "best_R10_B15_launch.png", tmp_path / "best_R10_B15_later.png", tmp_path / "best_R10_B15.gif"]
    figs = report.engagement_figures(paths, tr, 10, 15)
    assert [p for p, _ in figs] == paths
    launch, later, gif = (cap for _, cap in figs)
    assert len({launch, later, gif}) == 3
    assert "launch (t = 0)" in launch and "10R v 15B" in launch
    assert "t = 12.0 s (step 120 of 200" in later  # the step render.moment_png draws
    assert "animated" in gif and gif.endswith("its end at t = 20.0 s (blue wins: every attacker destroyed).")
    for p in paths:
        p.write_bytes(b"x")
    page = page_of(tmp_path, made_up_results(), figures=figs)
    caps = re.findall(r"<figcaption>(.*?)</figcaption>", page)
    assert len(caps) == 3 and len(set(caps)) == 3


def test_the_learning_curve_can_be_read_for_both_budgets(tmp_path, monkeypatch):
    """Stage 1's share (48,000 episodes here) and the baselines' ~3,000: in some panel every curve spans
    a good part of the episode axis, so none is squeezed against 0."""
    kept = []
    monkeypatch.setattr(report, "_save", lambda fig, path: kept.append(fig))
    results = made_up_results()
    assert report.learning_curve(results, 48_000 * len(results), tmp_path, scenario=(10, 15)) is not None
    (fig,) = kept

    def spans(ax):  # each curve's extent as a share of its panel's x axis
        lo, hi = ax.get_xlim()
        to = ax.transAxes.inverted().transform
        out = {}
        for line in ax.get_lines():
            xs = np.asarray(line.get_xdata(), float)
            a, b = (to(ax.transData.transform((x, 0)))[0] for x in (xs.min(), xs.max()))
            out[line.get_label()] = b - a
        return out

    fig.canvas.draw()
    ticks = [t.get_text() for ax in fig.axes for t in ax.get_xticklabels() if t.get_text()]
    assert "40,000" in ticks  # thousands separated, as the page writes its budgets
    per_panel = [spans(ax) for ax in fig.axes if ax.get_lines()]
    labels = set().union(*per_panel)
    assert {"Stages 1-4: round's best", "GA baseline: best", "GA, matched budget: best"} <= labels
    for label in labels:
        assert max(p.get(label, 0.0) for p in per_panel) >= 0.5, label
    import matplotlib.pyplot as plt

    plt.close(fig)


@pytest.mark.parametrize("n", [1, 9])
def test_matrix_rows_follow_the_grid(n):
    reds = (10, 20, 30)[: 1 if n == 1 else 3]
    ratios = (1.0, 1.3, 1.5)[: 1 if n == 1 else 3]
    table = report.comparison_matrix(made_up_results(reds, ratios))
    rows = re.findall(r"<tr><td>(\d+)</td><td>(\d+)</td><td>([\d.]+)</td>", table)
    assert [(int(r), float(x)) for r, _b, x in rows] == sorted((r, x) for r in reds for x in ratios)


def test_the_paper_numbers_table_is_left_out_when_the_run_has_none_of_its_scenarios(tmp_path):
    def section(page):
        return page[page.index("<h2>The paper's numbers"): page.index("<h2>Budgets</h2>")]

    grid = section(page_of(tmp_path, made_up_results()))
    assert "<table" in grid and grid.count("<tr>") == 1 + len(report.PAPER_NUMBERS)
    scale = section(page_of(tmp_path, made_up_results(reds=(50, 100), ratios=(1.3, 1.5))))
    assert "<table" not in scale and "not run" not in scale
    assert "none of the scenarios the paper quotes numbers for (reds 10, 20, 30)" in scale
    partial = section(page_of(tmp_path, made_up_results(reds=(10,), ratios=(1.5,))))
    assert "<table" in partial and "not run" in partial  # some rows measured: the others say so
