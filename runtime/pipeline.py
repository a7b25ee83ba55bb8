"""Stages 2-4 and the baselines over a grid of large scenarios (R reds, B = round(R * ratio) blues).

Per scenario (pipeline/R{R}_B{B}/):

- Stage 2: the exact DP over the current P(r, b) gives the best M allocations.
- Stage 3 (round 0): for each allocation, sample a sub-chromosome per group
  from the Stage 1 library of its cell, with probability proportional to the
  member's current estimate; concatenate them (squad = group index, group
  sizes = the allocation's reds) into a full chromosome; evaluate the
  population in the full scenario (common random numbers).
- Stage 4 (rounds 1..): attribute each full chromosome's result to every
  sub-chromosome it used and refine each member's estimate
      w_new = K/(n+K) * w_old + n/(n+K) * w_obs,
  where n counts the full-scenario EPISODES played by chromosomes that used
  the member this round and w_obs is the attributed win rate over them. The
  attribution is `pipeline.attribution`: "share" (default) credits each of the
  G groups with the full win rate to the power 1/G, so a member's estimate
  stays a per-group win probability comparable with the Stage 1 table; "full"
  credits the full win rate itself, as the paper states. The refined cell
  value max_j w_j replaces P(r, b) for the next round's DP, and the refined
  w are the next round's sampling weights. The fittest 20% of all distinct
  chromosomes so far are carried into each round and re-evaluated on that
  round's episodes (elitism across rounds). Stage 3 reports round 0's
  population; Stage 4 the last round's.
- Baselines: a random population (one squad holding all reds), and the Stage
  1 GA run directly on the large scenario with the same number of simulated
  episodes as Stages 3-4 used (rounds x population x episodes; Stage 1's own
  episodes are shared by every scenario of the grid and reported apart).

Every reported win rate is re-evaluated on the same fresh held-out episodes
(`pipeline.heldout_episodes`, one key per scenario) with a 95% Wilson interval:
for each method, its top-10% by training win rate (mean) and its best.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from hdsl.runtime import dp, ga
from hdsl.runtime.chromosome import Chromosome, random_population
from hdsl.runtime.runconfig import GAConfig, RunConfig
from hdsl.runtime.stage1 import (Evaluator, chromosome_from, evolve, take, wilson)
from hdsl.runtime.storage import StorageError, read_arrays, read_json, write_arrays, write_json

ELITE_FRACTION = 0.2


@dataclass
class Library:
    """One cell's library: sub-chromosomes and their current estimates."""

    reds: int
    blues: int
    hid: np.ndarray  # (L, b)
    warehouse: np.ndarray  # (L, b)
    igenes: np.ndarray  # (L, b, n_int)
    fgenes: np.ndarray  # (L, b, n_float)
    w: np.ndarray  # (L,) current estimate
    n: np.ndarray  # (L,) episodes behind the estimate


def load_libraries(stage1_dir: Path, table_hash: str) -> dict[tuple[int, int], Library]:
    libs = {}
    for cell in sorted(Path(stage1_dir).glob("cell_r*b*")):
        f = cell / "library.npz"
        if not f.exists():
            continue
        arrays, meta = read_arrays(f)
        if meta.get("table") != table_hash:
            raise StorageError(f"{f}: made with another heuristic table")
        r, b = int(meta["reds"]), int(meta["blues"])
        wins, eps = arrays["wins"].astype(float), arrays["episodes"].astype(float)
        libs[(r, b)] = Library(r, b, arrays["lib_hid"], arrays["lib_warehouse"], arrays["lib_igenes"], arrays["lib_fgenes"],
                               (wins + 1) / (eps + 2), eps)
    return libs


def cell_table(libs: dict, k: int, b_max: int) -> np.ndarray:
    """P(r, b) from the libraries' current estimates (a cell with no library: 0)."""
    p = np.zeros((k, b_max))
    for (r, b), lib in libs.items():
        if r <= k and b <= b_max:
            p[r - 1, b - 1] = float(lib.w.max())
    return p


# ---------------------------------------------------------------- Stage 3: assembly


