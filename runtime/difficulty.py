"""The difficulty curve: how hard a scenario is as the swarm grows, at fixed B/R.

For every R in `reds` and every ratio in `ratios` (B = round(R * ratio) blues)
it measures, on the same episodes:

* a uniformly random population (`random_population`: every blue in one
  sub-team holding every red) -- its mean win rate, and the mean of its top 10%
  and its best member, both chosen on the first half of the episodes (the
  selection half) and reported on the other half (the held-out half);
* every program of the blue table as a homogeneous team at its declared
  defaults (`homogeneous_team`: blue i at warehouse i mod W).

A scenario that tests the paper's claim gets no easier as R grows: the curves
are non-increasing in R within their intervals (`check_monotone`). Each row
also carries the reds killed per blue lost and the mean episode length.

One compiled program per R: the teams of every ratio are padded to the largest
B (a padded blue has squad -1: absent from launch), so the whole curve costs
len(reds) compilations.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from hdsl.runtime.chromosome import homogeneous_team, random_population, stack
from hdsl.runtime.config import SimConfig
from hdsl.runtime.sim import CPU_POOL_SLOTS, Tables, episode_keys, evaluate_items
from hdsl.runtime.stage1 import wilson

DEFAULT_REDS = (5, 10, 20, 30, 50, 100)
DEFAULT_RATIOS = (1.0, 1.3, 1.5)
RANDOM_POLICIES = ("random mean", "random top-10%", "random best")


@dataclass(frozen=True)
class Row:
    """One point of the curve: a policy's win rate at R reds and B blues."""

    reds: int
    blues: int
    ratio: float
    policy: str  # "random mean", "random top-10%", "random best", or a heuristic's name
    win: float
    lo: float  # 95% interval
    hi: float
    episodes: int  # episodes behind `win` (per team)
    kills_per_loss: float  # reds killed by blues per blue lost (every team of the policy pooled)
    steps: float  # mean episode length, in steps

    @classmethod
    def from_dict(cls, d: dict) -> "Row":
        """The inverse of as_dict."""
        d = dict(d)
        if d.get("kills_per_loss") is None:
            d["kills_per_loss"] = math.inf
        return cls(**d)

    def as_dict(self) -> dict:
        """JSON-ready: kills_per_loss is None where no blue was lost (an infinite ratio)."""
        d = asdict(self)
        if math.isinf(d["kills_per_loss"]):
            d["kills_per_loss"] = None
        return d


def scenario_blues(reds: int, ratio: float) -> int:
    return int(round(reds * ratio))


def _bootstrap_mean(wins: np.ndarray, resamples: int, rng: np.random.Generator) -> tuple[float, float]:
    """A 95% interval for the mean of a (teams, episodes) 0/1 matrix: teams and
    episodes resampled independently (the episodes are shared, so both vary), and
    never narrower than the Wilson interval of the pooled count."""
    p, e = wins.shape
    stats = np.empty(resamples)
    for i in range(resamples):
        rows = rng.integers(0, p, p)
        cols = rng.integers(0, e, e)
        stats[i] = wins[np.ix_(rows, cols)].mean()
    lo, hi = np.quantile(stats, [0.025, 0.975])
    wlo, whi = wilson(float(wins.sum()), float(wins.size))
    return float(min(lo, wlo)), float(max(hi, whi))


def _kills_per_loss(kills: np.ndarray, lost: np.ndarray) -> float:
    total_lost = float(lost.sum())
    return float(kills.sum()) / total_lost if total_lost > 0 else math.inf


def _pad(chrom, n_blues: int):
    """A population of B blues padded to n_blues: the extra blues are absent (squad -1)."""
    extra = n_blues - chrom.hid.shape[-1]
    if extra == 0:
        return chrom

    def pad(x, value):
        width = [(0, 0)] * x.ndim
        width[1] = (0, extra)
        return jnp.pad(x, width, constant_values=value)

    return chrom.__class__(pad(chrom.hid, 0), pad(chrom.warehouse, 0), pad(chrom.igenes, 0), pad(chrom.fgenes, 0.5),
                           pad(chrom.squad, -1), chrom.group_sizes, chrom.n_reds)


