"""Stages 2-4 and the baselines over a grid of large scenarios (R reds, B = round(R * ratio) blues).

Per scenario (pipeline/R{R}_B{B}/), all described in docs/pipeline.md:

- Stage 2: the exact DP over Stage 1's held-out P(r, b) (stage1/ptable.json)
  gives the best M allocations.
- Stage 3 (round 0): for each allocation, a sub-chromosome per group sampled
  from its cell's library with probability proportional to its estimate,
  concatenated into a full chromosome (squad = group index, group sizes = the
  allocation's reds) and evaluated in the full scenario (common random numbers).
- Stage 4 (rounds 1..): every library member's estimate is refined from its
  Stage 1 estimate w1 with all the full-scenario evidence it has so far:
      w = K/(n+K) * w1 + n/(n+K) * w_obs,
  n = its full-scenario episodes (or evaluations) over every round so far,
  w_obs = the attributed win rate over them (`pipeline.refinement =
  "accumulate"`, the paper). The refined w are the next round's sampling
  weights; the fittest 20% of distinct chromosomes so far are carried into each
  round and re-evaluated, so their evidence accumulates. The other new
  chromosomes are `pipeline.proposal`: by default half swaps (an elite with one
  group's member replaced) and half drawn from MemberModel, an additive model
  of the members' effects (Thompson sampling).
- Baselines: a random population; the Stage 1 GA's own settings run directly on
  the large scenario (the paper's baseline); and a GA with the episode budget of
  Stages 3-4 (matched budget).

Selection is honest: each method's candidates are shortlisted on the episodes
they were trained on (pooled over every round they played), the shortlist is
raced on validation episodes shared by every method, and its best and top-10%
are chosen on the validation wins alone. Only then are they measured on the
held-out episodes (one key per scenario, the same for every method), and the
methods compared pairwise on those same episodes with paired bootstrap
intervals on the difference.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from hdsl.runtime import dp, ga
from hdsl.runtime.chromosome import FIELDS, INT_GENE_SPAN, Chromosome, random_population, take
from hdsl.runtime.runconfig import GAConfig, RunConfig
from hdsl.runtime.stage1 import Evaluator, cell_episodes, cells, evolve, smoothed, wilson
from hdsl.runtime.storage import StorageError, read_arrays, read_json, write_arrays, write_json

ELITE_FRACTION = 0.2
METHODS = ("random", "ga", "ga_matched", "stage3", "stage4")
# (a, b): the pairs of methods compared on the held-out episodes, a - b
COMPARISONS = (("stage4", "stage3"), ("stage3", "ga"), ("ga", "random"), ("stage4", "ga"), ("stage3", "ga_matched"))


@dataclass
class Library:
    """One cell's library: sub-chromosomes, their Stage 1 estimates and their full-scenario evidence."""

    reds: int
    blues: int
    hid: np.ndarray  # (L, b)
    warehouse: np.ndarray  # (L, b)
    igenes: np.ndarray  # (L, b, n_int)
    fgenes: np.ndarray  # (L, b, n_float)
    prior: np.ndarray  # (L,) Stage 1 estimate w1: smoothed win rate on Stage 1's re-evaluation set
    w: np.ndarray = field(default=None)  # (L,) current estimate (the sampling weight)
    n: np.ndarray = field(default=None)  # (L,) full-scenario evidence behind w (pipeline.count units)
    s: np.ndarray = field(default=None)  # (L,) credited wins in those units: w_obs = s / n

    def __post_init__(self):
        self.prior = np.asarray(self.prior, float)
        self.w = self.prior.copy() if self.w is None else np.asarray(self.w, float)
        self.n = np.zeros_like(self.prior) if self.n is None else np.asarray(self.n, float)
        self.s = np.zeros_like(self.prior) if self.s is None else np.asarray(self.s, float)

    def fresh(self) -> "Library":
        """A copy with no full-scenario evidence (each scenario refines its own copy)."""
        return Library(self.reds, self.blues, self.hid, self.warehouse, self.igenes, self.fgenes, self.prior.copy())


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
        libs[(r, b)] = Library(r, b, arrays["lib_hid"], arrays["lib_warehouse"], arrays["lib_igenes"], arrays["lib_fgenes"],
                               smoothed(arrays["wins"], arrays["episodes"]))
    return libs


