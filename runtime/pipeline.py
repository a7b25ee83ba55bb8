"""Stages 2-4 and the baselines over a grid of large scenarios (R reds, B = round(R * ratio) blues),
in the order of the paper's Figure 2. Per scenario (pipeline/R{R}_B{B}/, docs/pipeline.md):

    Stage 1's libraries and held-out P(r, b)         runtime/library.py
      -> Stage 2: the DP's best M allocations         runtime/stage2.py (runtime/dp.py)
      -> Stage 3 (round 0): assembly                  runtime/stage3.py
      -> Stage 4 (rounds 1..): refinement, proposals  runtime/stage4.py (checkpoint: runtime/rounds.py)
      -> the baselines on the same scenario           runtime/baselines.py
      -> selection, held-out measurement, comparisons runtime/selection.py
      -> result.json and best.npz (the report reads them: runtime/report.py)

This module only orchestrates: it owns the scenario's keys, its resumable files and the grid.
"""

from __future__ import annotations

import time
from pathlib import Path

import jax
import numpy as np

from hdsl.runtime import ga, selection
from hdsl.runtime.baselines import budgets, population_sizes, run_baselines
from hdsl.runtime.chromosome import FIELDS
from hdsl.runtime.library import load_libraries, load_ptable
from hdsl.runtime.rounds import load_rounds, save_rounds
from hdsl.runtime.runconfig import RunConfig
from hdsl.runtime.stage1 import Evaluator
from hdsl.runtime.stage2 import Allocator
from hdsl.runtime.stage3 import assemble_population, stack_arrays
from hdsl.runtime.stage4 import Refiner, Stage4State, populations
from hdsl.runtime.storage import StorageError, read_json, write_arrays, write_json

METHODS = ("random", "ga", "ga_matched", "stage3", "stage4")


def scenario_blues(reds: int, ratio: float) -> int:
    return int(round(reds * ratio))


def scenario_keys(seed: int, reds: int, blues: int) -> dict:
    """The scenario's JAX keys: its rounds, held-out and validation episodes, and each baseline's."""
    base = jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), 1_000_000 + reds), blues)
    k_rounds, k_heldout, k_random, k_flat, k_val, k_ga = jax.random.split(base, 6)
    return {"rounds": k_rounds, "heldout": k_heldout, "random": k_random, "matched": k_flat, "validation": k_val, "ga": k_ga}


def _finished(out: Path, digest: str) -> dict | None:
    """The scenario's result when it is complete (result.json and best.npz) and made with this config."""
    done = out / "result.json"
    if not done.exists():
        return None
    res = read_json(done)
    if not (isinstance(res, dict) and res.get("config") == digest):
        raise StorageError(f"{done}: made with another config; delete it or use another --out")
    return res if (out / "best.npz").exists() else None  # a deleted best.npz: redo the selection (resumed) to rewrite it


def run_rounds(cfg: RunConfig, evaluator: Evaluator, allocator: Allocator, state: Stage4State, key, out: Path,
               progress=None) -> Stage4State:
    """Stage 3 (round 0) and Stage 4's rounds, from `state.rounds_done` to pipeline.rounds, checkpointed after each."""
    pc = cfg.pipeline
    refiner = Refiner.from_config(pc)
    reds, blues = allocator.reds, allocator.blues
    for rnd in range(state.rounds_done, pc.rounds):
        rng = np.random.default_rng([cfg.seed, reds, blues, rnd])
        state.allocations = allocator.allocations(rnd, state.libs)
        if rnd == 0:
            members = assemble_population(rng, state.allocations, state.libs, pc.population, reds, pc.sampling)
        else:
            members = refiner.ask(rng, state)
        wins = evaluator.wins(jax.random.fold_in(key, rnd), stack_arrays([m.arrays for m in members], reds), pc.episodes)
        state = refiner.tell(state, members, wins)
        save_rounds(out / "rounds.npz", state, cfg.scenario_digest())
        if progress:
            progress("round", reds=reds, blues=blues, round=rnd, rounds=pc.rounds, best=state.log[-1]["best"])
    return state


