"""The marginal screen (runtime/marginal.py) is a real measurement: a renamed copy of a
library heuristic shows no lift, a strong interceptor added to a weak library shows
one, the numbers are deterministic and do not depend on the other candidates of the
table, and bad settings or names are refused before anything is simulated."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hdsl.compiler.table import build_table
from hdsl.heuristics import library_paths
from hdsl.runtime.config import SimConfig
from hdsl.runtime.marginal import (
    MarginalError, MarginalSettings, bootstrap_means, marginal_screen, t_quantile,
)
from hdsl.runtime.sim import default_red_table

# A hand-written interceptor: pure pursuit of the nearest allocated attacker, led by a
# little of its velocity (the lead is the GA's to tune).
HUNTER = """heuristic hunter {
    param lead: float in 0.0..0.5 = 0.1

    let foe = nearest(allocated, self.pos)

    seek foe.pos + foe.vel * lead
}
"""

# Small enough for the suite: 2 cells x 3 replicates x (4 generations x 16 x 8 + 2 x 64)
# = 3,840 episodes an arm, about 2 s a screen after the one compilation.
SMALL = MarginalSettings(cells=((2, 3), (3, 4)), population=16, generations=4, episodes=8, heldout_episodes=64,
                         replicates=3, bootstrap=1000)
WEAK = ["straight", "circle"]
WITH_CHASE = ["straight", "circle", "chase"]


@pytest.fixture(scope="module")
def table():
    """straight, chase, circle (shipped), chase_copy (chase renamed) and hunter: one table, one compilation."""
    paths = [str(p) for p in library_paths() if p.stem in ("straight", "circle", "chase")]
    chase = next(p for p in paths if p.endswith("chase.hdsl"))
    with open(chase, encoding="utf-8") as fh:
        copy = fh.read().replace("heuristic chase", "heuristic chase_copy")
    assert "heuristic chase_copy" in copy
    return build_table(paths=paths, sources=[("chase_copy.hdsl", copy), ("hunter.hdsl", HUNTER)])


def _screen(table, base, candidates, settings=SMALL):
    return marginal_screen(table, base, candidates, SimConfig(), default_red_table(), settings)


@pytest.fixture(scope="module")
def copy_screen(table):
    return _screen(table, WITH_CHASE, ["chase_copy"])


@pytest.fixture(scope="module")
def strong_screen(table):
    return _screen(table, WEAK, ["hunter"])


def test_a_renamed_copy_of_a_library_heuristic_shows_no_lift(copy_screen):
    # Measured with SMALL at seeds 0..7: lifts -0.007..+0.052, every interval about
    # +-0.05..0.11 wide and containing 0 (seed 0: +0.036 [-0.042, +0.115]). Without the
    # homogeneous seed teams the same copy averaged +0.085 (the GA meets chase-like
    # genes twice as often). An interval over the held-out episodes alone (replicates
    # fixed, z = 1.96) called the copy a gain at 3 of those 8 seeds, seed 0 among them
    # ([+0.010, +0.063]), and at 7 of 8 without the seed teams: this test fails if the
    # interval loses the GA's run-to-run variation.
    (c,) = copy_screen.candidates
    assert c.name == "chase_copy"
    assert c.verdict == "no-lift", c.to_json()
    assert c.lo <= 0.0 <= c.hi
    assert c.lo < c.lift < c.hi and c.hi - c.lo > 0.02  # a real interval, not a point
    assert 0.0 <= c.pick_rate <= 1.0
    assert c.df == len(SMALL.cells) * (SMALL.replicates - 1)
    for cell in c.per_cell:
        assert cell["lo"] <= cell["lift"] <= cell["hi"] and 0.0 <= cell["pick_rate"] <= 1.0
        assert math.isclose(cell["lift"], cell["with"] - cell["without"], abs_tol=1e-5)
    # the library's scoreboard: chase carries the teams
    assert copy_screen.base["names"] == WITH_CHASE
    usage = copy_screen.base["usage"]
    assert math.isclose(sum(usage.values()), 1.0, abs_tol=1e-5) and max(usage, key=usage.get) == "chase"


def test_a_strong_candidate_shows_a_lift_and_is_picked(strong_screen):
    # Measured with SMALL at seeds 0..7: straight and circle alone win 0.000-0.007 of
    # the held-out episodes; with hunter the lift is +0.73..+0.84, its interval's low
    # end +0.62 or more, and the top teams run hunter in 90-100% of their blue slots.
    # (Seed 0: +0.809 [+0.716, +0.901], pick rate 1.00.)
    (c,) = strong_screen.candidates
    assert strong_screen.base["top10"] < 0.05
    assert c.verdict == "helps", c.to_json()
    assert c.lo > 0.3 and c.lift > 0.5
    assert c.pick_rate > 0.7
    assert all(cell["lift"] > 0.3 and cell["pick_rate"] > 0.5 for cell in c.per_cell)
    assert [cell["cell"] for cell in c.per_cell] == ["2x3", "3x4"]
    assert strong_screen.episodes == SMALL.episodes_for(1) == 2 * 2 * 3 * (4 * 16 * 8 + 2 * 64)


def test_the_same_seed_gives_the_same_numbers(table, copy_screen):
    again = _screen(table, WITH_CHASE, ["chase_copy"])
    assert again.candidates[0].to_json() == copy_screen.candidates[0].to_json()
    assert again.base == copy_screen.base
    other = _screen(table, WITH_CHASE, ["chase_copy"], replace(SMALL, seed=1))
    assert other.candidates[0].to_json() != copy_screen.candidates[0].to_json()


def test_a_candidates_numbers_do_not_depend_on_the_others(table, copy_screen):
    """Screened with hunter beside it, chase_copy and the library get the same numbers as alone."""
    both = _screen(table, WITH_CHASE, ["chase_copy", "hunter"])
    assert [c.name for c in both.candidates] == ["chase_copy", "hunter"]
    alone = copy_screen.candidates[0].to_json()
    together = both.candidates[0].to_json()
    # the bootstrap draws are shared, so the intervals agree too
    assert together == alone
    assert both.base == {**copy_screen.base, "episodes": both.base["episodes"]}
    assert both.episodes == SMALL.episodes_for(2)


@pytest.mark.parametrize("change, words", [
    (dict(cells=((2, 3), (0, 4))), "outside the screening range"),
    (dict(cells=((2, 3), (3, 40))), "outside the screening range"),
    (dict(cells=()), "at least one"),
    (dict(cells=((2, 3), (2, 3))), "given twice"),
    (dict(replicates=0), "replicates"),
    (dict(replicates=1), "at least two GA runs"),
    (dict(population=1), "population"),
    (dict(generations=0), "generations"),
    (dict(heldout_episodes=0), "heldout_episodes"),
    (dict(confidence=1.0), "confidence"),
    (dict(mutation=1.5), "mutation"),
])
def test_bad_settings_are_refused_before_simulating(table, change, words):
    with pytest.raises(ValueError, match=words) as err:
        _screen(table, WEAK, ["hunter"], replace(SMALL, **change))
    assert isinstance(err.value, MarginalError)


@pytest.mark.parametrize("base, candidates, words", [
    (WEAK, ["nope"], "candidate 'nope' is not in the table"),
    (["straight", "missing"], ["hunter"], "base 'missing' is not in the table"),
    ([], ["hunter"], "library is empty"),
    (WEAK, ["circle"], "already in the base library"),
    (WEAK, ["hunter", "hunter"], "given twice"),
    ("straight", ["hunter"], "not one string"),
])
def test_bad_names_are_refused(table, base, candidates, words):
    with pytest.raises(MarginalError, match=words):
        _screen(table, base, candidates)


def test_a_population_too_small_for_the_seed_teams_is_refused(table):
    with pytest.raises(MarginalError, match="homogeneous seed team"):
        _screen(table, WITH_CHASE, ["hunter"], replace(SMALL, population=3))


def test_t_quantiles():
    assert t_quantile(0.95, 1) == pytest.approx(12.7062, abs=1e-3)
    assert t_quantile(0.95, 3) == pytest.approx(3.1824, abs=1e-3)
    assert t_quantile(0.95, 10) == pytest.approx(2.2281, abs=1e-3)
    assert t_quantile(0.99, 4) == pytest.approx(4.6041, abs=1e-3)
    assert t_quantile(0.95, 2000) == pytest.approx(1.9612, abs=1e-3)


def test_the_bootstrap_measures_the_replicates_spread_without_shrinking_it():
    """Replicate means 0.2, 0.4 (no episode noise): the mean's standard error is
    s / sqrt(K) = 0.1; the plain bootstrap would give 0.1 / sqrt(2)."""
    y = np.zeros((1, 2, 50))
    y[0, 0] = 0.2
    y[0, 1] = 0.4
    boots = bootstrap_means(y, 4000, np.random.default_rng(0))
    assert boots.shape == (4000, 1)
    assert np.std(boots[:, 0], ddof=1) == pytest.approx(0.1, rel=0.05)
    assert np.mean(boots[:, 0]) == pytest.approx(0.3, abs=0.01)


def test_the_api_wrapper_gives_the_same_screen(table, strong_screen):
    import hdsl

    from_api = hdsl.marginal_screen(table, "hunter", base=WEAK, settings=SMALL)
    assert [c.to_json() for c in from_api.candidates] == [c.to_json() for c in strong_screen.candidates]
    assert from_api.base == strong_screen.base
    # a mapping of settings, and the default base (every program that is not a candidate)
    as_map = {f: getattr(SMALL, f) for f in ("cells", "population", "generations", "episodes", "heldout_episodes",
                                             "replicates", "bootstrap")}
    with pytest.raises(hdsl.UserError, match="settings"):
        hdsl.marginal_screen(table, ["hunter"], settings={**as_map, "populaton": 8})
    with pytest.raises(hdsl.UserError, match="table"):
        hdsl.marginal_screen("straight.hdsl", ["hunter"])
    with pytest.raises(hdsl.UserError, match="missing"):
        hdsl.marginal_screen(table, ["missing"], settings=as_map)