def load_ptable(stage1_dir: Path) -> np.ndarray:
    """Stage 1's held-out P(r, b) (rows reds 1.., columns blues 1..; a cell not evolved: NaN, left out of the DP)."""
    f = Path(stage1_dir) / "ptable.json"
    table = read_json(f)
    try:
        p = np.asarray(table["p"], float)
        n = np.asarray(table["episodes"], float)
    except (KeyError, TypeError, ValueError):
        raise StorageError(f"{f}: not a P(r, b) table") from None
    if p.ndim != 2 or p.shape != n.shape:
        raise StorageError(f"{f}: not a P(r, b) table")
    return dp.mask_unmeasured(p, n > 0)


def cell_table(libs: dict, k: int, b_max: int, base: np.ndarray | None = None) -> np.ndarray:
    """P(r, b) from the libraries' current estimates: each cell's best w. With
    `base`, a cell none of whose members has full-scenario evidence keeps base's value.
    A cell with no library is NaN: the DP leaves it out."""
    p = np.full((k, b_max), np.nan)
    for (r, b), lib in libs.items():
        if r <= k and b <= b_max:
            tried = lib.n > 0
            if base is not None and not tried.any():
                p[r - 1, b - 1] = base[r - 1, b - 1]
            else:
                p[r - 1, b - 1] = float(lib.w.max())
    return p


# ---------------------------------------------------------------- Stage 3: assembly


def assemble(rng: np.random.Generator, allocation: dp.Allocation, libs: dict, n_groups_max: int, mode: str,
             fixed: dict[int, int] | None = None):
    """One full chromosome (as NumPy arrays) and the library members it used.

    mode "sub": a whole sub-chromosome per group, chosen with probability
    proportional to w; mode "gene": every agent gene of a group drawn from its
    own independently chosen member (the paper's failing ablation). `fixed`
    maps a group index to the member it must use (mode "sub")."""
    hid, wh, ig, fg, squad, used = [], [], [], [], [], []
    for gi, (r, b) in enumerate(allocation.groups):
        lib = libs[(r, b)]
        prob = lib.w / lib.w.sum()
        if mode == "sub":
            j = fixed[gi] if fixed and gi in fixed else int(rng.choice(len(prob), p=prob))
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


def swap_one_group(rng: np.random.Generator, parent: "Candidate", libs: dict, n_groups_max: int = 0):
    """A copy of `parent` with one group's sub-chromosome replaced by another member of its cell's
    library, drawn in proportion to the refined weights (the same member again only when it is the only one)."""
    gi = int(rng.integers(len(parent.used)))
    r, b, old = parent.used[gi]
    lib = libs[(r, b)]
    w = lib.w.copy()
    if len(w) > 1 and old >= 0:
        w[old] = 0.0
    j = int(rng.choice(len(w), p=w / w.sum())) if w.sum() > 0 else max(old, 0)
    arrays = {f: np.array(v, copy=True) for f, v in parent.arrays.items()}
    slots = np.flatnonzero(arrays["squad"] == gi)
    arrays["hid"][slots] = lib.hid[j]
    arrays["warehouse"][slots] = lib.warehouse[j]
    arrays["igenes"][slots] = lib.igenes[j]
    arrays["fgenes"][slots] = lib.fgenes[j]
    used = list(parent.used)
    used[gi] = (r, b, j)
    return arrays, used


def mutate_one_group(rng: np.random.Generator, parent: "Candidate", params) -> tuple[dict, list]:
    """A copy of `parent` with the agent genes of one group mutated as the GA mutates (each field resampled with
    probability params.mutation, at least one): the group no longer is a library member, so its entry in
    `used` becomes (r, b, -1) and earns no credit."""
    gi = int(rng.integers(len(parent.used)))
    r, b, _ = parent.used[gi]
    arrays = {f: np.array(v, copy=True) for f, v in parent.arrays.items()}
    slots = np.flatnonzero(arrays["squad"] == gi)
    fields = [("hid", lambda: rng.integers(0, params.n_heuristics)), ("warehouse", lambda: rng.integers(0, params.n_warehouses))]
    sites = [(f, s, None) for f, _ in fields for s in slots]
    sites += [("igenes", s, k) for s in slots for k in range(arrays["igenes"].shape[-1])]
    sites += [("fgenes", s, k) for s in slots for k in range(arrays["fgenes"].shape[-1])]
    hit = rng.random(len(sites)) < params.mutation
    if not hit.any():
        hit[int(rng.integers(len(sites)))] = True
    fresh = {"hid": lambda: rng.integers(0, params.n_heuristics), "warehouse": lambda: rng.integers(0, params.n_warehouses),
             "igenes": lambda: rng.integers(0, INT_GENE_SPAN), "fgenes": lambda: rng.random()}
    for (f, slot, k), h in zip(sites, hit):
        if h:
            if k is None:
                arrays[f][slot] = fresh[f]()
            else:
                arrays[f][slot, k] = fresh[f]()
    used = list(parent.used)
    used[gi] = (r, b, -1)
    return arrays, used


