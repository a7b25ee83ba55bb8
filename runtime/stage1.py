"""Stage 1: the GA on every small cell (r reds x b blues), resumable.

Per cell the GA runs `ga.generations` generations; every candidate of a
generation faces the same `ga.episodes` episodes (common random numbers) and
the episodes change between generations. The state is checkpointed after each
generation; the keys of generation g depend only on (seed, r, b, g), so a
resumed run gives exactly the results of an uninterrupted one.

What a cell produces (stage1/cell_rRbB/):
- the final population and its fitness (checkpoint.npz);
- the library: the top `stage1.library` distinct chromosomes of the final
  population, re-evaluated on fresh episodes (set A, `reeval_episodes`): their
  wins and episode counts are stored, not just rates;
- P(r, b): the library member best on set A, evaluated on a second fresh,
  held-out set B (`table_episodes`), so the number carries no winner's curse;
- the random-population and final top-10% / best statistics on set A (for the
  Figure 3 heatmaps) and the learning curve.

stage1/ptable.json then holds P (smoothed (wins+1)/(n+2)), the raw wins and
episode counts, and 95% Wilson intervals, for Stage 2.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from hdsl.runtime import ga
from hdsl.runtime.chromosome import FIELDS, Chromosome, take
from hdsl.runtime.runconfig import RunConfig
from hdsl.runtime.storage import StorageError, check_folder, read_arrays, read_json, write_arrays, write_json

# ---------------------------------------------------------------- statistics


def wilson(wins: float, n: float, z: float = 1.96) -> tuple[float, float]:
    """The 95% Wilson score interval of a binomial rate."""
    if n <= 0:
        return 0.0, 1.0
    p = wins / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def smoothed(wins, n):
    return (np.asarray(wins, float) + 1.0) / (np.asarray(n, float) + 2.0)


# ---------------------------------------------------------------- keys


def cell_key(seed: int, reds: int, blues: int) -> jax.Array:
    return jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), reds), blues)


# ---------------------------------------------------------------- (de)serialisation


def chromosome_arrays(c: Chromosome, prefix: str = "") -> dict[str, np.ndarray]:
    return {prefix + f: np.asarray(getattr(c, f)) for f in FIELDS}


def chromosome_from(arrays: dict, prefix: str, n_reds: int) -> Chromosome:
    try:
        return Chromosome(*(jnp.asarray(arrays[prefix + f]) for f in FIELDS), n_reds=n_reds)
    except KeyError as exc:
        raise StorageError(f"checkpoint lacks array {exc}") from None


# ---------------------------------------------------------------- compiled shapes


# Stage 1 may run a cell at its own shape or padded to a larger one: padding
# (absent agents, dead from launch) changes no outcome, since the launch draws,
# the draw uniforms and every set reduction of the real agents are the same
# (tests/runtime/test_stage1.py checks it cell by cell), but an episode costs
# what its padded shape costs, and every distinct shape is one more compilation
# of the simulator. The cost model, fitted to whole paper-budget generations of
# seven cells at their own shape and padded to 5 x 8 (bench/ga.py; numbers in
# docs/simulator.md, "Stage 1's shapes"): an episode at shape R x B costs
# shape_units(R, B) = 24 + R + B + R*B units (the 24: a step's costs that do
# not grow with the team), and one compilation COMPILE_UNITS units (~25 s of
# compilation at ~1.7 us a unit on the 2-core CPU).
COMPILE_UNITS = 15_000_000


def shape_units(reds: int, blues: int) -> int:
    """The modelled cost of one episode simulated at shape reds x blues (units)."""
    return 24 + reds + blues + reds * blues


def plan_shapes(cell_list, episodes_per_cell: int, policy: str = "auto",
                compile_units: float = COMPILE_UNITS) -> dict[tuple[int, int], tuple[int, int]]:
    """The shape each cell is simulated at: {(r, b): (R, B)} with R >= r, B >= b.

    "padded": every cell at the largest (one compilation); "exact": every cell
    at its own; "auto": the largest shape, then greedily the cell shape whose
    addition saves the most modelled work (each cell at the cheapest chosen
    shape that covers it, `episodes_per_cell` episodes each), while the saving
    exceeds one compilation. It depends only on the cells and the budget, so a
    run always makes the same plan; outcomes do not depend on it."""
    cell_list = [tuple(c) for c in cell_list]
    top = (max(r for r, _ in cell_list), max(b for _, b in cell_list))
    if policy == "padded":
        return {c: top for c in cell_list}
    if policy == "exact":
        return {c: c for c in cell_list}
    if policy != "auto":
        raise ValueError(f"unknown shape policy {policy!r} (padded, exact or auto)")
    chosen = [top]

    def cost(cell, shape):
        covers = shape[0] >= cell[0] and shape[1] >= cell[1]
        return episodes_per_cell * shape_units(*shape) if covers else math.inf

    current = {c: cost(c, top) for c in cell_list}
    while True:
        best, best_gain = None, compile_units
        for cand in sorted(cell_list):  # ties: the smallest shape first, whatever the cells' order
            if cand in chosen:
                continue
            gain = sum(max(0.0, current[c] - cost(c, cand)) for c in cell_list)
            if gain > best_gain:
                best, best_gain = cand, gain
        if best is None:
            break
        chosen.append(best)
        current = {c: min(current[c], cost(c, best)) for c in cell_list}
    return {c: min((s for s in chosen if s[0] >= c[0] and s[1] >= c[1]), key=lambda s: (shape_units(*s), s))
            for c in cell_list}


def cell_episodes(cfg: RunConfig) -> int:
    """Episodes Stage 1 simulates per cell: the GA's generations, then the library,
    the random and final top-10% re-evaluations (set A) and the best on set B."""
    g, s1 = cfg.ga, cfg.stage1
    top10 = max(1, -(-g.population // 10))
    return g.generations * g.population * g.episodes + (s1.library + 2 * top10) * s1.reeval_episodes + s1.table_episodes


# ---------------------------------------------------------------- a cell


@dataclass
class Evaluator:
    """What the stages need from the simulator: win counts of a population on n
    fresh episodes (episode e has key fold_in(key, e) for every chromosome:
    common random numbers).

    Every call runs through one compiled program: the population is cut into
    batches of `pop` chromosomes and the (chromosome, episode) work list into
    lists of `items`, both padded. With `team=(R, B)`, smaller teams are padded to
    R reds and B blues whose extra agents are absent (dead from launch), so
    cells of several shapes share one compilation (`plan_shapes` chooses)."""

    tables: object
    sim: object
    pop: int
    items: int
    slots: int
    team: tuple[int, int] | None = None

    def pad_team(self, population: Chromosome) -> Chromosome:
        if self.team is None:
            return population
        R, B = self.team
        p, b = population.hid.shape
        if population.n_reds > R or b > B:
            raise ValueError(f"team {population.n_reds}x{b} exceeds the padded shape {R}x{B}")
        extra = B - b

        def pad(x, fill):  # NumPy: an eager jnp op would compile again for every cell's shape
            x = np.asarray(x)
            return np.concatenate([x, np.full((p, extra) + x.shape[2:], fill, x.dtype)], axis=1)

        sizes = np.asarray(population.group_sizes)
        return Chromosome(pad(population.hid, 0), pad(population.warehouse, 0), pad(population.igenes, 0),
                          pad(population.fgenes, 0.0), pad(population.squad, -1), sizes, n_reds=R)

    def wins(self, key, population: Chromosome, n_episodes: int) -> np.ndarray:
        """Wins of each chromosome over episodes 0..n-1 of `key`: (P,) int64."""
        return self.outcomes(key, population, n_episodes).sum(axis=1, dtype=np.int64)

    def outcomes(self, key, population: Chromosome, n_episodes: int) -> np.ndarray:
        """Each chromosome's result on each episode of `key`: (P, n) bool, True = blue won.
        Episode e is the same for every chromosome (common random numbers), so the
        rows can be compared pairwise."""
        from hdsl.runtime.sim import episode_keys, evaluate_items

        population = self.pad_team(population)
        n = int(population.hid.shape[0])
        keys = episode_keys(key, n_episodes)
        out = np.zeros((n, n_episodes), bool)
        for start in range(0, n, self.pop):
            idx = np.arange(start, min(n, start + self.pop))
            batch = take(population, np.resize(idx, self.pop))  # pad by repeating (NumPy indexing, nothing compiles)
            pairs_p = np.repeat(np.arange(len(idx)), n_episodes)
            pairs_e = np.tile(np.arange(n_episodes), len(idx))
            for s0 in range(0, len(pairs_p), self.items):
                pp = pairs_p[s0 : s0 + self.items]
                ee = pairs_e[s0 : s0 + self.items]
                fill = self.items - len(pp)
                item_pop = jnp.asarray(np.concatenate([pp, np.full(fill, -1)]), jnp.int32)
                item_keys = keys[jnp.asarray(np.concatenate([ee, np.zeros(fill, np.int64)]))]
                res = evaluate_items(item_keys, item_pop, batch, self.tables, self.sim, slots=self.slots)
                out[start + pp, ee] = np.asarray(res.win)[: len(pp)].astype(bool)
        return out


def ga_params(cfg: RunConfig, reds: int, blues: int, table, n_warehouses: int) -> ga.GAParams:
    g = cfg.ga
    return ga.GAParams(population=g.population, elitism=g.elitism, tournament=g.tournament, crossover=g.crossover,
                       mutation=g.mutation, n_blues=blues, n_reds=reds, n_heuristics=len(table.names),
                       n_int=table.n_int, n_float=table.n_float, n_warehouses=n_warehouses)


def _distinct_top(pop: Chromosome, fitness: np.ndarray, k: int) -> np.ndarray:
    """Indices of the k fittest distinct chromosomes (identical genomes counted once)."""
    order = np.argsort(-fitness, kind="stable")
    seen, out = set(), []
    flat = [np.asarray(getattr(pop, f)).reshape(len(fitness), -1) for f in ("hid", "warehouse", "igenes", "fgenes")]
    for i in order:
        sig = b"".join(a[i].tobytes() for a in flat)
        if sig in seen:
            continue
        seen.add(sig)
        out.append(int(i))
        if len(out) == k:
            break
    return np.array(out, np.int64)


def _top_stats(evaluator: Evaluator, key, pop: Chromosome, fitness: np.ndarray, n_eps: int) -> dict:
    """Top-10% (by GA fitness) re-evaluated on fresh episodes: their mean, and the top one's rate."""
    n_top = max(1, int(math.ceil(0.1 * len(fitness))))
    idx = np.argsort(-fitness, kind="stable")[:n_top]
    wins = evaluator.wins(key, take(pop, jnp.asarray(idx)), n_eps)
    rates = wins / n_eps
    return {"top10_mean": float(rates.mean()), "best": float(rates[0]), "best_wins": int(wins[0]),
            "episodes": n_eps, "top10_rates": rates.round(4).tolist()}


