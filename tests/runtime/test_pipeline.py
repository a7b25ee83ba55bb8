"""Stages 2-4 pieces: assembly, the paper's refinement and its variants, honest selection, paired intervals."""

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdsl.runtime import dp
from hdsl.runtime.library import Library
from hdsl.runtime.pipeline import scenario_blues
from hdsl.runtime.selection import compare, ordering_holds, paired_interval, select, shrunk_rates, validation_budget
from hdsl.runtime.stage2 import cell_table
from hdsl.runtime.stage3 import assemble
from hdsl.runtime.stage4 import Candidate, fit_members, model_sample, mutate_one_group, refine, swap_one_group
from hdsl.runtime.runconfig import coverable


def lib(r, b, L=3, w=None, n_int=2, n_float=3, seed=0):
    rng = np.random.default_rng(seed + 10 * r + b)
    return Library(r, b, rng.integers(0, 11, (L, b)).astype(np.int32), rng.integers(0, 5, (L, b)).astype(np.int32),
                   rng.integers(0, 1000, (L, b, n_int)).astype(np.int32), rng.random((L, b, n_float)).astype(np.float32),
                   np.array(w if w is not None else [0.5] * L, float))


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


def test_a_swap_replaces_exactly_one_group(libs):
    libs[(3, 4)].w[:] = [0.5, 0.0, 1.0]  # member 0 is the parent's; only 2 can replace it
    libs[(2, 3)].w[:] = [0.5, 1.0, 0.0]
    arrays, used = assemble(np.random.default_rng(0), dp.Allocation(((3, 4), (2, 3)), 0.2), libs, 5, "sub",
                            fixed={0: 0, 1: 0})
    parent = Candidate(arrays, used)
    for seed in range(10):
        child, child_used = swap_one_group(np.random.default_rng(seed), parent, libs, 5)
        changed = [a != b for a, b in zip(used, child_used)]
        assert sum(changed) == 1
        assert child["group_sizes"].tolist() == arrays["group_sizes"].tolist()
        gi = changed.index(True)
        assert child_used[gi][2] == (2 if gi == 0 else 1)


def test_a_mutant_changes_one_group_and_earns_its_members_no_credit(libs):
    from hdsl.runtime.ga import GAParams

    arrays, used = assemble(np.random.default_rng(0), dp.Allocation(((3, 4), (2, 3)), 0.2), libs, 5, "sub")
    parent = Candidate(arrays, used)
    params = GAParams(mutation=0.3, n_heuristics=11, n_warehouses=5)
    for seed in range(10):
        child, child_used = mutate_one_group(np.random.default_rng(seed), parent, params)
        gi = [u[2] for u in child_used].index(-1)
        inside = child["squad"] == gi
        diff = np.zeros(len(inside), bool)
        for f in ("hid", "warehouse", "igenes", "fgenes"):
            d = np.asarray(child[f] != arrays[f])
            diff |= d.reshape(len(inside), -1).any(axis=1)
        assert diff.any() and not diff[~inside].any()  # something changed, and only in that group
        assert child_used[1 - gi] == used[1 - gi]
    before = {c: lib.w.copy() for c, lib in libs.items()}
    refine(libs, [child_used], [2], np.array([32]), 32, prior_k=200.0, attribution="full")
    r, b, _ = used[gi]
    np.testing.assert_array_equal(libs[(r, b)].w, before[(r, b)])  # the mutated group's cell: untouched


def _additive_pool(libs, effects, n_teams, episodes, seed):
    """Teams of allocation ((3, 4), (2, 3)) with random members, their wins drawn from
    rate = 0.4 + effects[(3, 4)][j0] + effects[(2, 3)][j1]."""
    rng = np.random.default_rng(seed)
    alloc = dp.Allocation(((3, 4), (2, 3)), 0.5)
    pool = []
    for _ in range(n_teams):
        fixed = {0: int(rng.integers(3)), 1: int(rng.integers(3))}
        arrays, used = assemble(rng, alloc, libs, 2, "sub", fixed=fixed)
        rate = 0.4 + effects[(3, 4)][fixed[0]] + effects[(2, 3)][fixed[1]]
        pool.append(Candidate(arrays, used, wins=int(rng.binomial(episodes, rate)), episodes=episodes))
    return alloc, pool


