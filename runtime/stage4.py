"""Stage 4: the refinement rounds after Stage 3 (round 0).

Every round plays `pipeline.population` chromosomes on `pipeline.episodes` fresh episodes:
the fittest ELITE_FRACTION of the distinct chromosomes played so far (ranked by empirical-Bayes
rate; re-evaluated, so their evidence accumulates) and as many new ones as the proposal makes.
The round's wins then refine every library member's estimate from its Stage 1 estimate w1:

    w = K/(n+K) * w1 + n/(n+K) * w_obs,

n its full-scenario evidence over every round so far and w_obs the win rate credited to it
(the paper; `refine` has the variants). The refined w are the next round's sampling weights.

The driver is `Refiner`, ask/tell like the Stage 1 GA (runtime/ga.py): `ask(rng, state)` gives
a round's members, `tell(state, members, wins)` folds their wins into the state. The refinement
settings (`pipeline.refinement`, `attribution`, `count`, `prior_k`) are the Refiner's. The new
chromosomes come from a `Proposal`, a class registered by name in PROPOSALS (`@register`), and
chosen by `pipeline.proposal`; a proposal has the same two methods, `ask(rng, state) -> members`
(`state.n_new` of them) and `tell(state, members, wins) -> state`. The built-in ones:

- "sample" (the paper): fresh Stage 3 samples from the refined weights;
- "swap": half elites with one group's sub-chromosome replaced, half fresh samples;
- "mutate": a third swaps, a third elites with one group's genes mutated as the GA mutates, a third fresh;
- "model" (the default): half swaps, half fresh chromosomes whose members are chosen by Thompson
  sampling from `MemberModel`, an additive model of member effects fitted to every team played.

A proposal that edits elites makes fresh samples instead when there is no elite or the assembly
samples single genes (`pipeline.sampling = "gene"`): `state.editable` says whether it may.
Imports: runtime/stage3.py (assembly), runtime/selection.py (the empirical-Bayes rates that rank
elites), runtime/chromosome.py's gene domain, runtime/ga.py's operator settings.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hdsl.runtime import dp
from hdsl.runtime.chromosome import INT_GENE_SPAN
from hdsl.runtime.ga import GAParams
from hdsl.runtime.selection import n_top, shrunk_rates
from hdsl.runtime.stage3 import Member, assemble, signature, stack_arrays

ELITE_FRACTION = 0.2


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


@dataclass
class Stage4State:
    """What the rounds carry (rounds.npz stores the first four) and this round's view for the proposal."""

    libs: dict  # (r, b) -> Library, refined in place
    pool: dict = field(default_factory=dict)  # signature -> Candidate: every distinct chromosome played
    log: list = field(default_factory=list)  # one dict per round played
    rounds_done: int = 0
    reds: int = 0  # the scenario's reds, also its group axis (no allocation has more groups)
    sampling: str = "sub"  # pipeline.sampling: how fresh chromosomes are assembled
    ga: GAParams = field(default_factory=GAParams)  # the mutation operator's settings and gene domains
    allocations: list = field(default_factory=list)  # this round's DP allocations
    elites: list = field(default_factory=list)  # this round's elites (Candidates)
    n_new: int = 0  # how many new chromosomes the proposal makes this round

    @property
    def editable(self) -> bool:
        """Whether a proposal may edit elites' groups: there are elites and groups are whole sub-chromosomes."""
        return bool(self.elites) and self.sampling == "sub"


# ---------------------------------------------------------------- the refinement


CREDIT = {  # pipeline.attribution: the credit of one unit of evidence, from the team's win rate and its groups G
    "full": lambda rate, groups: rate,  # the paper: the whole team's rate
    "share": lambda rate, groups: rate ** (1.0 / max(1, groups)),  # a per-group probability
}


def _accumulate(lib, j, credit_sum, n, prior_k):
    lib.n[j] += n
    lib.s[j] += credit_sum
    lib.w[j] = prior_k / (lib.n[j] + prior_k) * lib.prior[j] + lib.n[j] / (lib.n[j] + prior_k) * (lib.s[j] / lib.n[j])