def evolve(ga_cfg, params: ga.GAParams, base_key, evaluator: Evaluator, ckpt: Path, meta_want: dict,
           reeval_episodes: int, on_generation: Callable[[int, float, float], None] | None = None):
    """Run (or resume) a GA to ga_cfg.generations; checkpoint after every generation.

    Returns (state, curve, random_stats). Keys: generation g asks with
    fold_in(k_ask, g) and is evaluated on fold_in(k_eval, g), so a resumed run
    repeats an uninterrupted one exactly."""
    k_init, k_ask, k_eval, k_reeval, _ = jax.random.split(base_key, 5)
    reds, blues = params.n_reds, params.n_blues
    curve: list[dict] = []
    random_stats = None
    if ckpt.exists():
        arrays, meta = read_arrays(ckpt)
        for k, v in meta_want.items():
            if meta.get(k) != v:
                raise StorageError(f"{ckpt}: a checkpoint of another run ({k} differs); delete it or use another --out")
        try:
            state = ga.GAState(
                population=chromosome_from(arrays, "pop_", reds), fitness=jnp.asarray(arrays["fitness"]),
                generation=jnp.int32(meta["generation"]), best=chromosome_from(arrays, "best_", reds),
                best_fitness=jnp.float32(arrays["best_fitness"]), evaluated=True)
            curve = list(meta["curve"])
            random_stats = meta.get("random")
            start = int(meta["generation"])
        except (KeyError, TypeError, ValueError) as exc:
            raise StorageError(f"{ckpt}: corrupt checkpoint ({exc})") from None
        if state.population.hid.shape != (params.population, blues):
            raise StorageError(f"{ckpt}: population shape {state.population.hid.shape} does not match the config")
    else:
        state = ga.init(k_init, params)
        start = 0
    for g in range(start, ga_cfg.generations):
        pop = state.population if g == 0 else ga.ask(jax.random.fold_in(k_ask, g), state, params)
        wins = evaluator.wins(jax.random.fold_in(k_eval, g), pop, ga_cfg.episodes)
        fitness = jnp.asarray(wins / ga_cfg.episodes, jnp.float32)
        state = ga.tell(state, pop, fitness, params)
        f = np.asarray(fitness)
        curve.append({"generation": g, "episodes": (g + 1) * params.population * ga_cfg.episodes,
                      "best": float(f.max()), "mean": float(f.mean()),
                      "top10": float(np.sort(f)[::-1][: max(1, len(f) // 10)].mean())})
        if g == 0:
            random_stats = _top_stats(evaluator, jax.random.fold_in(k_reeval, 10_000), pop, f, reeval_episodes)
        meta = {**meta_want, "generation": g + 1, "curve": curve, "random": random_stats}
        arrays = {**chromosome_arrays(state.population, "pop_"), **chromosome_arrays(state.best, "best_"),
                  "fitness": np.asarray(state.fitness), "best_fitness": np.asarray(state.best_fitness)}
        write_arrays(ckpt, arrays, meta)
        if on_generation:
            on_generation(g, float(f.max()), float(f.mean()))
    return state, curve, random_stats


def run_cell(cfg: RunConfig, table, evaluator: Evaluator, reds: int, blues: int, cell_dir: Path,
             n_warehouses: int, on_generation: Callable[[int, float, float], None] | None = None,
             on_warning: Callable[[str], None] | None = None) -> dict:
    """Evolve one cell, resuming from its checkpoint; returns the cell's result dict.
    A finished cell whose library.npz is missing or corrupt (a truncated copy) is
    finished again from its GA checkpoint, which gives the same library, with a
    warning to `on_warning` (default: a Python warning)."""
    digest = cfg.digest("seed", "sim", "ga", "stage1")
    check_folder(cell_dir)  # a file where the cell's folder should be: refused before the GA runs
    done_file = cell_dir / "result.json"
    if done_file.exists():
        result = read_json(done_file)
        if not (isinstance(result, dict) and result.get("config") == digest and result.get("table") == table.hash):
            raise StorageError(f"{done_file}: made with another config or table")
        problem = _library_problem(cell_dir / "library.npz")
        if problem is None:
            return result
        if not (cell_dir / "checkpoint.npz").exists():
            raise StorageError(f"{problem}; its GA checkpoint is gone too: delete the folder {cell_dir} and run again "
                               "to recompute that cell")
        (on_warning or _warn)(f"{problem}: recomputing it from the cell's GA checkpoint")
    params = ga_params(cfg, reds, blues, table, n_warehouses)
    base = cell_key(cfg.seed, reds, blues)
    _, _, _, k_reeval, k_table = jax.random.split(base, 5)
    meta_want = {"reds": reds, "blues": blues, "table": table.hash, "config": digest}
    state, curve, random_stats = evolve(cfg.ga, params, base, evaluator, cell_dir / "checkpoint.npz", meta_want,
                                        cfg.stage1.reeval_episodes, on_generation)
    return _finish_cell(cfg, table, evaluator, state, reds, blues, cell_dir, curve, random_stats, k_reeval, k_table, meta_want)


def _library_problem(path: Path) -> str | None:
    """What is wrong with a finished cell's library (missing, unreadable), or None when it reads."""
    if not path.exists():
        return f"{path}: this cell's library is missing"
    try:
        read_arrays(path)
    except StorageError as exc:
        return f"{path}: this cell's library is corrupt ({str(exc).split(': ', 1)[-1]})"
    return None


def _warn(message: str) -> None:
    import warnings

    warnings.warn(message, RuntimeWarning, stacklevel=3)


def _finish_cell(cfg, table, evaluator, state, reds, blues, cell_dir, curve, random_stats, k_reeval, k_table, meta_want) -> dict:
    fitness = np.asarray(state.fitness)
    lib_idx = _distinct_top(state.population, fitness, cfg.stage1.library)
    library = take(state.population, jnp.asarray(lib_idx))
    n_a = cfg.stage1.reeval_episodes
    lib_wins = evaluator.wins(k_reeval, library, n_a)
    # final top-10% and best on the same fresh set A as the random population
    final_stats = _top_stats(evaluator, jax.random.fold_in(k_reeval, 10_000), state.population, fitness, n_a)
    best_local = int(np.argmax(lib_wins))  # lowest index among ties (= fittest by GA)
    n_b = cfg.stage1.table_episodes
    best_wins = int(evaluator.wins(k_table, take(library, jnp.asarray([best_local])), n_b)[0])
    order = np.argsort(-lib_wins, kind="stable")
    write_arrays(cell_dir / "library.npz", {
        **chromosome_arrays(take(library, jnp.asarray(order)), "lib_"),
        "wins": lib_wins[order], "episodes": np.full(len(order), n_a, np.int64),
        "ga_fitness": fitness[lib_idx][order],
    }, {**meta_want, "kind": "library"})
    lo, hi = wilson(best_wins, n_b)
    result = {
        "reds": reds, "blues": blues, "table": table.hash, "config": meta_want["config"],
        "best": {"wins": best_wins, "episodes": n_b, "rate": best_wins / n_b, "ci95": [lo, hi],
                 "heuristics": [table.names[h] for h in np.asarray(library.hid[best_local])]},
        "library": {"size": int(len(order)), "wins": lib_wins[order].tolist(), "episodes": n_a},
        "random": random_stats, "final": final_stats, "curve": curve,
    }
    write_json(cell_dir / "result.json", result)
    return result


# ---------------------------------------------------------------- the whole stage


def cells(cfg: RunConfig) -> list[tuple[int, int]]:
    r0, r1 = cfg.stage1.reds
    b0, b1 = cfg.stage1.blues
    return [(r, b) for r in range(r0, r1 + 1) for b in range(b0, b1 + 1)]


def write_ptable(cfg: RunConfig, results: dict[tuple[int, int], dict], out: Path) -> dict:
    """stage1/ptable.json: rows = reds 1..r_max, columns = blues 1..b_max (cells not run: 0 wins of 0)."""
    r_max, b_max = cfg.stage1.reds[1], cfg.stage1.blues[1]
    wins = np.zeros((r_max, b_max), np.int64)
    n = np.zeros((r_max, b_max), np.int64)
    for (r, b), res in results.items():
        wins[r - 1, b - 1] = res["best"]["wins"]
        n[r - 1, b - 1] = res["best"]["episodes"]
    p = np.where(n > 0, smoothed(wins, n), 0.0)  # a cell not evolved is unavailable to Stage 2
    ci = [[list(wilson(wins[i, j], n[i, j])) for j in range(b_max)] for i in range(r_max)]
    table = {"p": p.round(6).tolist(), "wins": wins.tolist(), "episodes": n.tolist(), "ci95": ci,
             "reds": list(range(1, r_max + 1)), "blues": list(range(1, b_max + 1)),
             "smoothing": "(wins + 1) / (episodes + 2)"}
    write_json(out, table)
    return table


def run_stage1(cfg: RunConfig, table, red_table, run_dir: Path, progress=None, only_cells=None,
               shape_policy: str = "auto") -> dict:
    """Every cell, resumably; then the P table. `progress(event, **info)` receives updates.
    `shape_policy`: the shapes the cells are simulated at (`plan_shapes`); results do not depend on it."""
    from hdsl.runtime.sim import Tables

    tables = Tables(table, red_table)
    evaluator = Evaluator(tables, cfg.sim, pop=cfg.ga.population, items=min(cfg.stage1.chunk, cfg.ga.population * cfg.ga.episodes),
                          slots=min(cfg.stage1.chunk, cfg.ga.population * cfg.ga.episodes), team=(cfg.stage1.reds[1], cfg.stage1.blues[1]))
    # the plan is made for the whole grid, so running some cells (--cells) or resuming changes no shape
    plan = plan_shapes(cells(cfg), cell_episodes(cfg), shape_policy)
    todo = only_cells or cells(cfg)
    results = {}
    t0 = time.perf_counter()
    for i, (r, b) in enumerate(todo):
        cell_dir = run_dir / "stage1" / f"cell_r{r}b{b}"
        if progress:
            progress("cell", index=i, total=len(todo), reds=r, blues=b)

        def on_gen(g, best, mean, r=r, b=b):
            if progress:
                progress("generation", reds=r, blues=b, generation=g, generations=cfg.ga.generations, best=best, mean=mean)

        shaped = replace(evaluator, team=plan.get((r, b), evaluator.team))
        warn = (lambda message: progress("warning", message=message)) if progress else None
        results[(r, b)] = run_cell(cfg, table, shaped, r, b, cell_dir, len(cfg.sim.warehouses), on_gen, warn)
        if progress:
            progress("cell_done", reds=r, blues=b, result=results[(r, b)])
    ptable = write_ptable(cfg, results, run_dir / "stage1" / "ptable.json")
    summary = {"cells": [[r, b] for r, b in todo], "seconds": time.perf_counter() - t0, "ptable": "stage1/ptable.json"}
    return {"results": results, "ptable": ptable, "summary": summary}