def test_the_member_model_recovers_additive_effects(libs):
    effects = {(3, 4): [0.0, 0.2, -0.1], (2, 3): [0.15, 0.0, 0.0]}
    _, pool = _additive_pool(libs, effects, n_teams=120, episodes=48, seed=0)
    model = fit_members(pool, libs)
    for cell, eff in effects.items():
        cols = [model.index[(*cell, j)] for j in range(3)]
        fitted = model.mean[cols]
        assert int(np.argmax(fitted)) == int(np.argmax(eff))
        # contrasts within a cell are identified (the levels are not: the intercept absorbs them)
        np.testing.assert_allclose(fitted - fitted[0], np.array(eff) - eff[0], atol=0.05)
        for j in (1, 2):
            c = np.zeros(len(model.mean))
            c[cols[j]], c[cols[0]] = 1.0, -1.0
            assert np.sqrt(c @ model.cov @ c) < 0.05


def test_thompson_sampling_favours_the_best_members_and_explores_unplayed_ones(libs):
    effects = {(3, 4): [0.0, 0.2, -0.1], (2, 3): [0.15, 0.0, 0.0]}
    alloc, pool = _additive_pool(libs, effects, n_teams=120, episodes=48, seed=1)
    model = fit_members(pool, libs)
    rng = np.random.default_rng(2)
    picks = np.array([[j for _, _, j in model_sample(rng, alloc, libs, 2, model)[1]] for _ in range(200)])
    assert np.mean(picks[:, 0] == 1) > 0.9 and np.mean(picks[:, 1] == 0) > 0.9
    never_played = fit_members([c for c in pool if c.used[0][2] != 1], libs)  # member 1 of (3, 4) unseen: prior N(0, sd)
    picks = [model_sample(rng, alloc, libs, 2, never_played)[1][0][2] for _ in range(200)]
    assert 0 < np.mean(np.array(picks) == 1) < 1


def test_the_papers_refinement_accumulates_and_takes_the_prior_once(libs):
    """w = K/(n+K) w1 + n/(n+K) w_obs with n and w_obs over every round so far, w1 the Stage 1 estimate."""
    w1 = libs[(2, 3)].prior[0]
    refine(libs, [[(2, 3, 0), (3, 4, 1)], [(2, 3, 0)]], [2, 1], np.array([16, 32]), 32, prior_k=200.0, attribution="full")
    n, w_obs = 64, (16 + 32) / 64
    assert libs[(2, 3)].w[0] == pytest.approx(200 / (n + 200) * w1 + n / (n + 200) * w_obs)
    assert libs[(2, 3)].w[1] == libs[(2, 3)].prior[1]  # unused: unchanged
    refine(libs, [[(2, 3, 0)]], [1], np.array([0]), 32, prior_k=200.0, attribution="full")  # a second round
    n, w_obs = 96, (16 + 32 + 0) / 96
    assert libs[(2, 3)].w[0] == pytest.approx(200 / (n + 200) * w1 + n / (n + 200) * w_obs)
    assert libs[(2, 3)].n[0] == 96


def test_per_round_refinement_reapplies_the_shrinkage_to_the_refined_value(libs):
    w1 = libs[(2, 3)].prior[0]
    refine(libs, [[(2, 3, 0)]], [1], np.array([32]), 32, prior_k=200.0, attribution="full", refinement="per_round")
    w_a = 200 / 232 * w1 + 32 / 232 * 1.0
    assert libs[(2, 3)].w[0] == pytest.approx(w_a)
    refine(libs, [[(2, 3, 0)]], [1], np.array([0]), 32, prior_k=200.0, attribution="full", refinement="per_round")
    assert libs[(2, 3)].w[0] == pytest.approx(200 / 232 * w_a)  # the prior's weight decays geometrically
    # the paper's rule, on the same evidence, weighs the two rounds equally
    fresh = {(2, 3): lib(2, 3, w=[0.9, 0.1, 0.1])}
    for wins in (32, 0):
        refine(fresh, [[(2, 3, 0)]], [1], np.array([wins]), 32, prior_k=200.0, attribution="full")
    assert fresh[(2, 3)].w[0] == pytest.approx(200 / 264 * w1 + 64 / 264 * 0.5)