def assemble(rng: np.random.Generator, allocation: dp.Allocation, libs: dict, n_groups_max: int, mode: str):
    """One full chromosome (as NumPy arrays) and the library members it used.

    mode "sub": a whole sub-chromosome per group, chosen with probability
    proportional to w; mode "gene": every agent gene of a group drawn from its
    own independently chosen member (the paper's failing ablation)."""
    hid, wh, ig, fg, squad, used = [], [], [], [], [], []
    for gi, (r, b) in enumerate(allocation.groups):
        lib = libs[(r, b)]
        prob = lib.w / lib.w.sum()
        if mode == "sub":
            j = int(rng.choice(len(prob), p=prob))
            rows = [j] * b
            used.append((r, b, j))
        else:
            rows = [int(x) for x in rng.choice(len(prob), size=b, p=prob)]
            used.extend((r, b, j) for j in sorted(set(rows)))
        for slot, j in enumerate(rows):
            hid.append(lib.hid[j, slot])
            wh.append(lib.warehouse[j, slot])
            ig.append(lib.igenes[j, slot])
            fg.append(lib.fgenes[j, slot])
            squad.append(gi)
    sizes = [r for r, _ in allocation.groups] + [0] * (n_groups_max - len(allocation.groups))
    arrays = {"hid": np.array(hid, np.int32), "warehouse": np.array(wh, np.int32), "igenes": np.array(ig, np.int32),
              "fgenes": np.array(fg, np.float32), "squad": np.array(squad, np.int32), "group_sizes": np.array(sizes, np.int32)}
    return arrays, used


def stack_arrays(items: list[dict], n_reds: int) -> Chromosome:
    return Chromosome(*(jnp.asarray(np.stack([it[f] for it in items])) for f in
                        ("hid", "warehouse", "igenes", "fgenes", "squad", "group_sizes")), n_reds=n_reds)


def _pad_groups(item: dict, g: int) -> dict:
    sizes = item["group_sizes"]
    if len(sizes) < g:
        item = dict(item, group_sizes=np.concatenate([sizes, np.zeros(g - len(sizes), np.int32)]))
    return item


# ---------------------------------------------------------------- Stage 4: refinement


def refine(libs: dict, used_per_chrom: list[list[tuple[int, int, int]]], n_groups: list[int], wins: np.ndarray,
           episodes: int, prior_k: float, attribution: str) -> dict:
    """Fold one round's results into the library estimates (in place).

    Each chromosome's `episodes` count toward every member it used (n), with the
    credit its attribution gives; returns the episodes credited per member."""
    acc: dict[tuple[int, int, int], list[float]] = {}
    for used, g, w in zip(used_per_chrom, n_groups, wins):
        rate = float(w) / episodes
        credit = rate ** (1.0 / max(1, g)) if attribution == "share" else rate
        for member in set(used):
            a = acc.setdefault(member, [0.0, 0.0])
            a[0] += credit * episodes
            a[1] += episodes
    for (r, b, j), (credit_sum, n) in acc.items():
        lib = libs[(r, b)]
        w_obs = credit_sum / n
        lib.w[j] = prior_k / (n + prior_k) * lib.w[j] + n / (n + prior_k) * w_obs
        lib.n[j] += n
    return {f"{r}x{b}#{j}": v[1] for (r, b, j), v in acc.items()}


# ---------------------------------------------------------------- one scenario


def scenario_blues(reds: int, ratio: float) -> int:
    return int(round(reds * ratio))


def _top_idx(rates: np.ndarray) -> np.ndarray:
    n_top = max(1, math.ceil(0.1 * len(rates)))
    return np.argsort(-rates, kind="stable")[:n_top]


def heldout(evaluator: Evaluator, key, pop: Chromosome, train_rates: np.ndarray, n_eps: int) -> dict:
    """Top-10% (by training rate) and best, re-evaluated on the held-out episodes."""
    idx = _top_idx(train_rates)
    wins = evaluator.wins(key, take(pop, jnp.asarray(idx)), n_eps)
    rates = wins / n_eps
    lo, hi = wilson(wins[0], n_eps)
    top_wins = float(wins.sum())
    tlo, thi = wilson(top_wins, n_eps * len(idx))
    return {"best": float(rates[0]), "best_ci95": [lo, hi], "best_wins": int(wins[0]),
            "top10_mean": float(rates.mean()), "top10_ci95": [tlo, thi], "episodes": n_eps, "n_top": int(len(idx)),
            "best_heuristics": [int(h) for h in np.asarray(pop.hid[int(idx[0])])]}


