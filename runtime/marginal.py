"""The marginal value of a candidate heuristic to a library: what it adds to the GA's teams.

`marginal_screen(table, base, candidates, sim, red_table, settings)` answers,
for each candidate, "does a short Stage 1 GA find better teams when it may use
this heuristic too?". It runs, on a few declared cells (reds x blues):

* the *without* arm: the GA drawing heuristic ids from the base library alone;
* one *with* arm per candidate: the GA drawing from the base plus that candidate.

Every arm is the same short GA (`population`, `generations`, `episodes` per
generation; Stage 1's operators, `hdsl.runtime.ga`), run `replicates` times per
cell. Its keys depend on (seed, cell, replicate) only, never on the arm, so
every arm of a replicate sees the same fitness episodes (common random
numbers). Its first population is random but for one homogeneous team per
heuristic of the arm, at the declared defaults (`seed_homogeneous`): a GA this
short otherwise finds mostly what its random draws favour, and a renamed copy
of the library's best heuristic, which doubles that behaviour's share of the
draws, looks like a gain (tests/runtime/test_marginal.py has the numbers).
Each run's team choice is the GA's own: its top 10% by final-
generation fitness (ceil(population / 10) teams, ties by index). Those teams
are then measured on `heldout_episodes` held-out episodes, the same episodes
for every arm and replicate of a cell and never seen by the GA, so the reported
rates carry no winner's curse.

What is reported (`MarginalResult`):

* P_c,k(arm): the mean held-out win rate of run k's top teams in cell c
  (`base` also has the rate of the single fittest team, "best");
* a candidate's lift: mean over cells of mean over replicates of
  P(with) - P(without), and its *pick rate*: the share of blue slots of the
  with arm's top teams that run the candidate (0 = the GA never wanted it);
* the library's own scoreboard (`base`): per-cell P and how often each base
  heuristic is used by the without arm's top teams.

The interval. A lift is a difference of two GA outcomes, and a GA run is noisy:
a renamed copy of a library heuristic changes which teams a 6-generation GA
finds, so an interval over episodes alone would call it significant by chance.
The interval therefore treats the (cell, replicate) unit as the random draw it
is. A paired two-stage bootstrap, stratified by cell:

1. within each cell, K - 1 of its K replicates are drawn with replacement
   (Rao and Wu's rescaled bootstrap with m = K - 1, whose variance of the mean,
   s^2 / K, is unbiased even for K = 2; the plain bootstrap's would be
   (K - 1) / K of it);
2. the cell's held-out episodes are resampled with replacement, the same
   indices for every arm and replicate (the pairing of the common random
   numbers is kept; resampling both ways double-counts the interaction, which
   only widens the interval);
3. the resampled lift is the mean over cells of the resampled P(with) - P(without).

The interval is lift +- t * SE, with SE the standard deviation of the
bootstrap lifts and t Student's quantile at `confidence` with
cells * (replicates - 1) degrees of freedom (the replicate part of the
variance is estimated from that few differences; a normal quantile would
be too narrow). Per cell the same, with replicates - 1 degrees of freedom.
Intervals are clipped to [-1, 1]. Verdicts: "helps" (lo > 0), "hurts"
(hi < 0), else "no-lift". So replicates >= 2 is required: with one GA run a
cell, the run-to-run variation could not be measured.

Cost. Every arm runs cells x replicates GAs of generations x population x
episodes episodes, and measures ceil(population / 10) teams on
heldout_episodes episodes each:

    episodes = (1 + len(candidates)) * len(cells) * replicates
               * (generations * population * episodes + ceil(population / 10) * heldout_episodes)

(the defaults: 21,504 episodes an arm, 43,008 for one candidate).

Compilation. One table holds the base and every candidate; the GA runs on
local ids 0..n-1 of the arm's heuristics, mapped to the table's ids before
simulating, and draws as many parameter genes as the arm's programs use
(padded to the table's width with zeros, which no program of the arm reads).
So an arm's numbers depend only on its own heuristics (in order), the
settings and the seed, not on the other candidates in the table, and the
whole screen compiles the simulator once per team shape (`plan_shapes`: all
cells padded to the largest, for a screen of this size); a new table (another
hash) compiles again.

Deterministic: the same table, names, settings and seed give the same numbers.

Imports: `hdsl.runtime.ga`, `chromosome`, `stage1` (the Evaluator and the
shape plan), `sim` (Tables), jax and NumPy; nothing of the LLM tooling.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Callable, Sequence

import jax
import numpy as np

from hdsl.dsl.errors import UserError
from hdsl.runtime import ga
from hdsl.runtime.chromosome import Chromosome, default_genes, take

MAX_REDS = 16  # screening cells are small by design: a short GA on a large cell measures little, at r x b cost
MAX_BLUES = 16
VERDICTS = ("helps", "hurts", "no-lift")
_TAG = 0x4D52  # "MR": keeps the screen's keys apart from Stage 1's (same seed, same cell)


class MarginalError(UserError, ValueError):
    """Bad settings or names for a marginal screen (exit 2 in the CLI)."""


@dataclass(frozen=True)
class MarginalSettings:
    """What a marginal screen runs: the cells, the short GA per arm, the held-out
    measurement and the interval (see the module docstring)."""

    cells: tuple[tuple[int, int], ...] = ((2, 3), (3, 4), (4, 6))  # (reds, blues): declared screening cells
    population: int = 32
    generations: int = 6
    episodes: int = 16  # fitness episodes per chromosome and generation
    heldout_episodes: int = 128  # where arms are compared (common random numbers)
    replicates: int = 2  # GA seeds per cell and arm
    seed: int = 0
    confidence: float = 0.95
    bootstrap: int = 2000
    # Stage 1's operators (the run config's defaults)
    elitism: float = 0.2
    tournament: int = 2
    crossover: float = 0.7
    mutation: float = 0.1
    # the initial population holds one homogeneous team (defaults) per heuristic of the arm (module docstring)
    seed_homogeneous: bool = True

    @property
    def n_top(self) -> int:
        """Teams measured on the held-out episodes per run: the GA's top 10%."""
        return max(1, math.ceil(self.population / 10))

    def arm_episodes(self) -> int:
        """Episodes one arm simulates: every cell and replicate, the GA and the held-out measurement."""
        per_run = self.generations * self.population * self.episodes + self.n_top * self.heldout_episodes
        return len(self.cells) * self.replicates * per_run

    def episodes_for(self, n_candidates: int) -> int:
        """Episodes a screen of n candidates simulates (the without arm and one with arm each)."""
        return (1 + n_candidates) * self.arm_episodes()

    def check(self) -> None:
        """Raise MarginalError naming the first bad setting."""
        cells = self.cells
        if not isinstance(cells, (tuple, list)) or not cells:
            raise MarginalError("cells: give at least one (reds, blues) cell")
        seen = set()
        for cell in cells:
            if not (isinstance(cell, (tuple, list)) and len(cell) == 2
                    and all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in cell)):
                raise MarginalError(f"cells: expected (reds, blues) pairs of integers, got {cell!r}")
            r, b = (int(x) for x in cell)
            if not (1 <= r <= MAX_REDS and 1 <= b <= MAX_BLUES):
                raise MarginalError(f"cells: {r}x{b} is outside the screening range (reds 1..{MAX_REDS}, blues 1..{MAX_BLUES})")
            if (r, b) in seen:
                raise MarginalError(f"cells: {r}x{b} is given twice")
            seen.add((r, b))
        for name, lo in (("population", 2), ("generations", 1), ("episodes", 1), ("heldout_episodes", 1),
                         ("bootstrap", 100), ("tournament", 1)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < lo:
                raise MarginalError(f"{name}: expected an integer >= {lo}, got {v!r}")
        if not isinstance(self.replicates, (int, np.integer)) or isinstance(self.replicates, bool) or self.replicates < 2:
            raise MarginalError(f"replicates: expected an integer >= 2, got {self.replicates!r} (the interval needs at least "
                                "two GA runs per cell to include the GA's run-to-run variation)")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or not 0 <= self.seed < 2**32:
            raise MarginalError(f"seed: expected an integer in [0, 2^32), got {self.seed!r}")
        if not (isinstance(self.confidence, (int, float)) and 0.5 <= float(self.confidence) < 1.0):
            raise MarginalError(f"confidence: expected a number in [0.5, 1), got {self.confidence!r}")
        for name, hi_open in (("elitism", True), ("crossover", False), ("mutation", False)):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0 or v > 1 or (hi_open and v >= 1):
                raise MarginalError(f"{name}: expected a number in [0, 1{')' if hi_open else ']'}, got {v!r}")

    def to_json(self) -> dict:
        d = asdict(self)
        d["cells"] = [f"{r}x{b}" for r, b in self.cells]
        return d


@dataclass
class CandidateLift:
    """One candidate's marginal value: what the with arm gained over the without arm."""

    name: str
    lift: float  # mean over cells of P(with) - P(without) (held-out, top-10% mean, mean over replicates)
    lo: float  # the paired interval at settings.confidence (module docstring)
    hi: float
    pick_rate: float  # share of blue slots of the with arm's top teams that run the candidate
    verdict: str  # "helps" (lo > 0), "hurts" (hi < 0), "no-lift"
    per_cell: list[dict] = field(default_factory=list)  # per cell: cell, with, without, lift, lo, hi, pick_rate, best_*
    se: float = 0.0  # the bootstrap standard error of the lift
    df: int = 0  # the t quantile's degrees of freedom

    def to_json(self) -> dict:
        return {"name": self.name, "lift": self.lift, "lo": self.lo, "hi": self.hi, "pick_rate": self.pick_rate,
                "verdict": self.verdict, "se": self.se, "df": self.df, "per_cell": [dict(c) for c in self.per_cell]}


@dataclass
class MarginalResult:
    """A marginal screen's results. `base`: the library-alone arm (names; per cell the
    held-out P of the top-10% teams and of the fittest team, each replicate's, and
    the heuristics' usage by the top teams; the same pooled over cells)."""

    base: dict
    candidates: list[CandidateLift]
    episodes: int  # simulated episodes spent, all arms
    settings: MarginalSettings = field(default_factory=MarginalSettings)
    seconds: float = 0.0  # wall-clock of the screen, compilation included

    def to_json(self) -> dict:
        return {"settings": self.settings.to_json(), "episodes": self.episodes, "seconds": round(self.seconds, 3),
                "base": self.base, "candidates": [c.to_json() for c in self.candidates]}

    def helping(self) -> list[CandidateLift]:
        return [c for c in self.candidates if c.verdict == "helps"]


# ---------------------------------------------------------------- statistics


def _t_two_sided(t: float, df: int) -> float:
    """P(|T| < t) for Student's t with integer df >= 1 (Abramowitz and Stegun 26.7.3-4)."""
    theta = math.atan(t / math.sqrt(df))
    c2 = math.cos(theta) ** 2
    if df % 2:  # odd
        term, total = math.cos(theta), 0.0
        if df > 1:
            total = term
            for k in range(3, df - 1, 2):
                term *= c2 * (k - 1) / k
                total += term
        return (2.0 / math.pi) * (theta + math.sin(theta) * total)
    term, total = 1.0, 1.0
    for k in range(2, df - 1, 2):
        term *= c2 * (k - 1) / k
        total += term
    return math.sin(theta) * total


def t_quantile(confidence: float, df: int) -> float:
    """t with P(|T| < t) = confidence, Student's t with df degrees of freedom (bisection)."""
    if df < 1:
        raise ValueError("df must be at least 1")
    lo, hi = 0.0, 1.0
    while _t_two_sided(hi, df) < confidence:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _t_two_sided(mid, df) < confidence:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12:
            break
    return 0.5 * (lo + hi)


def _verdict(lo: float, hi: float) -> str:
    return "helps" if lo > 0 else "hurts" if hi < 0 else "no-lift"


def bootstrap_means(y: np.ndarray, resamples: int, rng: np.random.Generator) -> np.ndarray:
    """The two-stage bootstrap of one cell (module docstring): y is (arms, K, H), each
    arm's per-episode rate per replicate; returns (resamples, arms), each resample's
    mean over K - 1 replicates drawn with replacement and H episodes drawn with
    replacement, the same draws for every arm."""
    arms, k, h = y.shape
    out = np.empty((resamples, arms))
    for s0 in range(0, resamples, 250):  # bounded memory
        n = min(250, resamples - s0)
        ep = rng.multinomial(h, np.full(h, 1.0 / h), size=n) / h  # (n, H) episode weights
        rep = rng.multinomial(k - 1, np.full(k, 1.0 / k), size=n) / (k - 1)  # (n, K) replicate weights
        per_rep = np.einsum("nh,akh->nak", ep, y)
        out[s0 : s0 + n] = np.einsum("nk,nak->na", rep, per_rep)
    return out


def _interval(estimate: float, boots: np.ndarray, confidence: float, df: int) -> tuple[float, float, float]:
    se = float(np.std(boots, ddof=1)) if len(boots) > 1 else 0.0
    half = t_quantile(confidence, df) * se
    return max(-1.0, estimate - half), min(1.0, estimate + half), se


# ---------------------------------------------------------------- keys


def screen_keys(seed: int, reds: int, blues: int, replicate: int):
    """(k_init, k_ask, k_eval, k_heldout): the GA's keys of one (cell, replicate), and
    the cell's held-out key (the same for every replicate and arm). No key depends on the arm."""
    cell = jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), _TAG), reds), blues)
    k_heldout = jax.random.fold_in(cell, 0)
    k_init, k_ask, k_eval = jax.random.split(jax.random.fold_in(jax.random.fold_in(cell, 1), replicate), 3)
    return k_init, k_ask, k_eval, k_heldout