def test_evaluations_as_the_unit_of_n(libs):
    w1 = libs[(1, 1)].prior[0]
    refine(libs, [[(1, 1, 0)]], [1], np.array([8]), 32, prior_k=2.0, attribution="full", count="evaluations")
    assert libs[(1, 1)].n[0] == 1
    assert libs[(1, 1)].w[0] == pytest.approx(2 / 3 * w1 + 1 / 3 * 0.25)


def test_share_attribution_takes_the_group_root(libs):
    refine(libs, [[(1, 1, 0), (2, 3, 2)]], [2], np.array([16]), 64, prior_k=1e-9, attribution="share")
    assert libs[(1, 1)].w[0] == pytest.approx(0.5, abs=1e-6)  # sqrt(16/64)


def test_cell_table_feeds_the_dp(libs):
    p = cell_table(libs, k=3, b_max=4)
    assert p.shape == (3, 4) and p[1, 2] == pytest.approx(0.9) and np.isnan(p[0, 1])  # no library: left out
    best = dp.solve(p, 3, 4, k=3, b_max=4)[0]
    assert dp.validate(p, best) == pytest.approx(best.value)


def test_untried_cells_keep_the_heldout_value_in_the_refined_table(libs):
    base = np.full((3, 4), 0.7)
    refine(libs, [[(2, 3, 1)]], [1], np.array([0]), 32, prior_k=200.0, attribution="full")
    p = cell_table(libs, k=3, b_max=4, base=base)
    assert p[0, 0] == 0.7 and p[2, 3] == 0.7  # (1, 1) and (3, 4): no full-scenario evidence yet
    assert p[1, 2] == pytest.approx(libs[(2, 3)].w.max())


def test_scenario_sizes():
    assert scenario_blues(10, 1.3) == 13 and scenario_blues(10, 1.5) == 15 and scenario_blues(30, 1.5) == 45


# ---------------------------------------------------------------- selection and intervals


class RateEvaluator:
    """A stand-in for the simulator: chromosome i (its hid[0]) wins episode e iff u(key, e) < rate[i]."""

    def __init__(self, rates):
        self.rates = np.asarray(rates, float)
        self.calls = []

    def outcomes(self, key, pop, n):
        ids = np.asarray(pop.hid)[:, 0]
        self.calls.append((key, ids.tolist(), n))
        u = np.random.default_rng(np.asarray(jax.random.key_data(key)).tolist()).random(n)
        return u[None, :] < self.rates[ids][:, None]

    def wins(self, key, pop, n):
        return self.outcomes(key, pop, n).sum(axis=1)


def _pop(n):
    from hdsl.runtime.chromosome import Chromosome
    import jax.numpy as jnp

    z = jnp.zeros((n, 1), jnp.int32)
    return Chromosome(jnp.arange(n, dtype=jnp.int32)[:, None], z, jnp.zeros((n, 1, 0), jnp.int32),
                      jnp.zeros((n, 1, 0), jnp.float32), z, jnp.ones((n, 1), jnp.int32), n_reds=1)


def test_selection_reranks_the_shortlist_on_validation_episodes():
    # training says 0 is best by a hair; its true rate is the worst of the shortlist
    ev = RateEvaluator([0.05, 0.9, 0.5, 0.1, 0.1, 0.1])
    train_wins, train_eps = np.array([17, 16, 10, 1, 0, 0]), np.full(6, 32)
    idx, info = select(ev, jax.random.key(7), _pop(6), train_wins, train_eps, top=1, val_episodes=400)
    assert idx.tolist() == [1]
    assert info["shortlist"] == 4 and ev.calls[0][1] == [0, 1, 2, 3]


def test_the_race_ranks_on_validation_alone_not_on_biased_training_evidence():
    # 0's training rate (from a biased, much-selected history) is far above its true 0.3; 1 is truly better.
    # Pooled with training, 0 would lead after the race: (3000 + 360) / 4400 = 0.76 against (10 + 720) / 1232 = 0.59.
    ev = RateEvaluator([0.3, 0.6, 0.1, 0.1])
    idx, info = select(ev, jax.random.key(1), _pop(4), np.array([3000, 10, 0, 0]), np.array([3200, 32, 32, 32]),
                       top=1, val_episodes=400)
    assert idx.tolist() == [1]
    assert info["chosen_training"] == [10, 32] and info["chosen_episodes"] == 1200