def _per_round(lib, j, credit_sum, n, prior_k):
    lib.w[j] = prior_k / (n + prior_k) * lib.w[j] + n / (n + prior_k) * (credit_sum / n)
    lib.n[j] += n
    lib.s[j] += credit_sum


UPDATE = {"accumulate": _accumulate, "per_round": _per_round}  # pipeline.refinement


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
    credit_of, update = CREDIT[attribution], UPDATE[refinement]
    for used, g, w in zip(used_per_chrom, n_groups, wins):
        credit = credit_of(float(w) / episodes, g)
        for member in set(used):
            if member[2] < 0:  # a mutated group: not a library member
                continue
            a = acc.setdefault(member, [0.0, 0.0])
            a[0] += credit * unit
            a[1] += unit
    for (r, b, j), (credit_sum, n) in acc.items():
        update(libs[(r, b)], j, credit_sum, n, prior_k)
    return {f"{r}x{b}#{j}": v[1] for (r, b, j), v in acc.items()}


# ---------------------------------------------------------------- operators on an elite's groups


def swap_one_group(rng: np.random.Generator, parent: Candidate, libs: dict, n_groups_max: int = 0):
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


def mutate_one_group(rng: np.random.Generator, parent: Candidate, params) -> tuple[dict, list]:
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


# ---------------------------------------------------------------- an additive model of the members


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


def fit_members(cands: list[Candidate], libs: dict) -> MemberModel:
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


# ---------------------------------------------------------------- proposals


PROPOSALS: dict[str, type] = {}


def register(name: str):
    """Class decorator: make a Proposal class available as `pipeline.proposal = name`."""
    def add(cls):
        if name in PROPOSALS and PROPOSALS[name] is not cls:
            raise ValueError(f"a Stage 4 proposal named {name!r} is registered already ({PROPOSALS[name].__qualname__})")
        cls.name = name
        PROPOSALS[name] = cls
        return cls
    return add


class Proposal:
    """Stage 4's new chromosomes. ask(rng, state) -> state.n_new Members (all draws from rng);
    tell(state, members, wins) -> state, called after the round's members (elites first) are played:
    what the proposal keeps from a round. The built-in proposals read the pool and the refined
    libraries afresh each round, so they keep nothing there."""

    name = ""

    def ask(self, rng: np.random.Generator, state: Stage4State) -> list[Member]:
        raise NotImplementedError(f"{type(self).__qualname__} must define ask(rng, state)")

    def tell(self, state: Stage4State, members: list[Member], wins: np.ndarray) -> Stage4State:
        return state


def fresh(rng: np.random.Generator, state: Stage4State, n: int) -> list[Member]:
    """n Stage 3 samples from the refined weights, the i-th from allocation i mod M."""
    return [Member(*assemble(rng, state.allocations[i % len(state.allocations)], state.libs, state.reds,
                             state.sampling)) for i in range(n)]


def swaps(rng: np.random.Generator, state: Stage4State, n: int) -> list[Member]:
    """n elites (cycling through them) with one group swapped for another member of its cell."""
    return [Member(*swap_one_group(rng, state.elites[i % len(state.elites)], state.libs), "swap") for i in range(n)]


def mutants(rng: np.random.Generator, state: Stage4State, n: int) -> list[Member]:
    """n elites (cycling through them) with one group's genes mutated."""
    return [Member(*mutate_one_group(rng, state.elites[i % len(state.elites)], state.ga), "mutant") for i in range(n)]


@register("sample")
class Sample(Proposal):
    """The paper: every new chromosome a fresh sample from the refined weights."""

    def ask(self, rng, state):
        return fresh(rng, state, state.n_new)


@register("swap")
class Swap(Proposal):
    """Half swaps of the elites, half fresh samples."""

    def ask(self, rng, state):
        n = state.n_new // 2 if state.editable else 0
        return swaps(rng, state, n) + fresh(rng, state, state.n_new - n)


@register("mutate")
class Mutate(Proposal):
    """A third swaps, a third mutants of the elites, the rest fresh samples."""

    def ask(self, rng, state):
        n = state.n_new // 3 if state.editable else 0
        return swaps(rng, state, n) + mutants(rng, state, n) + fresh(rng, state, state.n_new - 2 * n)