# ---------------------------------------------------------------- arms


def _slot_counts(table, ids: Sequence[int]) -> tuple[int, int]:
    """Int and float parameter genes the programs `ids` of the table read."""
    n_int = max((sum(p.type == "int" for p in table.params[h]) for h in ids), default=0)
    n_float = max((sum(p.type != "int" for p in table.params[h]) for h in ids), default=0)
    return n_int, n_float


@dataclass(frozen=True)
class _Arm:
    name: str  # "base" or the candidate's name
    ids: tuple[int, ...]  # the table's ids the GA may draw, in order (local id i = ids[i])
    n_int: int
    n_float: int

    def to_table(self, pop: Chromosome, table_int: int, table_float: int) -> Chromosome:
        """The GA's local chromosome as the table's: ids mapped, parameter genes padded with zeros."""
        ids = np.asarray(self.ids, np.int32)
        hid = ids[np.asarray(pop.hid)]
        ig = np.asarray(pop.igenes)
        fg = np.asarray(pop.fgenes)
        ig = np.concatenate([ig, np.zeros(ig.shape[:-1] + (table_int - ig.shape[-1],), ig.dtype)], axis=-1)
        fg = np.concatenate([fg, np.zeros(fg.shape[:-1] + (table_float - fg.shape[-1],), fg.dtype)], axis=-1)
        return Chromosome(hid, np.asarray(pop.warehouse), ig, fg, np.asarray(pop.squad), np.asarray(pop.group_sizes),
                          n_reds=pop.n_reds)