def stack_arrays(items: list[dict], n_reds: int) -> Chromosome:
    return Chromosome(*(jnp.asarray(np.stack([it[f] for it in items])) for f in FIELDS), n_reds=n_reds)


def signature(arrays: dict) -> bytes:
    return b"".join(np.asarray(arrays[f]).tobytes() for f in FIELDS)


# ---------------------------------------------------------------- Stage 4: refinement


def refine(libs: dict, used_per_chrom: list[list[tuple[int, int, int]]], n_groups: list[int], wins: np.ndarray,
           episodes: int, prior_k: float, attribution: str, refinement: str = "accumulate", count: str = "episodes") -> dict:
    """Fold one round's results into the library estimates (in place); returns the evidence credited per member.

    Every evaluated chromosome counts toward every member it used: with
    count "episodes" each of its episodes is one unit of n, with "evaluations"
    the evaluation is one unit. The credit of a unit is the chromosome's win rate
    ("full") or its G-th root ("share", a per-group probability).

    refinement "accumulate" (the paper): n and the credit sum accumulate over
    every round, and w = K/(n+K) * w1 + n/(n+K) * (credit / n) with w1 the Stage 1
    estimate, so the prior enters once. "per_round": this round's evidence alone,
    shrunk toward the previous estimate, w = K/(n_r+K) * w + n_r/(n_r+K) * w_obs_r."""
    acc: dict[tuple[int, int, int], list[float]] = {}
    unit = float(episodes) if count == "episodes" else 1.0
    for used, g, w in zip(used_per_chrom, n_groups, wins):
        rate = float(w) / episodes
        credit = rate ** (1.0 / max(1, g)) if attribution == "share" else rate
        for member in set(used):
            if member[2] < 0:  # a mutated group: not a library member
                continue
            a = acc.setdefault(member, [0.0, 0.0])
            a[0] += credit * unit
            a[1] += unit
    for (r, b, j), (credit_sum, n) in acc.items():
        lib = libs[(r, b)]
        if refinement == "accumulate":
            lib.n[j] += n
            lib.s[j] += credit_sum
            lib.w[j] = prior_k / (lib.n[j] + prior_k) * lib.prior[j] + lib.n[j] / (lib.n[j] + prior_k) * (lib.s[j] / lib.n[j])
        else:
            lib.w[j] = prior_k / (n + prior_k) * lib.w[j] + n / (n + prior_k) * (credit_sum / n)
            lib.n[j] += n
            lib.s[j] += credit_sum
    return {f"{r}x{b}#{j}": v[1] for (r, b, j), v in acc.items()}


# ---------------------------------------------------------------- Stage 4: an additive model of the members


MEMBER_SD = 0.1  # prior sd of one member's effect on its team's win rate (the model proposal)


@dataclass
class MemberModel:
    """A team's win rate modelled as mu + the sum of its groups' member effects theta,
    fitted by weighted ridge regression over every distinct chromosome played so far.
    Teams that differ in one group are contrasts of those two members; the fit pools
    every such contrast, which the per-member credit of `refine` cannot do. Only
    contrasts within a cell are identified (a team has one member per group, so a
    cell's level trades off against the intercept): draws come from the joint
    posterior, in which that shared level cancels."""

    index: dict  # (r, b, j) -> column of theta (column 0 is the intercept)
    mean: np.ndarray
    cov: np.ndarray
    chol: np.ndarray

    def draw(self, rng: np.random.Generator, r: int, b: int, n_members: int) -> int:
        """The member of cell (r, b) with the highest effect in one draw from the posterior
        (Thompson sampling); a cell no candidate played draws from the prior N(0, MEMBER_SD^2)."""
        cols = [self.index.get((r, b, j)) for j in range(n_members)]
        if any(c is None for c in cols):
            return int(np.argmax(MEMBER_SD * rng.standard_normal(n_members)))
        return int(np.argmax((self.mean + self.chol @ rng.standard_normal(len(self.mean)))[cols]))