def run_scenario(cfg: RunConfig, table, evaluator: Evaluator, libs_stage1: dict, reds: int, blues: int,
                 out: Path, progress=None) -> dict:
    pc = cfg.pipeline
    done = out / "result.json"
    digest = cfg.digest()
    if done.exists():
        res = read_json(done)
        if isinstance(res, dict) and res.get("config") == digest:
            return res
        raise StorageError(f"{done}: made with another config")
    base = jax.random.fold_in(jax.random.fold_in(jax.random.key(cfg.seed), 1_000_000 + reds), blues)
    k_rounds, k_heldout, k_random, k_flat = jax.random.split(base, 4)
    libs = {c: Library(**{**lib.__dict__, "w": lib.w.copy(), "n": lib.n.copy()}) for c, lib in libs_stage1.items()}
    k_max = min(pc.k, max(r for r, _ in libs))
    b_max = max(b for _, b in libs)
    n_groups_max = reds  # the most groups any allocation can have
    rounds_log = []
    pool: list[dict] = []  # every evaluated chromosome: arrays, used, training rate
    round_ckpt = out / "rounds.npz"
    t0 = time.perf_counter()
    start = 0
    if round_ckpt.exists():
        arrays, meta = read_arrays(round_ckpt)
        if meta.get("config") != digest:
            raise StorageError(f"{round_ckpt}: made with another config")
        start = int(meta["rounds_done"])
        rounds_log = meta["log"]
        for key, vals in meta["estimates"].items():
            r, b = (int(x) for x in key.split("x"))
            libs[(r, b)].w[:] = np.asarray(vals["w"])
            libs[(r, b)].n[:] = np.asarray(vals["n"])
        n = arrays["hid"].shape[0] if "hid" in arrays else 0
        pool = [{"arrays": {f: arrays[f][i] for f in ("hid", "warehouse", "igenes", "fgenes", "squad", "group_sizes")},
                 "used": [tuple(u) for u in meta["used"][i]], "rate": float(arrays["rate"][i]), "round": int(arrays["round"][i])}
                for i in range(n)]
    for rnd in range(start, pc.rounds):
        rng = np.random.default_rng([cfg.seed, reds, blues, rnd])
        p = cell_table(libs, k_max, b_max)
        allocs = dp.solve(p, reds, blues, k=k_max, b_max=b_max, top=pc.allocations)
        n_elite = int(ELITE_FRACTION * pc.population) if rnd > 0 else 0
        elites = _distinct(sorted(pool, key=lambda c: -c["rate"]))[:n_elite]
        fresh = []
        for i in range(pc.population - len(elites)):
            arrays, used = assemble(rng, allocs[i % len(allocs)], libs, n_groups_max, pc.sampling)
            fresh.append({"arrays": arrays, "used": used})
        members = [{"arrays": e["arrays"], "used": e["used"]} for e in elites] + fresh  # elites are re-evaluated
        pop = stack_arrays([_pad_groups(m["arrays"], n_groups_max) for m in members], reds)
        wins = evaluator.wins(jax.random.fold_in(k_rounds, rnd), pop, pc.episodes)
        rates = wins / pc.episodes
        n_groups = [int(np.sum(np.asarray(m["arrays"]["group_sizes"]) > 0)) for m in members]
        updates = refine(libs, [m["used"] for m in members], n_groups, wins, pc.episodes, pc.prior_k, pc.attribution)
        for m, r_ in zip(members, rates):
            m["rate"] = float(r_)
            m["round"] = rnd
        pool.extend(members)
        rounds_log.append({
            "round": rnd, "best": float(rates.max()), "top10": float(rates[_top_idx(rates)].mean()),
            "mean": float(rates.mean()), "episodes": (rnd + 1) * pc.population * pc.episodes,
            "allocations": [{"value": a.value, "groups": [list(g) for g in a.groups]} for a in allocs],
            "updated_members": len(updates),
        })
        _save_rounds(round_ckpt, pool, libs, rounds_log, rnd + 1, digest)
        if progress:
            progress("round", reds=reds, blues=blues, round=rnd, rounds=pc.rounds, best=float(rates.max()))
    # Stage 3 = round 0's population; Stage 4 = the last round's (its elites re-evaluated on that round's episodes)
    by_round = lambda r: [c for c in pool if c["round"] == r]  # noqa: E731
    results = {}
    for name, members in (("stage3", by_round(0)), ("stage4", by_round(pc.rounds - 1))):
        uniq = _distinct(sorted(members, key=lambda c: -c["rate"]))
        pop = stack_arrays([_pad_groups(m["arrays"], n_groups_max) for m in uniq], reds)
        results[name] = heldout(evaluator, k_heldout, pop, np.array([m["rate"] for m in uniq]), pc.heldout_episodes)
        results[name]["top_heuristics"] = [[int(h) for h in uniq[i]["arrays"]["hid"]] for i in _top_idx(np.array([m["rate"] for m in uniq]))]
    budget = pc.rounds * pc.population * pc.episodes
    results["random"], results["flat_ga"], flat_curve = _baselines(cfg, table, evaluator, reds, blues, out, k_random, k_flat, k_heldout, budget)
    res = {
        "reds": reds, "blues": blues, "config": digest, "budget_episodes": budget,
        "rounds": rounds_log, "flat_ga_curve": flat_curve, "methods": results,
        "estimates": {f"{r}x{b}": {"w": lib.w.round(4).tolist()} for (r, b), lib in libs.items()},
        "seconds": time.perf_counter() - t0,
    }
    best = max(pool, key=lambda c: c["rate"])
    write_arrays(out / "best.npz", {k: v[None] for k, v in _pad_groups(best["arrays"], n_groups_max).items()},
                 {"reds": reds, "blues": blues, "rate": best["rate"], "config": digest})
    write_json(done, res)
    return res


