"""hdsl.evolve and hdsl.run end to end on a tiny config (slow: two compilations of the simulator)."""

from __future__ import annotations

import pytest

import hdsl

TINY = [
    "ga.population=4", "ga.generations=1", "ga.episodes=2", "stage1.reds=[1,2]", "stage1.blues=[1,3]",
    "stage1.library=2", "stage1.reeval_episodes=4", "stage1.table_episodes=4",
    "pipeline.reds=[2]", "pipeline.ratios=[1.5]", "pipeline.population=4", "pipeline.episodes=2", "pipeline.rounds=1",
    "pipeline.heldout_episodes=8", "pipeline.validation_episodes=4", "pipeline.baseline_population=4",
    "pipeline.bootstrap=100", "pipeline.allocations=2",
]


@pytest.mark.slow
def test_run_through_the_api(tmp_path):
    cfg = hdsl.config("quick", overrides=TINY)
    s1 = hdsl.evolve(cfg, tmp_path, cells=[(1, 1)])
    assert set(s1["results"]) == {(1, 1)}
    results = hdsl.run(cfg, tmp_path)  # Stage 1 resumes (cell 1x1 is reused), then Stages 2-4
    assert set(results) == {(2, 1.5)}
    r = results[(2, 1.5)]
    assert r["blues"] == 3 and {"random", "stage3", "stage4"} <= set(r["methods"])
    p = hdsl.load_ptable(tmp_path)
    assert p.shape == (2, 3)
    assert hdsl.allocate(p, reds=2, blues=3)[0].blues == 3