def test_shrinkage_trusts_long_evidence_over_a_lucky_newcomer():
    rng = np.random.default_rng(0)
    eps = np.full(60, 32)
    wins = rng.binomial(32, 0.3, 60)
    wins[0], wins[1] = 23, 208  # newcomer 0.72 on 32 episodes; veteran 0.65 on 320
    eps[1] = 320
    est = shrunk_rates(wins, eps)
    assert est[1] > est[0]
    same = shrunk_rates(wins[2:], eps[2:])  # equal episodes: the raw order
    assert (np.argsort(-same, kind="stable") == np.argsort(-(wins[2:] / 32), kind="stable")).all()


def test_selection_spends_at_most_its_validation_budget():
    ev = RateEvaluator(np.linspace(0, 1, 40))
    _, info = select(ev, jax.random.key(3), _pop(40), np.arange(40), np.full(40, 40), top=4, val_episodes=50)
    assert info["validation_episodes"] == sum(len(ids) * n for _, ids, n in ev.calls) == validation_budget(4, 50)


def test_selection_never_uses_more_than_its_shortlist():
    ev = RateEvaluator(np.linspace(0, 1, 40))
    idx, info = select(ev, jax.random.key(3), _pop(40), np.arange(40)[::-1], np.full(40, 40), top=3, val_episodes=50)
    assert len(idx) == 3 and set(idx.tolist()) <= set(range(8))


def test_paired_interval_on_identical_and_dominating_results():
    rng = np.random.default_rng(0)
    a = rng.random(500) < 0.4
    same = paired_interval(a, a, 500, 0)
    assert same["diff"] == 0 and same["ci95"] == [0.0, 0.0] and same["verdict"] == "≈"
    better = a | (rng.random(500) < 0.3)
    up = paired_interval(better, a, 500, 0)
    assert up["diff"] > 0 and up["ci95"][0] > 0 and up["verdict"] == ">"
    assert paired_interval(a, better, 500, 0)["verdict"] == "<"


def test_the_ordering_needs_stage3_strictly_above_the_ga():
    rng = np.random.default_rng(1)
    good = (rng.random((4, 400)) < 0.6)
    bad = (rng.random((4, 400)) < 0.05)
    outcomes = {"stage4": good, "stage3": good, "ga": bad, "random": bad, "ga_matched": bad}
    assert ordering_holds(compare(outcomes, 300, 0))
    outcomes["stage3"] = bad
    assert not ordering_holds(compare(outcomes, 300, 0))


def test_compare_against_random_too_and_earlier_pairs_keep_their_intervals():
    rng = np.random.default_rng(2)
    outcomes = {m: rng.random((3, 300)) < p for m, p in
                (("stage4", 0.7), ("stage3", 0.6), ("ga", 0.3), ("random", 0.05), ("ga_matched", 0.3))}
    res = compare(outcomes, 400, 7)
    assert res["stage3-random"]["best"]["verdict"] == ">" and res["stage4-random"]["top10"]["verdict"] == ">"
    # the pair's bootstrap seed is its position, so the first pairs' intervals are what they were before the random pairs
    first = paired_interval(outcomes["stage4"][0], outcomes["stage3"][0], 400, 7000)
    assert res["stage4-stage3"]["best"] == first
    # a pair whose methods are missing is left out, not failed
    assert "stage3-random" not in compare({k: v for k, v in outcomes.items() if k != "random"}, 100, 0)


# ---------------------------------------------------------------- feasibility, as the config check sees it


@settings(max_examples=150, deadline=None)
@given(st.integers(1, 15), st.integers(1, 40), st.integers(1, 5), st.integers(1, 8))
def test_config_feasibility_agrees_with_the_dp(R, B, k, b_max):
    """coverable() (checked when the config is read) says yes exactly when the DP finds an allocation."""
    try:
        dp.solve(np.full((k, b_max), 0.5), R, B, k=k, b_max=b_max)
        found = True
    except dp.InfeasibleError:
        found = False
    assert coverable(R, B, (1, k), (1, b_max)) == found


def test_feasibility_respects_cells_that_start_above_one():
    assert coverable(4, 4, (2, 2), (2, 2))  # two 2v2 groups
    assert coverable(3, 3, (2, 5), (1, 8))  # one group of 3
    assert not coverable(3, 3, (2, 2), (1, 8))  # 3 reds do not split into pairs
    assert not coverable(4, 3, (2, 2), (2, 2))
