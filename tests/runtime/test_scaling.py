"""The default scenario (and the refit, paper-fit) get no easier as the swarm grows: a cheap slice of the difficulty curve.

`hdslc difficulty` measures the whole curve (R 5..100 x B/R 1.0, 1.3, 1.5);
this slice -- a random population and `chase` at R = 10, 30, 60, B/R 1.5, on
fixed seeds -- is what keeps a later change to a constant, the spawn rule or
the collision test from bringing back the U shape of the `dense-ring`
scenario, where random teams won more often at R = 100 than at R = 10.
"""

from __future__ import annotations

import functools

import pytest

from hdsl.runtime.config import SimConfig
from hdsl.runtime.difficulty import check_monotone, difficulty_curve


@functools.cache
def _tables():
    from hdsl.compiler.table import build_table
    from hdsl.heuristics import library_paths
    from hdsl.runtime.sim import default_red_table

    return build_table(paths=[str(p) for p in library_paths()]), default_red_table()


def _slice(config: SimConfig, reds=(10, 30, 60)):
    blue, red = _tables()
    return difficulty_curve(blue, red, config, reds=reds, ratios=(1.5,), population=24, episodes=24, seed=3,
                            programs=["chase"], resamples=200)


@pytest.mark.parametrize("scenario", ["paper-fit", "wide-ring"])  # the default (the refit) and the calibration before it (docs/simulator.md)
def test_the_scaled_scenarios_get_no_easier_as_they_grow(scenario):
    rows = _slice(SimConfig(scenario=scenario))
    rises = check_monotone(rows, policies=["random mean", "chase"])
    assert rises == [], [str(r) for r in rises]
    for row in rows:
        if row.policy == "random mean" and row.reds >= 20:
            assert row.win <= 0.05, row


@pytest.mark.slow
def test_the_check_sees_the_u_shape_of_the_dense_ring():
    """The check can fail: on the old constants, random teams win far more at R = 100 than at R = 10."""
    rows = _slice(SimConfig(scenario="dense-ring"), reds=(10, 100))
    rises = check_monotone(rows, policies=["random mean"])
    assert [(r.reds_from, r.reds_to) for r in rises] == [(10, 100)]
