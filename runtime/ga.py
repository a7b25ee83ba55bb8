"""The Stage 1 genetic algorithm: init / ask / tell over a pytree state.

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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp

from hdsl.runtime.chromosome import INT_GENE_SPAN, Chromosome, random_population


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
    population: Chromosome  # leaves (P, ...)
    fitness: jax.Array  # (P,) float32; -inf until evaluated
    generation: jax.Array  # () int32: populations evaluated so far
    best: Chromosome  # the fittest chromosome seen (leaves without P)
    best_fitness: jax.Array  # () float32
    evaluated: bool = field(default=False, metadata=dict(static=True))


def init(key: jax.Array, params: GAParams) -> GAState:
    """A random initial population, not yet evaluated."""
    pop = random_population(key, params.population, params.n_blues, params.n_reds, params.n_heuristics,
                            params.n_int, params.n_float, params.n_warehouses)
    best = jax.tree_util.tree_map(lambda x: x[0], pop)
    return GAState(pop, jnp.full((params.population,), -jnp.inf, jnp.float32), jnp.int32(0), best, jnp.float32(-jnp.inf))


def tell(state: GAState, population: Chromosome, fitness: jax.Array, params: GAParams) -> GAState:
    """Record the fitness of an evaluated population."""
    fitness = jnp.asarray(fitness, jnp.float32)
    i = jnp.argmax(fitness)  # lowest index among ties
    cand = jax.tree_util.tree_map(lambda x: x[i], population)
    better = fitness[i] > state.best_fitness
    best = jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), cand, state.best)
    return GAState(population, fitness, state.generation + 1, best, jnp.maximum(fitness[i], state.best_fitness), True)


def rank_order(fitness: jax.Array) -> jax.Array:
    """Indices from fittest to least fit; ties keep population order."""
    return jnp.argsort(-fitness, stable=True)


def _tournament(key, fitness, n_children, size):
    picks = jax.random.randint(key, (n_children, size), 0, fitness.shape[0])
    f = fitness[picks]
    winner = jnp.argmax(f, axis=1)  # first among ties
    return jnp.take_along_axis(picks, winner[:, None], axis=1)[:, 0]


def crossover_one(key, a: Chromosome, b: Chromosome, rate: float) -> Chromosome:
    """Single-point crossover of two chromosomes between agent genes."""
    n = a.hid.shape[-1]
    k_do, k_cut = jax.random.split(key)
    do = jax.random.uniform(k_do) < rate
    cut = jax.random.randint(k_cut, (), 1, max(n, 2))
    take_b = do & (jnp.arange(n) >= cut) & (n > 1)

    def mix(x, y):
        m = take_b.reshape(take_b.shape + (1,) * (x.ndim - 1))
        return jnp.where(m, y, x)

    return Chromosome(
        hid=mix(a.hid, b.hid), warehouse=mix(a.warehouse, b.warehouse), igenes=mix(a.igenes, b.igenes),
        fgenes=mix(a.fgenes, b.fgenes), squad=a.squad, group_sizes=a.group_sizes, n_reds=a.n_reds,
    )


def mutate_one(key, c: Chromosome, params: GAParams) -> Chromosome:
    """Resample each gene field independently with probability params.mutation."""
    ks = jax.random.split(key, 8)
    p = params.mutation
    n = c.hid.shape[-1]

    def resample(k_mask, x, fresh):
        return jnp.where(jax.random.uniform(k_mask, x.shape) < p, fresh, x)

    hid = resample(ks[0], c.hid, jax.random.randint(ks[1], (n,), 0, params.n_heuristics, jnp.int32))
    wh = resample(ks[2], c.warehouse, jax.random.randint(ks[3], (n,), 0, params.n_warehouses, jnp.int32))
    ig = resample(ks[4], c.igenes, jax.random.randint(ks[5], c.igenes.shape, 0, INT_GENE_SPAN, jnp.int32))
    fg = resample(ks[6], c.fgenes, jax.random.uniform(ks[7], c.fgenes.shape, jnp.float32))
    return Chromosome(hid, wh, ig, fg, c.squad, c.group_sizes, c.n_reds)


def ask(key: jax.Array, state: GAState, params: GAParams) -> Chromosome:
    """The next population: elites unchanged, then children of tournament-selected parents."""
    P, E = params.population, params.n_elites
    order = rank_order(state.fitness)
    elites = jax.tree_util.tree_map(lambda x: x[order[:E]], state.population)
    n_children = P - E
    if n_children == 0:
        return elites
    k_a, k_b, k_x, k_m = jax.random.split(key, 4)
    pa = _tournament(k_a, state.fitness, n_children, params.tournament)
    pb = _tournament(k_b, state.fitness, n_children, params.tournament)
    A = jax.tree_util.tree_map(lambda x: x[pa], state.population)
    B = jax.tree_util.tree_map(lambda x: x[pb], state.population)
    xkeys = jax.random.split(k_x, n_children)
    mkeys = jax.random.split(k_m, n_children)
    children = jax.vmap(lambda k, a, b: crossover_one(k, a, b, params.crossover))(xkeys, A, B)
    children = jax.vmap(lambda k, c: mutate_one(k, c, params))(mkeys, children)
    return jax.tree_util.tree_map(lambda e, c: jnp.concatenate([e, c]), elites, children)
