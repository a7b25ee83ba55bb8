"""The Stage 1 genetic algorithm: init / ask / tell over a small state.

The operators are the paper's (supplementary Table 2): random initialisation,
elitism (the top fraction survives unchanged), tournament selection, single-point
crossover and mutation. A chromosome is a sequence of agent genes
g_i = (heuristic, warehouse, int genes, float genes); crossover cuts that
sequence between agents, and mutation resamples single gene fields:

- elitism: the ceil(elitism * P) fittest chromosomes are copied unchanged
  (ties broken by population index, so the result is deterministic);
- selection: each child's two parents are each the fittest of `tournament`
  chromosomes drawn uniformly with replacement;
- crossover: with probability `crossover`, a cut c ~ U{1..N-1} and the child
  is parent_a[:c] ++ parent_b[c:] (exactly the tail after the cut exchanged);
  otherwise the child is a copy of parent_a. A one-agent team has no cut.
- mutation: every field of every agent gene (its heuristic id, warehouse, and
  each int and each float parameter gene) is independently resampled from its
  own domain with probability `mutation`: ids uniformly over the table and the
  warehouses, int genes over [0, INT_GENE_SPAN), float genes over [0, 1). Int
  genes stay integers and float genes floats: nothing is rounded.

Fitness is maximised. ask() needs an evaluated population (after tell()).

The GA's arrays are tiny (P x N genes), so it runs in NumPy, outside XLA: run
eagerly in JAX, every operator compiled again for each cell's team shape, which
was most of a small Stage 1's wall-clock (docs/simulator.md, "Stage 1's
compilations"). Randomness still comes from the JAX key the caller passes
(init and ask take one, as before): `rng(key)` seeds NumPy's PCG64 with the
key's two 32-bit words through a SeedSequence, so the same key gives the same
population on every platform, and a resumed run (keys fold_in(k_ask, g))
repeats an uninterrupted one. The order of the draws from that stream is fixed
and documented in docs/simulator.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import numpy as np

from hdsl.runtime.chromosome import INT_GENE_SPAN, Chromosome


@dataclass(frozen=True)
class GAParams:
    """Operator settings and the shape of a chromosome (all static)."""

    population: int = 1024
    elitism: float = 0.2
    tournament: int = 2
    crossover: float = 0.7
    mutation: float = 0.1
    n_blues: int = 1
    n_reds: int = 1
    n_heuristics: int = 1
    n_int: int = 0
    n_float: int = 0
    n_warehouses: int = 1

    @property
    def n_elites(self) -> int:
        return min(self.population, max(0, math.ceil(self.elitism * self.population - 1e-9)))


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class GAState:
    population: Chromosome  # leaves (P, ...), NumPy arrays
    fitness: np.ndarray  # (P,) float32; -inf until evaluated
    generation: np.ndarray  # () int32: populations evaluated so far
    best: Chromosome  # the fittest chromosome seen (leaves without P)
    best_fitness: np.ndarray  # () float32
    evaluated: bool = field(default=False, metadata=dict(static=True))


def rng(key) -> np.random.Generator:
    """NumPy's PCG64 seeded from a JAX key (typed or raw uint32), via SeedSequence."""
    data = jax.random.key_data(key) if jax.dtypes.issubdtype(getattr(key, "dtype", None), jax.dtypes.prng_key) else key
    words = np.asarray(data, np.uint32).ravel()
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(w) for w in words])))


def _as_numpy(c: Chromosome) -> Chromosome:
    return Chromosome(*(np.asarray(getattr(c, f)) for f in ("hid", "warehouse", "igenes", "fgenes", "squad",
                                                             "group_sizes")), n_reds=c.n_reds)


def _take(c: Chromosome, idx) -> Chromosome:
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], c)


def random_genes(g: np.random.Generator, shape: tuple[int, ...], params: GAParams):
    """(hid, warehouse, igenes, fgenes) drawn uniformly over their domains, in that order."""
    hid = g.integers(0, params.n_heuristics, shape, dtype=np.int32)
    warehouse = g.integers(0, params.n_warehouses, shape, dtype=np.int32)
    igenes = g.integers(0, INT_GENE_SPAN, shape + (params.n_int,), dtype=np.int32)
    fgenes = g.random(shape + (params.n_float,), dtype=np.float32)
    return hid, warehouse, igenes, fgenes


