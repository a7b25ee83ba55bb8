"""Stages 3-4 pieces: assembly, refinement, the DP table fed from library estimates."""

import numpy as np
import pytest

from hdsl.runtime import dp
from hdsl.runtime.pipeline import Library, assemble, cell_table, refine, scenario_blues


def lib(r, b, L=3, w=None, n_int=2, n_float=3, seed=0):
    rng = np.random.default_rng(seed + 10 * r + b)
    return Library(r, b, rng.integers(0, 11, (L, b)).astype(np.int32), rng.integers(0, 5, (L, b)).astype(np.int32),
                   rng.integers(0, 1000, (L, b, n_int)).astype(np.int32), rng.random((L, b, n_float)).astype(np.float32),
                   np.array(w if w is not None else [0.5] * L, float), np.full(L, 64.0))


@pytest.fixture
def libs():
    return {(2, 3): lib(2, 3, w=[0.9, 0.1, 0.1]), (3, 4): lib(3, 4), (1, 1): lib(1, 1)}


def test_assembly_concatenates_sub_chromosomes_with_their_allocation(libs):
    alloc = dp.Allocation(((3, 4), (2, 3)), 0.2)
    arrays, used = assemble(np.random.default_rng(0), alloc, libs, n_groups_max=5, mode="sub")
    assert arrays["hid"].shape == (7,)
    assert arrays["squad"].tolist() == [0, 0, 0, 0, 1, 1, 1]
    assert arrays["group_sizes"].tolist() == [3, 2, 0, 0, 0]
    (r0, b0, j0), (r1, b1, j1) = used
    assert (r0, b0, r1, b1) == (3, 4, 2, 3)
    np.testing.assert_array_equal(arrays["hid"][:4], libs[(3, 4)].hid[j0])
    np.testing.assert_array_equal(arrays["fgenes"][4:], libs[(2, 3)].fgenes[j1])


def test_sampling_follows_the_estimates(libs):
    alloc = dp.Allocation(((2, 3),), 0.9)
    rng = np.random.default_rng(1)
    picks = [assemble(rng, alloc, libs, 2, "sub")[1][0][2] for _ in range(2000)]
    share = np.mean(np.array(picks) == 0)
    assert abs(share - 0.9 / 1.1) < 0.04


def test_gene_level_sampling_mixes_members(libs):
    alloc = dp.Allocation(((3, 4),), 0.5)
    rng = np.random.default_rng(2)
    mixed = 0
    for _ in range(50):
        arrays, used = assemble(rng, alloc, libs, 1, "gene")
        mixed += len({j for _, _, j in used}) > 1
    assert mixed > 25


def test_refinement_is_the_papers_shrinkage(libs):
    w_old = libs[(2, 3)].w.copy()
    used = [[(2, 3, 0), (3, 4, 1)], [(2, 3, 0)]]
    wins = np.array([16, 32])
    refine(libs, used, [2, 1], wins, 32, prior_k=200.0, attribution="full")
    n = 64  # two chromosomes x 32 episodes used member (2,3,0)
    w_obs = (16 + 32) / 64
    assert libs[(2, 3)].w[0] == pytest.approx(200 / (n + 200) * w_old[0] + n / (n + 200) * w_obs)
    assert libs[(2, 3)].w[1] == w_old[1]  # unused: unchanged
    assert libs[(3, 4)].w[1] == pytest.approx(200 / 232 * 0.5 + 32 / 232 * 0.5)


def test_share_attribution_takes_the_group_root(libs):
    refine(libs, [[(1, 1, 0), (2, 3, 2)]], [2], np.array([16]), 64, prior_k=1e-9, attribution="share")
    assert libs[(1, 1)].w[0] == pytest.approx(0.5, abs=1e-6)  # sqrt(16/64)


def test_cell_table_feeds_the_dp(libs):
    p = cell_table(libs, k=3, b_max=4)
    assert p.shape == (3, 4) and p[1, 2] == pytest.approx(0.9) and p[0, 1] == 0.0
    best = dp.solve(p, 3, 4, k=3, b_max=4)[0]
    assert dp.validate(p, best) == pytest.approx(best.value)


def test_scenario_sizes():
    assert scenario_blues(10, 1.3) == 13 and scenario_blues(10, 1.5) == 15 and scenario_blues(30, 1.5) == 45