def fit_members(cands: list["Candidate"], libs: dict) -> MemberModel:
    """The posterior of the member effects given every candidate's (wins, episodes), a
    Gaussian approximation: each team's rate has variance p(1-p)/episodes (p the pooled rate),
    each effect the prior N(0, MEMBER_SD^2) (members of a played cell that were never played
    keep it), the intercept a flat prior."""
    played = sorted({(r, b) for c in cands for r, b, j in c.used if j >= 0})
    keys = [(r, b, j) for r, b in played for j in range(len(libs[(r, b)].w))]
    index = {m: i + 1 for i, m in enumerate(keys)}
    x = np.zeros((len(cands), len(keys) + 1))
    x[:, 0] = 1.0
    for t, c in enumerate(cands):
        for m in c.used:
            if m[2] >= 0:
                x[t, index[m]] += 1.0
    e = np.array([c.episodes for c in cands], float)
    y = np.array([c.wins for c in cands], float) / np.maximum(e, 1.0)
    p = float(np.clip(y @ e / max(e.sum(), 1.0), 0.02, 0.98))
    wt = e / (p * (1 - p))
    h = x.T @ (x * wt[:, None])
    h[np.arange(1, len(keys) + 1), np.arange(1, len(keys) + 1)] += 1.0 / MEMBER_SD**2
    h[0, 0] += 1e-6
    cov = np.linalg.inv(h)
    cov = (cov + cov.T) / 2
    chol = np.linalg.cholesky(cov + 1e-12 * np.eye(len(cov)))
    return MemberModel(index, cov @ (x.T @ (wt * y)), cov, chol)


def model_sample(rng: np.random.Generator, allocation: dp.Allocation, libs: dict, n_groups_max: int, model: MemberModel):
    """A fresh chromosome for `allocation` whose every group takes the member chosen by
    Thompson sampling from `model` (one independent draw per group)."""
    fixed = {gi: model.draw(rng, r, b, len(libs[(r, b)].w)) for gi, (r, b) in enumerate(allocation.groups)}
    return assemble(rng, allocation, libs, n_groups_max, "sub", fixed=fixed)


# ---------------------------------------------------------------- candidates, selection, held-out statistics


@dataclass
class Candidate:
    """A distinct full chromosome and the training evidence it has: over every
    round it played (wins, episodes) and in round 0 alone (Stage 3's view)."""

    arrays: dict
    used: list
    wins: int = 0
    episodes: int = 0
    first_round: int = 0
    wins0: int = 0
    episodes0: int = 0


def scenario_blues(reds: int, ratio: float) -> int:
    return int(round(reds * ratio))


def n_top(population: int) -> int:
    """The size of a method's "top 10%": a tenth of its per-generation population."""
    return max(1, math.ceil(0.1 * population))


def shortlist_size(top: int) -> int:
    return 2 * top + 2


VALIDATION_PASSES = 3


def shrunk_rates(wins, episodes) -> np.ndarray:
    """Empirical-Bayes win rates: each candidate's wins shrunk toward the candidates' mean
    rate m with a Beta(kappa m, kappa (1 - m)) prior, kappa fitted by moments (the spread of
    the true rates = the observed spread less the binomial noise). A candidate seen on few
    episodes is pulled toward m more than one seen on many, so ranking by it does not
    favour lucky newcomers over long-tested teams; with equal episodes it ranks as the raw rate."""
    wins, episodes = np.asarray(wins, float), np.asarray(episodes, float)
    rates = (wins + 0.5) / (episodes + 1.0)
    m = float(np.clip(wins.sum() / max(episodes.sum(), 1.0), 1e-3, 1 - 1e-3))
    noise = float(np.mean(rates * (1 - rates) / np.maximum(episodes, 1.0)))
    spread = float(np.var(rates)) - noise
    kappa = m * (1 - m) / spread - 1.0 if spread > 1e-9 else 1e6
    kappa = float(np.clip(kappa, 1.0, 1e6))
    return (wins + kappa * m) / (episodes + kappa)