def init(key, params: GAParams) -> GAState:
    """A random initial population, not yet evaluated: every gene uniform over its
    domain (as chromosome.random_population), all blues in sub-team 0 and one
    group of all the reds."""
    P, N = params.population, params.n_blues
    hid, wh, ig, fg = random_genes(rng(key), (P, N), params)
    pop = Chromosome(hid, wh, ig, fg, np.zeros((P, N), np.int32), np.full((P, 1), params.n_reds, np.int32),
                     int(params.n_reds))
    return GAState(pop, np.full((P,), -np.inf, np.float32), np.int32(0), _take(pop, 0), np.float32(-np.inf))


def tell(state: GAState, population: Chromosome, fitness, params: GAParams) -> GAState:
    """Record the fitness of an evaluated population."""
    population = _as_numpy(population)
    fitness = np.asarray(fitness, np.float32)
    i = int(np.argmax(fitness))  # lowest index among ties
    best_fitness = np.float32(state.best_fitness)
    better = bool(fitness[i] > best_fitness)
    best = _take(population, i) if better else _as_numpy(state.best)
    return GAState(population, fitness, np.int32(int(state.generation) + 1), best,
                   np.float32(max(fitness[i], best_fitness)), True)


def rank_order(fitness) -> np.ndarray:
    """Indices from fittest to least fit; ties keep population order."""
    return np.argsort(-np.asarray(fitness), kind="stable")


def tournament(g: np.random.Generator, fitness, n_children: int, size: int) -> np.ndarray:
    """n_children winners, each the fittest (first among ties) of `size` uniform picks."""
    fitness = np.asarray(fitness)
    picks = g.integers(0, fitness.shape[0], (n_children, size))
    winner = np.argmax(fitness[picks], axis=1)
    return picks[np.arange(n_children), winner]


def crossover(g: np.random.Generator, a: Chromosome, b: Chromosome, rate: float) -> Chromosome:
    """Single-point crossover of two batches of chromosomes (leading axis C), between agent genes:
    draws do ~ U[0, 1) (C,), then cut ~ U{1..N-1} (C,)."""
    c, n = a.hid.shape
    do = g.random(c) < rate
    cut = g.integers(1, max(n, 2), c)
    take_b = do[:, None] & (np.arange(n)[None, :] >= cut[:, None]) & (n > 1)

    def mix(x, y):
        m = take_b.reshape(take_b.shape + (1,) * (x.ndim - 2))
        return np.where(m, y, x)

    return Chromosome(mix(a.hid, b.hid), mix(a.warehouse, b.warehouse), mix(a.igenes, b.igenes),
                      mix(a.fgenes, b.fgenes), a.squad, a.group_sizes, a.n_reds)


def mutate(g: np.random.Generator, c: Chromosome, params: GAParams) -> Chromosome:
    """Resample each gene field independently with probability params.mutation: per
    field (hid, warehouse, igenes, fgenes) a mask ~ U[0, 1) < rate, then fresh values."""
    p = params.mutation

    def resample(x, fresh):
        return np.where(g.random(x.shape) < p, fresh(x.shape), x).astype(x.dtype)

    hid = resample(c.hid, lambda s: g.integers(0, params.n_heuristics, s, dtype=np.int32))
    wh = resample(c.warehouse, lambda s: g.integers(0, params.n_warehouses, s, dtype=np.int32))
    ig = resample(c.igenes, lambda s: g.integers(0, INT_GENE_SPAN, s, dtype=np.int32))
    fg = resample(c.fgenes, lambda s: g.random(s, dtype=np.float32))
    return Chromosome(hid, wh, ig, fg, c.squad, c.group_sizes, c.n_reds)


def ask(key, state: GAState, params: GAParams) -> Chromosome:
    """The next population: elites unchanged, then children of tournament-selected parents.

    One stream, rng(key), drawn in this order: parents a, parents b (tournaments),
    crossover, mutation."""
    P, E = params.population, params.n_elites
    pop = _as_numpy(state.population)
    fitness = np.asarray(state.fitness)
    elites = _take(pop, rank_order(fitness)[:E])
    n_children = P - E
    if n_children == 0:
        return elites
    g = rng(key)
    pa = tournament(g, fitness, n_children, params.tournament)
    pb = tournament(g, fitness, n_children, params.tournament)
    children = crossover(g, _take(pop, pa), _take(pop, pb), params.crossover)
    children = mutate(g, children, params)
    return jax.tree_util.tree_map(lambda e, c: np.concatenate([e, c]), elites, children)
