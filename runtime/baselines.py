"""The baselines Stages 3-4 are measured against, on the large scenario itself, and what every
method spends:

- "random": a random population (flat teams: one group of every red);
- "ga": the Stage 1 GA's own settings run directly on the large scenario (the paper's baseline);
- "ga_matched": a GA with the episode budget of Stages 3-4 (`matched_generations`).

Imports: runtime/ga.py and runtime/stage1.py (the GA loop, resumable from its checkpoints),
runtime/selection.py (the validation budget), runtime/chromosome.py, runtime/runconfig.py.
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from hdsl.runtime import ga
from hdsl.runtime.chromosome import Chromosome, random_population
from hdsl.runtime.runconfig import GAConfig, RunConfig
from hdsl.runtime.selection import n_top, validation_budget
from hdsl.runtime.stage1 import Evaluator, cell_episodes, cells, evolve


def matched_generations(cfg: RunConfig) -> int:
    pc = cfg.pipeline
    return max(1, (pc.rounds * pc.population * pc.episodes) // (pc.baseline_population * pc.episodes))


def run_baselines(cfg: RunConfig, table, evaluator: Evaluator, reds: int, blues: int, out: Path, keys: dict) -> dict:
    """The random population and the two GAs on the large scenario: {name: (population, wins, episodes)}
    and their GA curves under "curves"."""
    pc = cfg.pipeline
    n_wh = len(cfg.sim.warehouses)
    rand = random_population(keys["random"], pc.baseline_population, blues, reds, len(table.names), table.n_int, table.n_float, n_wh)
    rand = _with_groups(rand, reds)
    rwins = evaluator.wins(jax.random.fold_in(keys["random"], 1), rand, pc.episodes)
    res = {"random": (rand, rwins, np.full(len(rwins), pc.episodes)), "curves": {}}
    meta = {"reds": reds, "blues": blues, "table": table.hash, "config": cfg.scenario_digest()}
    runs = (("ga", cfg.ga, keys["ga"], "ga.npz"),
            ("ga_matched", GAConfig(population=pc.baseline_population, generations=matched_generations(cfg), episodes=pc.episodes,
                                    elitism=cfg.ga.elitism, tournament=cfg.ga.tournament, crossover=cfg.ga.crossover,
                                    mutation=cfg.ga.mutation), keys["matched"], "flat_ga.npz"))
    for name, gcfg, key, ckpt in runs:
        params = ga.GAParams(population=gcfg.population, elitism=gcfg.elitism, tournament=gcfg.tournament,
                             crossover=gcfg.crossover, mutation=gcfg.mutation, n_blues=blues, n_reds=reds,
                             n_heuristics=len(table.names), n_int=table.n_int, n_float=table.n_float, n_warehouses=n_wh)
        state, curve, _ = evolve(gcfg, params, key, evaluator, out / ckpt, meta, 1)
        fit = np.asarray(state.fitness, float)
        res[name] = (state.population, np.rint(fit * gcfg.episodes), np.full(len(fit), gcfg.episodes))
        res["curves"][name] = curve
    return res


def _with_groups(pop: Chromosome, reds: int) -> Chromosome:
    """A flat team padded to the scenario's group axis: one squad holding every red."""
    p = pop.hid.shape[0]
    sizes = jnp.zeros((p, reds), jnp.int32).at[:, 0].set(reds)
    return Chromosome(pop.hid, pop.warehouse, pop.igenes, pop.fgenes, pop.squad, sizes, n_reds=reds)


# ---------------------------------------------------------------- budgets


def population_sizes(cfg: RunConfig) -> dict[str, int]:
    """Each method's per-generation (or per-round) population: a tenth of it is the method's top."""
    pc = cfg.pipeline
    return {"random": pc.baseline_population, "ga": cfg.ga.population, "ga_matched": pc.baseline_population,
            "stage3": pc.population, "stage4": pc.population}


def budgets(cfg: RunConfig) -> dict[str, int]:
    """Simulated episodes each method spent on one scenario, validation included (Stage 1's are counted once for the grid)."""
    pc, g = cfg.pipeline, cfg.ga
    val = lambda size: validation_budget(n_top(size), pc.validation_episodes)  # noqa: E731
    return {
        "random": pc.baseline_population * pc.episodes + val(pc.baseline_population),
        "ga": g.population * g.generations * g.episodes + val(g.population),
        "ga_matched": pc.baseline_population * matched_generations(cfg) * pc.episodes + val(pc.baseline_population),
        "stage3": pc.population * pc.episodes + val(pc.population),
        "stage4": pc.rounds * pc.population * pc.episodes + val(pc.population),
    }


def stage1_episodes(cfg: RunConfig) -> int:
    """Simulated episodes of the whole Stage 1 (every cell): the GA, the library
    re-evaluation, the held-out P(r, b) and the Figure 3 statistics."""
    return len(cells(cfg)) * cell_episodes(cfg)