def select(evaluator: Evaluator, key, pop: Chromosome, wins: np.ndarray, episodes: np.ndarray, top: int,
           val_episodes: int) -> tuple[np.ndarray, dict]:
    """Choose a method's best and top `top` on training and validation episodes (never the held-out ones).

    The shortlist (the 2*top+2 best by empirical-Bayes training rate) is raced on
    validation episodes shared by every method: pass t (t = 0, 1, 2) plays
    `val_episodes` episodes of fold_in(key, t) with the leading half of the
    survivors (all of the shortlist, then ceil(1/2), then ceil(1/4), at least
    `top` and 2), ranked after each pass on their validation wins alone (ties in
    training order). The training rates only shortlist: a candidate got onto the
    shortlist because its training rate was high, so that rate is biased upward
    (more so the more candidates a method has), while the validation episodes are
    fresh and the same for every candidate, so the race compares them paired and
    unbiased. Returns indices into `pop`, best first, and what the selection saw."""
    wins, episodes = np.asarray(wins, float), np.asarray(episodes, float)
    order = np.argsort(-shrunk_rates(wins, episodes), kind="stable")
    short = order[: shortlist_size(top)]
    w, e = np.zeros(len(short)), np.zeros(len(short))
    alive = np.arange(len(short))
    spent = 0
    sizes = race_sizes(len(short), top)
    for t in range(VALIDATION_PASSES):
        w[alive] += evaluator.wins(jax.random.fold_in(key, t), take(pop, jnp.asarray(short[alive])), val_episodes)
        e[alive] += val_episodes
        spent += len(alive) * val_episodes
        alive = alive[np.argsort(-w[alive], kind="stable")][: sizes[t + 1]]
    rate = w / np.maximum(e, 1.0)
    survivors = set(alive.tolist())
    rest = [int(i) for i in np.lexsort((np.arange(len(short)), -rate, -e)) if int(i) not in survivors]
    ranked = np.array(alive.tolist() + rest, np.int64)
    final = short[ranked][:top]
    info = {"shortlist": int(len(short)), "validation_episodes": int(spent), "candidates": int(len(wins)),
            "chosen_estimate": float(rate[ranked[0]]), "chosen_episodes": int(e[ranked[0]]),
            "chosen_training": [int(wins[short[ranked[0]]]), int(episodes[short[ranked[0]]])]}
    return final, info


def race_sizes(n: int, top: int) -> list[int]:
    """How many of a shortlist of n play each validation pass, then how many survive the last:
    all n, then the leading half, quarter, ... of the shortlist, never fewer than `top` and 2."""
    sizes = [n]
    for t in range(1, VALIDATION_PASSES + 1):
        sizes.append(min(sizes[-1], max(top, 2, math.ceil(n / 2 ** t))))
    return sizes


def validation_budget(top: int, val_episodes: int) -> int:
    """Validation episodes select() spends on a shortlist (when the method has that many candidates)."""
    return sum(race_sizes(shortlist_size(top), top)[:VALIDATION_PASSES]) * val_episodes


def heldout(evaluator: Evaluator, key, pop: Chromosome, chosen: np.ndarray, n_eps: int) -> tuple[dict, np.ndarray]:
    """The chosen chromosomes (best first) on the held-out episodes: statistics and the (top, n) outcomes."""
    out = evaluator.outcomes(key, take(pop, jnp.asarray(chosen)), n_eps)
    wins = out.sum(axis=1)
    lo, hi = wilson(float(wins[0]), n_eps)
    tlo, thi = wilson(float(wins.sum()), n_eps * len(chosen))
    stats = {"best": float(wins[0] / n_eps), "best_ci95": [lo, hi], "best_wins": int(wins[0]),
             "top10_mean": float(wins.mean() / n_eps), "top10_ci95": [tlo, thi], "episodes": n_eps, "n_top": int(len(chosen)),
             "best_heuristics": [int(h) for h in np.asarray(pop.hid[int(chosen[0])])],
             "top_heuristics": [[int(h) for h in np.asarray(pop.hid[int(i)])] for i in chosen]}
    return stats, out


def paired_interval(a: np.ndarray, b: np.ndarray, resamples: int, seed: int) -> dict:
    """Mean of a - b over paired episodes, with a 95% paired bootstrap interval (resampling episodes)."""
    d = np.asarray(a, float) - np.asarray(b, float)
    rng = np.random.default_rng(seed)
    means = np.empty(resamples)
    for s0 in range(0, resamples, 250):  # bounded memory
        idx = rng.integers(0, len(d), (min(250, resamples - s0), len(d)))
        means[s0 : s0 + len(idx)] = d[idx].mean(axis=1)
    lo, hi = np.quantile(means, [0.025, 0.975])
    verdict = ">" if lo > 0 else "<" if hi < 0 else "≈"
    return {"diff": float(d.mean()), "ci95": [float(lo), float(hi)], "verdict": verdict}


def compare(outcomes: dict[str, np.ndarray], resamples: int, seed: int) -> dict:
    """Every pair of COMPARISONS on the same held-out episodes, for the best and the top-10% mean."""
    res = {}
    for i, (a, b) in enumerate(COMPARISONS):
        if a in outcomes and b in outcomes:
            res[f"{a}-{b}"] = {
                "best": paired_interval(outcomes[a][0], outcomes[b][0], resamples, seed * 1000 + 2 * i),
                "top10": paired_interval(outcomes[a].mean(axis=0), outcomes[b].mean(axis=0), resamples, seed * 1000 + 2 * i + 1)}
    return res


