"""Choosing and measuring each method's chromosomes, honestly.

Each method's candidates are shortlisted on the episodes they were trained on (pooled over every
round they played, shrunk by empirical Bayes), the shortlist is raced on validation episodes
shared by every method, and its best and top-10% are chosen on the validation wins alone. Only
then are they measured on the held-out episodes (one key per scenario, the same for every
method), and the methods compared pairwise on those same episodes with paired bootstrap
intervals on the difference (COMPARISONS).
Imports: runtime/stage1.py (the Evaluator's interface, Wilson intervals), runtime/chromosome.py.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from hdsl.runtime.chromosome import Chromosome, take
from hdsl.runtime.stage1 import Evaluator, wilson

# (a, b): the pairs of methods compared on the held-out episodes, a - b. A pair's bootstrap seed is its
# position here, so new pairs go at the end (every earlier interval stays as it was).
COMPARISONS = (("stage4", "stage3"), ("stage3", "ga"), ("ga", "random"), ("stage4", "ga"), ("stage3", "ga_matched"),
               ("stage3", "random"), ("stage4", "random"))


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


def measure(evaluator: Evaluator, keys: dict, populations: dict, sizes: dict, validation_episodes: int,
            heldout_episodes: int) -> tuple[dict, dict, dict]:
    """Select and measure every method of `populations` (name -> (population, wins, episodes); `sizes`:
    its per-generation population, whose tenth is its top): each method's held-out statistics with what
    its selection saw, its (top, n) held-out outcomes, and its (population, chosen indices)."""
    results, outcomes, chosen = {}, {}, {}
    for name, (pop, w, e) in populations.items():
        idx, sel = select(evaluator, keys["validation"], pop, w, e, n_top(sizes[name]), validation_episodes)
        results[name], outcomes[name] = heldout(evaluator, keys["heldout"], pop, idx, heldout_episodes)
        results[name]["selection"] = sel
        chosen[name] = (pop, idx)
    return results, outcomes, chosen