@register("model")
class Model(Proposal):
    """Half swaps of the elites, half chromosomes whose members are Thompson samples from the member model
    fitted to every chromosome played so far."""

    def ask(self, rng, state):
        if not state.editable:
            return fresh(rng, state, state.n_new)
        n = state.n_new // 2
        model = fit_members(list(state.pool.values()), state.libs)
        allocs = state.allocations
        return swaps(rng, state, n) + [Member(*model_sample(rng, allocs[i % len(allocs)], state.libs, state.reds,
                                                            model), "model") for i in range(state.n_new - n)]


# ---------------------------------------------------------------- the rounds


@dataclass(frozen=True)
class Refiner:
    """Stage 4's ask/tell over a Stage4State; its fields are the pipeline's refinement settings."""

    proposal: Proposal
    population: int  # chromosomes per round
    episodes: int  # episodes per chromosome per round
    prior_k: float = 200.0
    attribution: str = "full"
    refinement: str = "accumulate"
    count: str = "episodes"

    @classmethod
    def from_config(cls, pc) -> "Refiner":
        """The Refiner of a PipelineConfig (runtime/runconfig.py)."""
        return cls(PROPOSALS[pc.proposal](), pc.population, pc.episodes, pc.prior_k, pc.attribution, pc.refinement, pc.count)

    def ask(self, rng: np.random.Generator, state: Stage4State) -> list[Member]:
        """A Stage 4 round's members: the elites, then the proposal's new chromosomes. Needs state.allocations
        (the round's, from Stage 2); sets state.elites and state.n_new, the proposal's view of the round."""
        cands = list(state.pool.values())
        est = shrunk_rates([c.wins for c in cands], [c.episodes for c in cands]) if cands else []
        n_elite = int(ELITE_FRACTION * self.population)
        state.elites = [cands[i] for i in np.argsort(-np.asarray(est), kind="stable")[:n_elite]]
        state.n_new = self.population - len(state.elites)
        return [Member(e.arrays, e.used, "elite") for e in state.elites] + self.proposal.ask(rng, state)

    def tell(self, state: Stage4State, members: list[Member], wins: np.ndarray) -> Stage4State:
        """Fold a round's wins (Stage 3's round 0 or a Stage 4 round) into the estimates, the pool and the log."""
        rnd = state.rounds_done
        rates = wins / self.episodes
        n_groups = [int(np.sum(np.asarray(m.arrays["group_sizes"]) > 0)) for m in members]
        updates = refine(state.libs, [m.used for m in members], n_groups, wins, self.episodes, self.prior_k,
                         self.attribution, self.refinement, self.count)
        for m, w in zip(members, wins):
            c = state.pool.setdefault(signature(m.arrays), Candidate(m.arrays, m.used, first_round=rnd))
            c.wins += int(w)
            c.episodes += self.episodes
            if rnd == 0:
                c.wins0 += int(w)
                c.episodes0 += self.episodes
        kinds = [m.kind for m in members]
        state.log.append({
            "round": rnd, "best": float(rates.max()), "top10": float(np.sort(rates)[::-1][: n_top(len(rates))].mean()),
            "mean": float(rates.mean()), "episodes": (rnd + 1) * self.population * self.episodes,
            "allocations": [{"value": a.value, "groups": [list(g) for g in a.groups]} for a in state.allocations],
            "updated_members": len(updates), "swaps": kinds.count("swap"), "mutants": kinds.count("mutant"),
            "distinct_so_far": len(state.pool),
        })
        state.rounds_done = rnd + 1
        return self.proposal.tell(state, members, wins)


def populations(state: Stage4State) -> dict[str, tuple]:
    """The candidates selection chooses among, as (population, wins, episodes): Stage 3's (round 0's
    chromosomes on round 0's evidence) and Stage 4's (every distinct chromosome on all its evidence)."""
    cands = list(state.pool.values())
    s3 = [c for c in cands if c.first_round == 0]
    return {"stage3": (stack_arrays([c.arrays for c in s3], state.reds), np.array([c.wins0 for c in s3]),
                       np.array([c.episodes0 for c in s3])),
            "stage4": (stack_arrays([c.arrays for c in cands], state.reds), np.array([c.wins for c in cands]),
                       np.array([c.episodes for c in cands]))}