def _distinct(members: list[dict]) -> list[dict]:
    """The first of each identical team, in order."""
    seen, out = set(), []
    for m in members:
        sig = b"".join(np.asarray(m["arrays"][f]).tobytes() for f in ("hid", "warehouse", "igenes", "fgenes", "squad", "group_sizes"))
        if sig not in seen:
            seen.add(sig)
            out.append(m)
    return out


def _save_rounds(path, pool, libs, log, rounds_done, digest):
    fields = ("hid", "warehouse", "igenes", "fgenes", "squad", "group_sizes")
    arrays = {f: np.stack([c["arrays"][f] for c in pool]) for f in fields}
    arrays["rate"] = np.array([c["rate"] for c in pool])
    arrays["round"] = np.array([c["round"] for c in pool])
    meta = {"config": digest, "rounds_done": rounds_done, "log": log,
            "used": [[list(u) for u in c["used"]] for c in pool],
            "estimates": {f"{r}x{b}": {"w": lib.w.tolist(), "n": lib.n.tolist()} for (r, b), lib in libs.items()}}
    write_arrays(path, arrays, meta)


def _baselines(cfg, table, evaluator, reds, blues, out, k_random, k_flat, k_heldout, budget):
    pc = cfg.pipeline
    n_wh = len(cfg.sim.warehouses)
    # random population
    rand = random_population(k_random, pc.baseline_population, blues, reds, len(table.names), table.n_int, table.n_float, n_wh)
    rand = _with_groups(rand, reds)
    rwins = evaluator.wins(jax.random.fold_in(k_random, 1), rand, pc.episodes)
    random_res = heldout(evaluator, k_heldout, rand, rwins / pc.episodes, pc.heldout_episodes)
    # flat GA with the same episode budget
    gens = max(1, budget // (pc.baseline_population * pc.episodes))
    ga_cfg = GAConfig(population=pc.baseline_population, generations=gens, episodes=pc.episodes,
                      elitism=cfg.ga.elitism, tournament=cfg.ga.tournament, crossover=cfg.ga.crossover, mutation=cfg.ga.mutation)
    params = ga.GAParams(population=pc.baseline_population, elitism=cfg.ga.elitism, tournament=cfg.ga.tournament,
                         crossover=cfg.ga.crossover, mutation=cfg.ga.mutation, n_blues=blues, n_reds=reds,
                         n_heuristics=len(table.names), n_int=table.n_int, n_float=table.n_float, n_warehouses=n_wh)
    state, curve, _ = evolve(ga_cfg, params, k_flat, evaluator, out / "flat_ga.npz",
                             {"reds": reds, "blues": blues, "table": table.hash, "config": cfg.digest()}, 1)
    flat_res = heldout(evaluator, k_heldout, state.population, np.asarray(state.fitness), pc.heldout_episodes)
    flat_res["generations"] = gens
    return random_res, flat_res, curve


def _with_groups(pop: Chromosome, reds: int) -> Chromosome:
    """A flat team padded to the scenario's group axis: one squad holding every red."""
    p = pop.hid.shape[0]
    sizes = jnp.zeros((p, reds), jnp.int32).at[:, 0].set(reds)
    return Chromosome(pop.hid, pop.warehouse, pop.igenes, pop.fgenes, pop.squad, sizes, n_reds=reds)


def run_pipeline(cfg: RunConfig, table, red_table, run_dir: Path, progress=None) -> dict:
    from hdsl.runtime.sim import Tables

    tables = Tables(table, red_table)
    pop = max(cfg.pipeline.population, cfg.pipeline.baseline_population)
    items = min(cfg.stage1.chunk, pop * cfg.pipeline.episodes)
    libs = load_libraries(run_dir / "stage1", table.hash)
    if not libs:
        raise StorageError(f"{run_dir / 'stage1'}: no Stage 1 libraries; run Stage 1 first")
    out = {}
    for reds in cfg.pipeline.reds:
        for ratio in cfg.pipeline.ratios:
            blues = scenario_blues(reds, ratio)
            if progress:
                progress("scenario", reds=reds, blues=blues, ratio=ratio)
            evaluator = Evaluator(tables, cfg.sim, pop=pop, items=items, slots=items)
            out[(reds, ratio)] = run_scenario(cfg, table, evaluator, libs, reds, blues,
                                              run_dir / "pipeline" / f"R{reds}_B{blues}", progress)
    return out


__all__ = ["Library", "assemble", "cell_table", "heldout", "load_libraries", "refine", "run_pipeline", "run_scenario"]
