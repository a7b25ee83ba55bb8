"""The GA operators do what the paper's operators do, and the GA beats random search."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hdsl.runtime import ga
from hdsl.runtime.chromosome import INT_GENE_SPAN, random_population


def params(**kw):
    base = dict(population=64, n_blues=5, n_reds=3, n_heuristics=11, n_int=2, n_float=3, n_warehouses=4)
    base.update(kw)
    return ga.GAParams(**base)


def test_elites_survive_unchanged():
    p = params()
    state = ga.init(jax.random.key(0), p)
    fitness = jax.random.uniform(jax.random.key(1), (p.population,))
    state = ga.tell(state, state.population, fitness, p)
    nxt = ga.ask(jax.random.key(2), state, p)
    top = np.argsort(-np.asarray(fitness), kind="stable")[: p.n_elites]
    for leaf_new, leaf_old in zip(jax.tree_util.tree_leaves(nxt), jax.tree_util.tree_leaves(state.population)):
        np.testing.assert_array_equal(np.asarray(leaf_new)[: p.n_elites], np.asarray(leaf_old)[top])
    assert p.n_elites == 13  # ceil(0.2 * 64)


def test_crossover_exchanges_exactly_the_tail():
    pop = random_population(jax.random.key(3), 2, 6, 3, 11, 2, 3, 4)
    a1 = jax.tree_util.tree_map(lambda x: np.asarray(x)[:1], pop)  # batches of one
    b1 = jax.tree_util.tree_map(lambda x: np.asarray(x)[1:], pop)
    a = jax.tree_util.tree_map(lambda x: x[0], a1)
    b = jax.tree_util.tree_map(lambda x: x[0], b1)
    seen_cuts = set()
    for s in range(40):
        child = jax.tree_util.tree_map(lambda x: x[0], ga.crossover(ga.rng(jax.random.key(s)), a1, b1, rate=1.0))
        from_b = np.asarray(child.hid) == np.asarray(b.hid)
        from_a = np.asarray(child.hid) == np.asarray(a.hid)
        # find the cut: the first agent taken from b in every field at once
        same_b = np.all([np.all(np.asarray(getattr(child, f)).reshape(6, -1) == np.asarray(getattr(b, f)).reshape(6, -1), axis=1)
                         for f in ("hid", "warehouse", "igenes", "fgenes")], axis=0)
        same_a = np.all([np.all(np.asarray(getattr(child, f)).reshape(6, -1) == np.asarray(getattr(a, f)).reshape(6, -1), axis=1)
                         for f in ("hid", "warehouse", "igenes", "fgenes")], axis=0)
        cut = int(np.argmax(same_b & ~same_a)) if np.any(same_b & ~same_a) else 6
        assert 1 <= cut <= 5
        assert same_a[:cut].all() and same_b[cut:].all()
        seen_cuts.add(cut)
        del from_a, from_b
    assert len(seen_cuts) >= 4  # the cut point varies
    copy = ga.crossover(ga.rng(jax.random.key(0)), a1, b1, rate=0.0)
    np.testing.assert_array_equal(np.asarray(copy.hid), np.asarray(a1.hid))


def test_mutation_rate_matches_setting():
    p = params(mutation=0.1, n_blues=8, n_int=3, n_float=4)
    pop = jax.tree_util.tree_map(np.asarray, random_population(jax.random.key(5), 400, 8, 3, 11, 3, 4, 4))
    mutated = ga.mutate(ga.rng(jax.random.key(6)), pop, p)
    # float genes: a resample is a change with probability 1
    changed = np.mean(np.asarray(mutated.fgenes) != np.asarray(pop.fgenes))
    n = 400 * 8 * 4
    assert abs(changed - 0.1) < 4 * np.sqrt(0.1 * 0.9 / n)
    # int genes: a resample lands on the same value with probability 1/SPAN
    changed_i = np.mean(np.asarray(mutated.igenes) != np.asarray(pop.igenes))
    assert abs(changed_i - 0.1) < 4 * np.sqrt(0.1 * 0.9 / (400 * 8 * 3))
    assert np.asarray(mutated.igenes).dtype == np.int32 and np.all((np.asarray(mutated.igenes) >= 0) & (np.asarray(mutated.igenes) < INT_GENE_SPAN))
    # heuristic ids: changed with probability 0.1 * 10/11
    changed_h = np.mean(np.asarray(mutated.hid) != np.asarray(pop.hid))
    assert abs(changed_h - 0.1 * 10 / 11) < 4 * np.sqrt(0.09 * 0.91 / 3200)


def test_tournament_selects_fitter_parents():
    fitness = np.arange(1000, dtype=np.float32) / 1000
    picks = ga.tournament(ga.rng(jax.random.key(7)), fitness, 20000, 2)
    # the expected winner of a 2-tournament of U[0,1] fitness has mean 2/3
    assert abs(float(fitness[picks].mean()) - 2 / 3) < 0.01
    picks4 = ga.tournament(ga.rng(jax.random.key(8)), fitness, 20000, 4)
    assert float(fitness[picks4].mean()) > float(fitness[picks].mean()) + 0.1


def _toy_fitness(pop):
    # reward heuristic 3 and float genes near 0.7, in every agent
    h = (pop.hid == 3).mean(axis=1)
    f = 1.0 - jnp.abs(pop.fgenes - 0.7).mean(axis=(1, 2))
    return h + f


def test_ga_beats_random_search_at_equal_budget():
    p = params(population=64, n_blues=4)
    gens = 25
    state = ga.init(jax.random.key(11), p)
    pop = state.population
    for g in range(gens):
        state = ga.tell(state, pop, _toy_fitness(pop), p)
        pop = ga.ask(jax.random.fold_in(jax.random.key(12), g), state, p)
    best_ga = float(state.best_fitness)
    rand = random_population(jax.random.key(13), p.population * gens, 4, 3, 11, 2, 3, 4)
    best_random = float(_toy_fitness(rand).max())
    assert best_ga > best_random + 0.2


def test_same_seed_same_run():
    def run(seed):
        p = params(population=32)
        state = ga.init(jax.random.key(seed), p)
        pop = state.population
        for g in range(5):
            state = ga.tell(state, pop, _toy_fitness(pop), p)
            pop = ga.ask(jax.random.fold_in(jax.random.key(seed), g), state, p)
        return np.asarray(pop.hid), np.asarray(pop.fgenes)

    a, b = run(3), run(3)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(run(4)[1], a[1])


@pytest.mark.parametrize("n_blues", [1, 2])
def test_tiny_teams(n_blues):
    p = params(population=8, n_blues=n_blues)
    state = ga.init(jax.random.key(0), p)
    state = ga.tell(state, state.population, jnp.arange(8.0), p)
    nxt = ga.ask(jax.random.key(1), state, p)
    assert nxt.hid.shape == (8, n_blues)


def test_random_streams_are_numpy_pcg64_seeded_by_the_key():
    """The documented stream (docs/simulator.md): rng(key) = PCG64(SeedSequence(key words)),
    init draws hid, warehouse, igenes, fgenes in that order; same key, same draws, and
    nothing is left on a device (the GA compiles nothing)."""
    p = params(population=16)
    key = jax.random.key(21)
    words = [int(w) for w in np.asarray(jax.random.key_data(key))]
    g = np.random.Generator(np.random.PCG64(np.random.SeedSequence(words)))
    state = ga.init(key, p)
    np.testing.assert_array_equal(state.population.hid, g.integers(0, 11, (16, 5), dtype=np.int32))
    np.testing.assert_array_equal(state.population.warehouse, g.integers(0, 4, (16, 5), dtype=np.int32))
    assert all(isinstance(x, np.ndarray) for x in jax.tree_util.tree_leaves(state.population))
    state = ga.tell(state, state.population, np.linspace(0, 1, 16), p)
    a, b = ga.ask(jax.random.key(3), state, p), ga.ask(jax.random.key(3), state, p)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        assert isinstance(x, np.ndarray)
        np.testing.assert_array_equal(x, y)


def test_accepts_device_arrays_from_a_checkpoint():
    p = params(population=8)
    state = ga.init(jax.random.key(0), p)
    dev = jax.tree_util.tree_map(jnp.asarray, state.population)
    state = ga.tell(state, dev, jnp.arange(8.0), p)
    nxt = ga.ask(jax.random.key(1), state, p)
    assert nxt.hid.shape == (8, 5) and int(state.generation) == 1 and float(state.best_fitness) == 7.0
