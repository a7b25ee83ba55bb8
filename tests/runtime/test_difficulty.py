"""The difficulty curve (runtime/difficulty.py): its statistics, its padding, its check."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from hdsl.runtime import difficulty as D
from hdsl.runtime.chromosome import homogeneous_team, stack
from hdsl.runtime.config import SimConfig
from hdsl.runtime.sim import evaluate_population


def row(reds, win, lo, hi, policy="chase", ratio=1.5):
    return D.Row(reds, int(round(reds * ratio)), ratio, policy, win, lo, hi, 32, 1.0, 80.0)


class TestCheckMonotone:
    def test_a_rise_beyond_the_intervals_is_reported(self):
        rows = [row(10, 0.05, 0.01, 0.10), row(30, 0.02, 0.0, 0.06), row(100, 0.40, 0.30, 0.50)]
        rises = D.check_monotone(rows)
        assert [(r.reds_from, r.reds_to) for r in rises] == [(10, 100), (30, 100)]
        assert "chase at B/R 1.5: 0.050 at R=10 -> 0.400 at R=100" == str(rises[0])

    def test_a_rise_within_the_intervals_is_not(self):
        rows = [row(10, 0.05, 0.01, 0.12), row(30, 0.08, 0.03, 0.15)]
        assert D.check_monotone(rows) == []

    def test_small_r_and_selection_statistics_are_left_out_by_default(self):
        rows = [row(5, 0.0, 0.0, 0.01), row(10, 0.5, 0.4, 0.6),  # below from_reds
                row(10, 0.0, 0.0, 0.01, policy="random best"), row(30, 0.5, 0.4, 0.6, policy="random best")]
        assert D.check_monotone(rows) == []
        assert len(D.check_monotone(rows, from_reds=5)) == 1
        assert len(D.check_monotone(rows, policies=["random best"])) == 1

    def test_ratios_are_separate_curves(self):
        rows = [row(10, 0.0, 0.0, 0.05, ratio=1.0), row(30, 0.5, 0.4, 0.6, ratio=1.5)]
        assert D.check_monotone(rows) == []


class TestIntervals:
    def test_never_narrower_than_the_pooled_wilson_interval(self):
        rng = np.random.default_rng(0)
        zeros = np.zeros((8, 16))
        lo, hi = D._bootstrap_mean(zeros, 100, rng)
        assert lo == 0.0 and hi > 0.02  # no wins is not a certainty of none
        wins = (rng.random((8, 16)) < 0.3).astype(float)
        lo, hi = D._bootstrap_mean(wins, 200, rng)
        assert lo < wins.mean() < hi

    def test_kills_per_loss(self):
        assert D._kills_per_loss(np.array([3, 1]), np.array([2, 2])) == 1.0
        assert D._kills_per_loss(np.array([1]), np.array([0])) == float("inf")
        inf_row = D.Row(1, 1, 1.0, "x", 1.0, 0.5, 1.0, 4, float("inf"), 10.0)
        assert inf_row.as_dict()["kills_per_loss"] is None


def test_padded_blues_change_nothing(tables, config):
    """A team padded with absent blues (squad -1) plays the same episodes exactly."""
    team = stack([homogeneous_team(tables.blue, 0, 3, 2, config.n_warehouses)])
    key = jax.random.key(7)
    plain = evaluate_population(key, team, 16, tables, config).outcomes
    padded = D._evaluate(key, D._pad(team, 6), 16, tables, config)
    for field in ("win", "steps", "cause", "reds_destroyed", "blues_lost"):
        assert np.array_equal(np.asarray(getattr(plain, field)), getattr(padded, field)), field


def test_the_curve_has_every_row_in_order(tables, config):
    rows = D.difficulty_curve(tables.blue, tables.red, config, reds=(2, 3), ratios=(1.0, 1.5), population=4,
                              episodes=6, resamples=50)
    names = list(tables.blue.names)
    per_cell = len(D.RANDOM_POLICIES) + len(names)
    assert len(rows) == 2 * 2 * per_cell
    assert [r.policy for r in rows[:per_cell]] == list(D.RANDOM_POLICIES) + names
    assert [(r.reds, r.blues, r.ratio) for r in rows[::per_cell]] == [(2, 2, 1.0), (2, 3, 1.5), (3, 3, 1.0), (3, 4, 1.5)]
    for r in rows:
        assert 0.0 <= r.lo <= r.win <= r.hi <= 1.0, r
        assert r.steps > 0
    best = [r for r in rows if r.policy == "random best"]
    assert all(r.episodes == 3 for r in best)  # reported on the held-out half


def test_the_same_seed_gives_the_same_curve(tables, config):
    a = D.difficulty_curve(tables.blue, tables.red, config, reds=(2,), ratios=(1.5,), population=3, episodes=4, resamples=20)
    b = D.difficulty_curve(tables.blue, tables.red, config, reds=(2,), ratios=(1.5,), population=3, episodes=4, resamples=20)
    assert a == b


def test_too_few_episodes_is_refused(tables, config):
    with pytest.raises(ValueError, match="episodes must be >= 2"):
        D.difficulty_curve(tables.blue, tables.red, config, reds=(2,), ratios=(1.0,), episodes=1)


def test_plot_writes_a_png(tmp_path):
    rows = [row(r, w, max(0, w - 0.1), min(1, w + 0.1), policy=p) for r in (10, 30) for p, w in
            (("random mean", 0.1), ("chase", 0.3))]
    D.plot_curve(rows, tmp_path / "curve.png", title="t")
    assert (tmp_path / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_scenario_default_is_a_named_scenario():
    assert SimConfig().scenario in SimConfig.model_fields["scenario"].description


def test_every_scenario_check_names_the_known_ones():
    from hdsl.runtime.config import SCENARIO_NAMES, check_scenario

    assert [check_scenario(n) for n in SCENARIO_NAMES] == list(SCENARIO_NAMES)
    for bad, shown in (("moon", '"moon"'), (3, "3"), (None, "null")):
        with pytest.raises(ValueError, match=f"^no scenario {shown} \\(known: {', '.join(SCENARIO_NAMES)}\\)$"):
            check_scenario(bad)
    with pytest.raises(ValueError, match='scenario: no scenario "moon"'):
        SimConfig(scenario="moon")


def test_the_run_curve_is_cached_and_remeasured_when_its_settings_change(tmp_path, tables, monkeypatch):
    from hdsl.runtime.runconfig import load_run_config

    sets = ["difficulty.reds=[2]", "difficulty.ratios=[1.0]", "difficulty.population=2", "difficulty.episodes=4"]
    cfg = load_run_config("quick", None, sets + ["sim.scenario=dense-ring"])
    calls = []
    real = D.difficulty_curve
    monkeypatch.setattr(D, "difficulty_curve", lambda *a, **k: calls.append(1) or real(*a, **k))
    rows, rises = D.run_curve(cfg, tables.blue, tables.red, tmp_path)
    assert (tmp_path / "curve.png").exists() and (tmp_path / "curve.json").exists()
    again, _ = D.run_curve(cfg, tables.blue, tables.red, tmp_path)
    assert again == rows and len(calls) == 1  # the cached curve, read back exactly
    other = load_run_config("quick", None, sets + ["sim.scenario=dense-ring", "difficulty.episodes=6"])
    D.run_curve(other, tables.blue, tables.red, tmp_path)
    assert len(calls) == 2
    (tmp_path / "curve.json").write_text("{not json")
    D.run_curve(other, tables.blue, tables.red, tmp_path)  # a corrupt cache is measured again, not an error
    assert len(calls) == 3
    off = load_run_config("quick", None, sets + ["difficulty.enabled=false"])
    assert D.run_curve(off, tables.blue, tables.red, tmp_path) is None