def ordering_holds(comparisons: dict) -> bool:
    """Stage 4 >= Stage 3 > GA baseline >= random, on both statistics: '>=' means
    the interval on the difference does not lie below 0, '>' that it lies above 0."""
    ok = True
    for stat in ("best", "top10"):
        ok &= comparisons["stage4-stage3"][stat]["verdict"] != "<"
        ok &= comparisons["stage3-ga"][stat]["verdict"] == ">"
        ok &= comparisons["ga-random"][stat]["verdict"] != "<"
    return bool(ok)


# ---------------------------------------------------------------- budgets


def stage1_episodes(cfg: RunConfig) -> int:
    """Simulated episodes of the whole Stage 1 (every cell): the GA, the library
    re-evaluation, the held-out P(r, b) and the Figure 3 statistics."""
    return len(cells(cfg)) * cell_episodes(cfg)


def matched_generations(cfg: RunConfig) -> int:
    pc = cfg.pipeline
    return max(1, (pc.rounds * pc.population * pc.episodes) // (pc.baseline_population * pc.episodes))


# ---------------------------------------------------------------- one scenario


def _scenario_keys(seed: int, reds: int, blues: int):
    base = jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), 1_000_000 + reds), blues)
    k_rounds, k_heldout, k_random, k_flat, k_val, k_ga = jax.random.split(base, 6)
    return {"rounds": k_rounds, "heldout": k_heldout, "random": k_random, "matched": k_flat, "validation": k_val, "ga": k_ga}