def _evaluate(key, population, episodes: int, tables: Tables, config: SimConfig):
    """Every member on the same `episodes` episodes (keys as evaluate_population's), as
    NumPy outcomes (P, E). Through evaluate_items, which takes padded teams as they are."""
    p = int(population.hid.shape[0])
    keys = episode_keys(key, episodes)
    work = np.arange(p * episodes)
    out = evaluate_items(keys[work % episodes], jnp.asarray(work // episodes, jnp.int32), population, tables, config,
                         slots=CPU_POOL_SLOTS)
    return jax.tree_util.tree_map(lambda x: np.asarray(x).reshape((p, episodes) + x.shape[1:]), out)


def difficulty_curve(blue, red, config: SimConfig | None = None, *, reds: Sequence[int] = DEFAULT_REDS,
                     ratios: Sequence[float] = DEFAULT_RATIOS, population: int = 48, episodes: int = 48,
                     seed: int = 0, resamples: int = 400, programs: Sequence[str] | None = None,
                     progress=None) -> list[Row]:
    """The curve's rows, R-major then ratio then policy (random first, then the
    table's programs in table order). `blue`, `red`: compiled defender and
    attacker tables. Every team of a cell faces the same `episodes` episodes;
    the random population's top-10% and best are chosen on the first half and
    reported on the second. programs: the homogeneous teams to measure, by name
    (default: every program). progress(reds=, done=, total=) after each R."""
    config = SimConfig() if config is None else config
    if episodes < 2:
        raise ValueError("episodes must be >= 2 (half to choose the random population's best, half to report it)")
    if population < 1:
        raise ValueError("population must be >= 1")
    if programs is None:
        chosen_ids = list(range(len(blue.names)))
    else:
        unknown = [p for p in programs if p not in blue.names]
        if unknown:
            raise ValueError(f"programs: no program {unknown[0]!r} in the table (it has {', '.join(blue.names)})")
        chosen_ids = [list(blue.names).index(p) for p in programs]
    names = [blue.names[k] for k in chosen_ids]
    h = len(names)
    half = episodes // 2
    rng = np.random.default_rng(seed)
    rows: list[Row] = []
    for i, r in enumerate(reds):
        sizes = [scenario_blues(r, q) for q in ratios]
        width = max(sizes)
        parts = []
        for j, b in enumerate(sizes):
            key = jax.random.fold_in(jax.random.key(seed), 1000 * r + j)
            rand = random_population(key, population, b, r, h, blue.n_int, blue.n_float, config.n_warehouses)
            parts.append(_pad(rand, width))
            if h:
                parts.append(_pad(stack([homogeneous_team(blue, k, b, r, config.n_warehouses) for k in chosen_ids]), width))
        pop = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *parts) if len(parts) > 1 else parts[0]
        out = _evaluate(jax.random.fold_in(jax.random.key(seed), r), pop, episodes, Tables(blue, red), config)
        start = 0
        for q, b in zip(ratios, sizes):
            sl = slice(start, start + population)
            hs = slice(start + population, start + population + h)
            start += population + h
            win = out.win[sl].astype(float)
            kpl = _kills_per_loss(out.reds_destroyed[sl], out.blues_lost[sl])
            steps = float(out.steps[sl].mean())
            lo, hi = _bootstrap_mean(win, resamples, rng)
            rows.append(Row(r, b, q, "random mean", float(win.mean()), lo, hi, episodes, kpl, steps))
            chosen = np.argsort(-win[:, :half].mean(axis=1), kind="stable")
            n_top = max(1, population // 10)
            top = win[chosen[:n_top], half:]
            lo, hi = _bootstrap_mean(top, resamples, rng)
            rows.append(Row(r, b, q, "random top-10%", float(top.mean()), lo, hi, episodes - half, kpl, steps))
            best = win[chosen[0], half:]
            lo, hi = wilson(float(best.sum()), float(best.size))
            rows.append(Row(r, b, q, "random best", float(best.mean()), lo, hi, episodes - half, kpl, steps))
            for k in range(h):
                w = out.win[hs][k]
                lo, hi = wilson(float(w.sum()), float(w.size))
                rows.append(Row(r, b, q, names[k], float(w.mean()), lo, hi, episodes,
                                _kills_per_loss(out.reds_destroyed[hs][k], out.blues_lost[hs][k]),
                                float(out.steps[hs][k].mean())))
        if progress is not None:
            progress(reds=r, done=i + 1, total=len(reds))
    return rows


@dataclass(frozen=True)
class Rise:
    """A policy whose win rate rises with R beyond its intervals."""

    policy: str
    ratio: float
    reds_from: int
    reds_to: int
    win_from: float
    win_to: float

    def __str__(self) -> str:
        return (f"{self.policy} at B/R {self.ratio:g}: {self.win_from:.3f} at R={self.reds_from} "
                f"-> {self.win_to:.3f} at R={self.reds_to}")


def check_monotone(rows: Sequence[Row], *, from_reds: int = 10, policies: Sequence[str] | None = None) -> list[Rise]:
    """Every rise in win rate with R (R >= from_reds, at a fixed ratio) that lies
    outside the intervals: a larger R's lower bound above a smaller R's upper
    bound. Empty: the scenario gets no easier as it grows. Compares every pair
    of R values, not only neighbours, so a slow climb over several steps counts.
    policies: default every policy but the random top-10% and best (selection
    statistics, noisier by construction)."""
    rises = []
    keep = None if policies is None else set(policies)
    by = {}
    for row in rows:
        if row.reds < from_reds:
            continue
        if keep is None and row.policy in RANDOM_POLICIES[1:]:
            continue
        if keep is not None and row.policy not in keep:
            continue
        by.setdefault((row.policy, row.ratio), []).append(row)
    for (policy, ratio), pts in by.items():
        pts.sort(key=lambda r: r.reds)
        for a in range(len(pts)):
            for b in range(a + 1, len(pts)):
                if pts[b].lo > pts[a].hi:
                    rises.append(Rise(policy, ratio, pts[a].reds, pts[b].reds, pts[a].win, pts[b].win))
    return rises


def run_curve(cfg, blue, red, folder, *, progress=None) -> tuple[list[Row], list[Rise]] | None:
    """The run config's curve (its [sim] and [difficulty] tables) for `hdslc run`'s report,
    cached in folder/curve.json with what it was measured on (the sim, the settings, the
    two tables' hashes), so a resumed run reuses it; curve.png beside it. None when
    difficulty.enabled is false."""
    import hashlib
    import json

    from hdsl.runtime.storage import StorageError, read_json, write_json

    d = cfg.difficulty
    if not d.enabled:
        return None
    key = hashlib.sha256(json.dumps({"sim": cfg.sim.model_dump(mode="json"), "difficulty": d.model_dump(mode="json"),
                                     "seed": cfg.seed, "blue": blue.hash, "red": red.hash}, sort_keys=True).encode()).hexdigest()
    path = folder / "curve.json"
    rows = None
    if path.exists():
        try:
            data = read_json(path)
            if data.get("key") == key:
                rows = [Row.from_dict(r) for r in data["rows"]]
        except (StorageError, KeyError, TypeError, AttributeError):
            rows = None  # unreadable or from other settings: measured again
    if rows is None:
        rows = difficulty_curve(blue, red, cfg.sim, reds=d.reds, ratios=d.ratios, population=d.population,
                                episodes=d.episodes, seed=cfg.seed, progress=progress)
        write_json(path, {"key": key, "rows": [r.as_dict() for r in rows]})
    rises = check_monotone(rows)
    plot_curve(rows, folder / "curve.png", title=f"difficulty curve, scenario {cfg.sim.scenario}")
    return rows, rises


def plot_curve(rows: Sequence[Row], path, *, title: str = "") -> None:
    """A PNG: one panel per B/R, win rate against R (log scale), the random
    population's mean (thick) and every homogeneous team, with 95% intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ratios = sorted({r.ratio for r in rows})
    policies = list(dict.fromkeys(r.policy for r in rows if r.policy not in RANDOM_POLICIES[1:]))
    fig, axes = plt.subplots(1, len(ratios), figsize=(4.6 * len(ratios), 4.4), sharey=True, squeeze=False)
    cmap = plt.get_cmap("tab20")
    for ax, q in zip(axes[0], ratios):
        for n, policy in enumerate(policies):
            pts = sorted((r for r in rows if r.ratio == q and r.policy == policy), key=lambda r: r.reds)
            x = [p.reds for p in pts]
            y = [p.win for p in pts]
            err = [[p.win - p.lo for p in pts], [p.hi - p.win for p in pts]]
            random = policy == "random mean"
            ax.errorbar(x, y, yerr=err, marker="o" if random else ".", lw=2.6 if random else 1.0,
                        color="black" if random else cmap(n % 20), capsize=2, label=policy, zorder=3 if random else 2)
        ax.set_xscale("log")
        xs = sorted({r.reds for r in rows})
        ax.set_xticks(xs, [str(v) for v in xs])
        ax.minorticks_off()
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("reds R (blues B = round(R x B/R))")
        ax.set_title(f"B/R = {q:g}")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("win rate (95% interval)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    ncol = max(1, min(len(labels), 2 * len(ratios)))  # two legend columns a panel fit its width
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    if title:
        fig.suptitle(title)
    fig.tight_layout(rect=(0, min(0.45, 0.035 * math.ceil(len(labels) / ncol) + 0.02), 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = ["DEFAULT_RATIOS", "DEFAULT_REDS", "RANDOM_POLICIES", "Rise", "Row", "check_monotone", "difficulty_curve",
           "plot_curve", "run_curve", "scenario_blues"]