def _seeded(pop: Chromosome, arm: _Arm, table, n_warehouses: int) -> Chromosome:
    """The random initial population with members 0..n-1 replaced by the arm's n
    heuristics as homogeneous teams at their declared defaults (blue i at warehouse i mod W)."""
    hid, wh = np.array(pop.hid), np.array(pop.warehouse)
    ig, fg = np.array(pop.igenes), np.array(pop.fgenes)
    b = hid.shape[1]
    for i, h in enumerate(arm.ids):
        di, df = default_genes(table, h)
        hid[i] = i
        wh[i] = np.arange(b) % n_warehouses
        ig[i] = di[: arm.n_int]
        fg[i] = df[: arm.n_float]
    return Chromosome(hid, wh, ig, fg, np.asarray(pop.squad), np.asarray(pop.group_sizes), n_reds=pop.n_reds)


@dataclass
class _Run:
    """One GA run of one arm in one (cell, replicate): its top teams on the held-out episodes."""

    outcomes: np.ndarray  # (n_top, H) bool, best first
    hids: np.ndarray  # (n_top, b) the top teams' heuristics, table ids


def _run_arm(arm: _Arm, table, evaluator, settings: MarginalSettings, reds: int, blues: int, replicate: int,
             n_warehouses: int) -> _Run:
    k_init, k_ask, k_eval, k_heldout = screen_keys(settings.seed, reds, blues, replicate)
    params = ga.GAParams(population=settings.population, elitism=settings.elitism, tournament=settings.tournament,
                         crossover=settings.crossover, mutation=settings.mutation, n_blues=blues, n_reds=reds,
                         n_heuristics=len(arm.ids), n_int=arm.n_int, n_float=arm.n_float, n_warehouses=n_warehouses)
    state = ga.init(k_init, params)
    if settings.seed_homogeneous:
        state = replace(state, population=_seeded(state.population, arm, table, n_warehouses))
    for g in range(settings.generations):
        pop = state.population if g == 0 else ga.ask(jax.random.fold_in(k_ask, g), state, params)
        wins = evaluator.wins(jax.random.fold_in(k_eval, g), arm.to_table(pop, table.n_int, table.n_float),
                              settings.episodes)
        state = ga.tell(state, pop, (wins / settings.episodes).astype(np.float32), params)
    top = ga.rank_order(state.fitness)[: settings.n_top]
    chosen = arm.to_table(take(state.population, top), table.n_int, table.n_float)
    out = evaluator.outcomes(k_heldout, chosen, settings.heldout_episodes)
    return _Run(out, np.asarray(chosen.hid))