def run_scenario(cfg: RunConfig, table, evaluator: Evaluator, libs_stage1: dict, p_heldout: np.ndarray, reds: int,
                 blues: int, out: Path, progress=None, baselines: bool = True) -> dict:
    """Stages 2-4 and (with `baselines`) the baselines on one scenario, resumable; the result dict."""
    pc = cfg.pipeline
    done = out / "result.json"
    digest = cfg.scenario_digest()
    if done.exists():
        res = read_json(done)
        if isinstance(res, dict) and res.get("config") == digest:
            return res
        raise StorageError(f"{done}: made with another config; delete it or use another --out")
    keys = _scenario_keys(cfg.seed, reds, blues)
    libs = {c: lib.fresh() for c, lib in libs_stage1.items()}
    k_max = min(pc.k, max(r for r, _ in libs))
    b_max = max(b for _, b in libs)
    p_dp = np.full((k_max, b_max), np.nan)  # a cell with no library (not measured): left out of the DP
    rows, cols = min(k_max, p_heldout.shape[0]), min(b_max, p_heldout.shape[1])
    p_dp[:rows, :cols] = p_heldout[:rows, :cols]
    p_dp = dp.mask_unmeasured(p_dp, [[(r, b) in libs for b in range(1, b_max + 1)] for r in range(1, k_max + 1)])
    n_groups_max = reds  # the most groups any allocation can have
    t0 = time.perf_counter()
    state = _load_rounds(out / "rounds.npz", digest, libs)
    pool: dict[bytes, Candidate] = state["pool"]
    rounds_log = state["log"]
    allocs0 = dp.solve(p_dp, reds, blues, k=k_max, b_max=b_max, top=pc.allocations)
    ga_params = ga.GAParams(mutation=cfg.ga.mutation, n_heuristics=len(table.names), n_warehouses=len(cfg.sim.warehouses))
    for rnd in range(state["rounds_done"], pc.rounds):
        rng = np.random.default_rng([cfg.seed, reds, blues, rnd])
        if rnd > 0 and pc.dp_input == "refined":
            allocs = dp.solve(cell_table(libs, k_max, b_max, base=p_dp), reds, blues, k=k_max, b_max=b_max, top=pc.allocations)
        else:
            allocs = allocs0
        n_elite = int(ELITE_FRACTION * pc.population) if rnd > 0 else 0
        cands = list(pool.values())
        est = shrunk_rates([c.wins for c in cands], [c.episodes for c in cands]) if cands else []
        elites = [cands[i] for i in np.argsort(-np.asarray(est), kind="stable")[:n_elite]]
        members = [(e.arrays, e.used) for e in elites]  # elites are re-evaluated
        n_fresh = pc.population - len(elites)
        local = rnd > 0 and pc.proposal in ("swap", "mutate", "model") and pc.sampling == "sub" and elites
        n_swap = (n_fresh // 3 if pc.proposal == "mutate" else n_fresh // 2) if local else 0
        n_mut = n_fresh // 3 if local and pc.proposal == "mutate" else 0
        model = fit_members(cands, libs) if local and pc.proposal == "model" else None
        for i in range(n_swap):
            members.append(swap_one_group(rng, elites[i % len(elites)], libs))
        for i in range(n_mut):
            members.append(mutate_one_group(rng, elites[i % len(elites)], ga_params))
        for i in range(n_fresh - n_swap - n_mut):
            if model is not None:
                members.append(model_sample(rng, allocs[i % len(allocs)], libs, n_groups_max, model))
            else:
                members.append(assemble(rng, allocs[i % len(allocs)], libs, n_groups_max, pc.sampling))
        pop = stack_arrays([m[0] for m in members], reds)
        wins = evaluator.wins(jax.random.fold_in(keys["rounds"], rnd), pop, pc.episodes)
        rates = wins / pc.episodes
        n_groups = [int(np.sum(np.asarray(a["group_sizes"]) > 0)) for a, _ in members]
        updates = refine(libs, [u for _, u in members], n_groups, wins, pc.episodes, pc.prior_k, pc.attribution,
                         pc.refinement, pc.count)
        for (arrays, used), w in zip(members, wins):
            c = pool.setdefault(signature(arrays), Candidate(arrays, used, first_round=rnd))
            c.wins += int(w)
            c.episodes += pc.episodes
            if rnd == 0:
                c.wins0 += int(w)
                c.episodes0 += pc.episodes
        rounds_log.append({
            "round": rnd, "best": float(rates.max()), "top10": float(np.sort(rates)[::-1][: n_top(len(rates))].mean()),
            "mean": float(rates.mean()), "episodes": (rnd + 1) * pc.population * pc.episodes,
            "allocations": [{"value": a.value, "groups": [list(g) for g in a.groups]} for a in allocs],
            "updated_members": len(updates), "swaps": n_swap, "mutants": n_mut, "distinct_so_far": len(pool),
        })
        _save_rounds(out / "rounds.npz", pool, libs, rounds_log, rnd + 1, digest)
        if progress:
            progress("round", reds=reds, blues=blues, round=rnd, rounds=pc.rounds, best=float(rates.max()))
    if progress:
        progress("baselines", reds=reds, blues=blues)
    populations = _baselines(cfg, table, evaluator, reds, blues, out, keys) if baselines else {"curves": {}}
    cands = list(pool.values())
    s3 = [c for c in cands if c.first_round == 0]
    populations["stage3"] = (stack_arrays([c.arrays for c in s3], reds), np.array([c.wins0 for c in s3]),
                             np.array([c.episodes0 for c in s3]), pc.population)
    populations["stage4"] = (stack_arrays([c.arrays for c in cands], reds), np.array([c.wins for c in cands]),
                             np.array([c.episodes for c in cands]), pc.population)
    results, outcomes, chosen = {}, {}, {}
    methods = [m for m in METHODS if m in populations]
    for name in methods:
        pop, w, e, size = populations[name]
        top = n_top(size)
        idx, sel = select(evaluator, keys["validation"], pop, w, e, top, pc.validation_episodes)
        results[name], outcomes[name] = heldout(evaluator, keys["heldout"], pop, idx, pc.heldout_episodes)
        results[name]["selection"] = sel
        chosen[name] = (pop, idx)
    budget = _budgets(cfg, populations)
    for name in methods:
        results[name]["budget_episodes"] = budget[name]
    comparisons = compare(outcomes, pc.bootstrap, cfg.seed)
    res = {
        "reds": reds, "blues": blues, "config": digest, "budget_episodes": budget,
        "rounds": rounds_log, "ga_curve": populations["curves"].get("ga", []),
        "flat_ga_curve": populations["curves"].get("ga_matched", []),
        "methods": results, "comparisons": comparisons, "ordering_holds": ordering_holds(comparisons) if baselines else None,
        "estimates": {f"{r}x{b}": {"w": lib.w.round(4).tolist(), "n": lib.n.tolist()} for (r, b), lib in libs.items()},
        "seconds": time.perf_counter() - t0,
    }
    pop, idx = chosen["stage4"]
    best = {f: np.asarray(getattr(pop, f))[int(idx[0])][None] for f in FIELDS}
    write_arrays(out / "best.npz", best, {"reds": reds, "blues": blues, "heldout_rate": results["stage4"]["best"], "config": digest})
    write_json(done, res)
    return res


def _budgets(cfg: RunConfig, populations: dict) -> dict:
    """Simulated episodes each method spent on this scenario (Stage 1's are counted once for the grid)."""
    pc, g = cfg.pipeline, cfg.ga
    val = lambda size: validation_budget(n_top(size), pc.validation_episodes)  # noqa: E731
    return {
        "random": pc.baseline_population * pc.episodes + val(pc.baseline_population),
        "ga": g.population * g.generations * g.episodes + val(g.population),
        "ga_matched": pc.baseline_population * matched_generations(cfg) * pc.episodes + val(pc.baseline_population),
        "stage3": pc.population * pc.episodes + val(pc.population),
        "stage4": pc.rounds * pc.population * pc.episodes + val(pc.population),
    }


def _load_rounds(path: Path, digest: str, libs: dict) -> dict:
    if not path.exists():
        return {"pool": {}, "log": [], "rounds_done": 0}
    arrays, meta = read_arrays(path)
    if meta.get("config") != digest:
        raise StorageError(f"{path}: made with another config; delete it or use another --out")
    try:
        for key, vals in meta["estimates"].items():
            r, b = (int(x) for x in key.split("x"))
            for f in ("w", "n", "s"):
                getattr(libs[(r, b)], f)[:] = np.asarray(vals[f], float)
        pool = {}
        for i in range(arrays["hid"].shape[0] if "hid" in arrays else 0):
            a = {f: arrays[f][i] for f in FIELDS}
            pool[signature(a)] = Candidate(a, [tuple(u) for u in meta["used"][i]], int(arrays["wins"][i]),
                                           int(arrays["episodes"][i]), int(arrays["first_round"][i]),
                                           int(arrays["wins0"][i]), int(arrays["episodes0"][i]))
        return {"pool": pool, "log": list(meta["log"]), "rounds_done": int(meta["rounds_done"])}
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise StorageError(f"{path}: corrupt round checkpoint ({exc}); delete it to redo the rounds") from None


def _save_rounds(path, pool: dict, libs, log, rounds_done, digest):
    cands = list(pool.values())
    arrays = {f: np.stack([c.arrays[f] for c in cands]) for f in FIELDS}
    for f in ("wins", "episodes", "first_round", "wins0", "episodes0"):
        arrays[f] = np.array([getattr(c, f) for c in cands], np.int64)
    meta = {"config": digest, "rounds_done": rounds_done, "log": log, "used": [[list(u) for u in c.used] for c in cands],
            "estimates": {f"{r}x{b}": {"w": lib.w.tolist(), "n": lib.n.tolist(), "s": lib.s.tolist()}
                          for (r, b), lib in libs.items()}}
    write_arrays(path, arrays, meta)


def _baselines(cfg, table, evaluator, reds, blues, out, keys) -> dict:
    """The random population and the two GAs on the large scenario: (population, wins, episodes, size) each."""
    pc = cfg.pipeline
    n_wh = len(cfg.sim.warehouses)
    rand = random_population(keys["random"], pc.baseline_population, blues, reds, len(table.names), table.n_int, table.n_float, n_wh)
    rand = _with_groups(rand, reds)
    rwins = evaluator.wins(jax.random.fold_in(keys["random"], 1), rand, pc.episodes)
    res = {"random": (rand, rwins, np.full(len(rwins), pc.episodes), pc.baseline_population), "curves": {}}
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
        res[name] = (state.population, np.rint(fit * gcfg.episodes), np.full(len(fit), gcfg.episodes), gcfg.population)
        res["curves"][name] = curve
    return res


def _with_groups(pop: Chromosome, reds: int) -> Chromosome:
    """A flat team padded to the scenario's group axis: one squad holding every red."""
    p = pop.hid.shape[0]
    sizes = jnp.zeros((p, reds), jnp.int32).at[:, 0].set(reds)
    return Chromosome(pop.hid, pop.warehouse, pop.igenes, pop.fgenes, pop.squad, sizes, n_reds=reds)


def run_pipeline(cfg: RunConfig, table, red_table, run_dir: Path, progress=None) -> dict:
    from hdsl.runtime.sim import Tables

    tables = Tables(table, red_table)
    pc = cfg.pipeline
    pop = max(pc.population, pc.baseline_population, cfg.ga.population)
    items = min(cfg.stage1.chunk, pop * max(pc.episodes, cfg.ga.episodes))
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
            evaluator = Evaluator(tables, cfg.sim, pop=pop, items=items, slots=items)
            out[(reds, ratio)] = run_scenario(cfg, table, evaluator, libs, p_heldout, reds, blues,
                                              run_dir / "pipeline" / f"R{reds}_B{blues}", progress)
    return out


__all__ = ["COMPARISONS", "Candidate", "Library", "METHODS", "assemble", "cell_table", "compare", "heldout", "load_libraries",
           "load_ptable", "n_top", "ordering_holds", "paired_interval", "refine", "run_pipeline", "run_scenario",
           "scenario_blues", "select", "stage1_episodes", "swap_one_group", "mutate_one_group"]