def run_scenario(cfg: RunConfig, table, evaluator: Evaluator, libs_stage1: dict, p_heldout: np.ndarray, reds: int,
                 blues: int, out: Path, progress=None, baselines: bool = True) -> dict:
    """Stages 2-4 and (with `baselines`) the baselines on one scenario, resumable; the result dict."""
    pc = cfg.pipeline
    digest = cfg.scenario_digest()
    res = _finished(out, digest)
    if res is not None:
        return res
    keys = scenario_keys(cfg.seed, reds, blues)
    libs = {c: lib.fresh() for c, lib in libs_stage1.items()}
    t0 = time.perf_counter()
    allocator = Allocator.for_scenario(p_heldout, libs, pc.k, reds, blues, pc.allocations, pc.dp_input)
    gene_domains = ga.GAParams(mutation=cfg.ga.mutation, n_heuristics=len(table.names), n_warehouses=len(cfg.sim.warehouses))
    state = load_rounds(out / "rounds.npz", digest, Stage4State(libs, reds=reds, sampling=pc.sampling, ga=gene_domains))
    state = run_rounds(cfg, evaluator, allocator, state, keys["rounds"], out, progress)

    if progress:
        progress("baselines", reds=reds, blues=blues)
    trained = run_baselines(cfg, table, evaluator, reds, blues, out, keys) if baselines else {"curves": {}}
    curves = trained.pop("curves")
    trained.update(populations(state))
    trained = {m: trained[m] for m in METHODS if m in trained}
    results, outcomes, chosen = selection.measure(evaluator, keys, trained, population_sizes(cfg), pc.validation_episodes,
                                                  pc.heldout_episodes)
    budget = budgets(cfg)
    for name in results:
        results[name]["budget_episodes"] = budget[name]
    comparisons = selection.compare(outcomes, pc.bootstrap, cfg.seed)
    res = {
        "reds": reds, "blues": blues, "config": digest, "budget_episodes": budget,
        "rounds": state.log, "ga_curve": curves.get("ga", []), "flat_ga_curve": curves.get("ga_matched", []),
        "methods": results, "comparisons": comparisons,
        "ordering_holds": selection.ordering_holds(comparisons) if baselines else None,
        "estimates": {f"{r}x{b}": {"w": lib.w.round(4).tolist(), "n": lib.n.tolist()} for (r, b), lib in libs.items()},
        "seconds": time.perf_counter() - t0,
    }
    pop, idx = chosen["stage4"]
    best = {f: np.asarray(getattr(pop, f))[int(idx[0])][None] for f in FIELDS}
    write_arrays(out / "best.npz", best, {"reds": reds, "blues": blues, "heldout_rate": results["stage4"]["best"], "config": digest})
    write_json(out / "result.json", res)
    return res


def pipeline_evaluator(cfg: RunConfig, tables) -> Evaluator:
    """The evaluator a scenario's stages and baselines share: batches as wide as the largest population
    any of them plays, work lists as long as its largest generation (at most stage1.chunk)."""
    pc = cfg.pipeline
    pop = max(pc.population, pc.baseline_population, cfg.ga.population)
    items = min(cfg.stage1.chunk, pop * max(pc.episodes, cfg.ga.episodes))
    return Evaluator(tables, cfg.sim, pop=pop, items=items, slots=items)


def run_pipeline(cfg: RunConfig, table, red_table, run_dir: Path, progress=None) -> dict:
    """Every scenario of the grid (pipeline.reds x pipeline.ratios) on Stage 1's products in run_dir/stage1."""
    from hdsl.runtime.sim import Tables

    tables = Tables(table, red_table)
    pc = cfg.pipeline
    libs = load_libraries(run_dir / "stage1", table.hash)
    if not libs:
        raise StorageError(f"{run_dir / 'stage1'}: no Stage 1 libraries; run Stage 1 first")
    p_heldout = load_ptable(run_dir / "stage1")
    out = {}
    for reds in pc.reds:
        for ratio in pc.ratios:
            blues = scenario_blues(reds, ratio)
            if progress:
                progress("scenario", reds=reds, blues=blues, ratio=ratio)
            evaluator = pipeline_evaluator(cfg, tables)
            out[(reds, ratio)] = run_scenario(cfg, table, evaluator, libs, p_heldout, reds, blues,
                                              run_dir / "pipeline" / f"R{reds}_B{blues}", progress)
    return out