# ---------------------------------------------------------------- the screen


def _check_names(table, base: Sequence[str], candidates: Sequence[str]) -> None:
    names = tuple(getattr(table, "names", ()))
    if getattr(table, "kind", "heuristic") != "heuristic":
        raise MarginalError(f"the table holds {table.kind} programs; a marginal screen needs defender heuristics")
    if isinstance(base, str) or isinstance(candidates, str):
        raise MarginalError("base and candidates are sequences of program names, not one string")
    if not base:
        raise MarginalError("base: the library is empty; give at least one heuristic")
    for what, group in (("base", base), ("candidate", candidates)):
        seen = set()
        for n in group:
            if n not in names:
                raise MarginalError(f"{what} {n!r} is not in the table (it holds: {', '.join(names)})")
            if n in seen:
                raise MarginalError(f"{what} {n!r} is given twice")
            seen.add(n)
    clash = sorted(set(base) & set(candidates))
    if clash:
        raise MarginalError(f"candidate {clash[0]!r} is already in the base library")


def marginal_screen(table, base: Sequence[str], candidates: Sequence[str], sim, red_table,
                    settings: MarginalSettings = MarginalSettings(),
                    progress: Callable[..., None] | None = None) -> MarginalResult:
    """Each candidate's lift to the base library (module docstring).

    table: one HeuristicTable holding the base and every candidate; base and
    candidates: program names in it (disjoint); sim: the SimConfig; red_table:
    the attackers' table. `progress(event, **info)`, when given, receives
    "start" (arms, runs, episodes), "run" (arm, cell, replicate, index, total)
    before each GA run, and "done" (seconds). Raises MarginalError on bad
    settings or names."""
    from hdsl.runtime.sim import Tables
    from hdsl.runtime.stage1 import Evaluator, plan_shapes

    settings.check()
    _check_names(table, base, candidates)
    if settings.seed_homogeneous and len(base) + (1 if candidates else 0) > settings.population:
        raise MarginalError(f"population: {settings.population} cannot hold one homogeneous seed team per heuristic "
                            f"({len(base) + 1} with a candidate); raise it or set seed_homogeneous off")
    t0 = time.perf_counter()
    cells = [(int(r), int(b)) for r, b in settings.cells]
    index = {n: i for i, n in enumerate(table.names)}
    base_ids = tuple(index[n] for n in base)
    arms = [_Arm("base", base_ids, *_slot_counts(table, base_ids))]
    for name in candidates:
        ids = base_ids + (index[name],)
        arms.append(_Arm(name, ids, *_slot_counts(table, ids)))
    items = settings.population * settings.episodes
    evaluator = Evaluator(Tables(table, red_table), sim, pop=settings.population, items=items,
                          slots=items)
    per_cell_eps = len(arms) * settings.replicates * (settings.generations * items + settings.n_top * settings.heldout_episodes)
    plan = plan_shapes(cells, per_cell_eps, "auto")
    n_wh = sim.n_warehouses
    total = len(cells) * settings.replicates * len(arms)
    if progress:
        progress("start", arms=len(arms), runs=total, episodes=settings.episodes_for(len(candidates)))
    runs: dict[tuple[int, int, int], _Run] = {}  # (cell index, replicate, arm index) -> run
    i = 0
    for c, (r, b) in enumerate(cells):
        shaped = Evaluator(evaluator.tables, sim, evaluator.pop, evaluator.items, evaluator.slots, team=plan[(r, b)])
        for k in range(settings.replicates):
            for a, arm in enumerate(arms):
                if progress:
                    progress("run", arm=arm.name, cell=(r, b), replicate=k, index=i, total=total)
                runs[(c, k, a)] = _run_arm(arm, table, shaped, settings, r, b, k, n_wh)
                i += 1
    result = _summarise(table, arms, cells, runs, settings)
    result.seconds = time.perf_counter() - t0
    if progress:
        progress("done", seconds=result.seconds)
    return result


