"""bench/sim.py's NumPy baseline on every core: the episodes are split over the
processes and every one is run once, with the same model as the one-core run."""

from __future__ import annotations

import numpy as np
import pytest

from hdsl.runtime.config import SimConfig

from .conftest import load_bench


@pytest.mark.parametrize("scenario", ["paper-fit", "dense-ring"])
def test_numpy_all_cores_runs_every_episode_once(library, scenario):
    bench = load_bench("sim")
    blue, _ = library
    config = SimConfig(scenario=scenario)
    pop = bench.random_chromosomes(blue, 2, 3, 4, 0, config.n_warehouses)
    pool = bench.NumpyPool(2)
    try:
        r = pool.run(config, 2, 3, pop, 37, seed=5)
    finally:
        pool.close()
    assert r["episodes"] == 37 and r["processes"] == 2
    assert r["agent_steps"] == round(r["mean_steps"] * 37 * 5)
    one = bench.time_numpy(config, 2, 3, pop, 64, 5)
    assert abs(r["mean_steps"] - one["mean_steps"]) < 25  # same model, other launches
    assert np.isfinite(r["rate"]) and r["rate"] > 0