def _usage(hids: list[np.ndarray], ids: Sequence[int], names: Sequence[str]) -> dict[str, float]:
    """Share of the blue slots of the given teams that run each of `ids`."""
    flat = np.concatenate([h.ravel() for h in hids])
    return {names[h]: round(float(np.mean(flat == h)), 6) for h in ids}


def _summarise(table, arms: list[_Arm], cells, runs: dict, settings: MarginalSettings) -> MarginalResult:
    K, H = settings.replicates, settings.heldout_episodes
    names = table.names
    C = len(cells)
    # y[c]: (arms, K, H) per-episode top-10% mean rate; best[c]: (arms, K) the fittest team's held-out rate
    y = [np.stack([np.stack([runs[(c, k, a)].outcomes.mean(axis=0) for k in range(K)]) for a in range(len(arms))])
         for c in range(C)]
    best = [np.array([[runs[(c, k, a)].outcomes[0].mean() for k in range(K)] for a in range(len(arms))]) for c in range(C)]
    # the cells' bootstrap, one stream for the whole screen: the same draws whatever the arms
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([settings.seed, _TAG])))
    boots = [bootstrap_means(y[c], settings.bootstrap, rng) for c in range(C)]  # (B, arms) each
    p = [y[c].mean(axis=(1, 2)) for c in range(C)]  # (arms,) per cell

    base_cells = []
    for c, (r, b) in enumerate(cells):
        hids = [runs[(c, k, 0)].hids[:, :b] for k in range(K)]
        base_cells.append({
            "cell": f"{r}x{b}", "reds": r, "blues": b, "top10": round(float(p[c][0]), 6),
            "best": round(float(best[c][0].mean()), 6),
            "replicates": [{"top10": round(float(y[c][0, k].mean()), 6), "best": round(float(best[c][0, k]), 6)}
                           for k in range(K)],
            "usage": _usage(hids, arms[0].ids, names)})
    all_base = [runs[(c, k, 0)].hids[:, : cells[c][1]] for c in range(C) for k in range(K)]
    base = {"names": [names[h] for h in arms[0].ids], "top10": round(float(np.mean([p[c][0] for c in range(C)])), 6),
            "best": round(float(np.mean([best[c][0].mean() for c in range(C)])), 6),
            "usage": _usage(all_base, arms[0].ids, names), "cells": base_cells,
            "episodes": settings.arm_episodes(), "n_top": settings.n_top, "heldout_episodes": H}

    lifts = []
    df_all, df_cell = C * (K - 1), K - 1
    for a in range(1, len(arms)):
        h = arms[a].ids[-1]
        per_cell, picks = [], []
        for c, (r, b) in enumerate(cells):
            d = float(p[c][a] - p[c][0])
            lo, hi, se = _interval(d, boots[c][:, a] - boots[c][:, 0], settings.confidence, df_cell)
            hids = np.concatenate([runs[(c, k, a)].hids[:, :b].ravel() for k in range(K)])
            pick = float(np.mean(hids == h))
            picks.append(pick)
            per_cell.append({"cell": f"{r}x{b}", "with": round(float(p[c][a]), 6), "without": round(float(p[c][0]), 6),
                             "lift": round(d, 6), "lo": round(lo, 6), "hi": round(hi, 6), "se": round(se, 6),
                             "pick_rate": round(pick, 6), "best_with": round(float(best[c][a].mean()), 6),
                             "best_without": round(float(best[c][0].mean()), 6),
                             "replicates": [round(float(y[c][a, k].mean() - y[c][0, k].mean()), 6) for k in range(K)]})
        lift = float(np.mean([p[c][a] - p[c][0] for c in range(C)]))
        total = np.mean([boots[c][:, a] - boots[c][:, 0] for c in range(C)], axis=0)
        lo, hi, se = _interval(lift, total, settings.confidence, df_all)
        lifts.append(CandidateLift(arms[a].name, round(lift, 6), round(lo, 6), round(hi, 6),
                                   round(float(np.mean(picks)), 6), _verdict(lo, hi), per_cell, round(se, 6), df_all))
    return MarginalResult(base, lifts, settings.episodes_for(len(arms) - 1), settings)


__all__ = ["CandidateLift", "MarginalError", "MarginalResult", "MarginalSettings", "bootstrap_means",
           "marginal_screen", "screen_keys", "t_quantile"]
