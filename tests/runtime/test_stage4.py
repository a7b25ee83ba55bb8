"""Stage 4's proposals by name: one registered from outside runtime/ runs a scenario's rounds; a rerun
rewrites a deleted best.npz. The simulator is a stand-in (a rate from the team's heuristic ids), so
these run in moments."""

import json
from types import SimpleNamespace

import jax
import numpy as np
import pytest

from hdsl.runtime.config import ConfigError
from hdsl.runtime.library import Library
from hdsl.runtime.pipeline import run_scenario
from hdsl.runtime.runconfig import load_run_config
from hdsl.runtime.stage3 import Member
from hdsl.runtime.stage4 import PROPOSALS, Proposal, register
from hdsl.runtime.storage import read_arrays

N_HEURISTICS = 10
SMALL = ["stage1.reds=[1,2]", "stage1.blues=[1,3]", "pipeline.reds=[3]", "pipeline.ratios=[1.0]", "pipeline.k=2",
         "pipeline.allocations=2", "pipeline.population=10", "pipeline.episodes=8", "pipeline.rounds=2",
         "pipeline.validation_episodes=8", "pipeline.heldout_episodes=16", "pipeline.bootstrap=100"]


class HidEvaluator:
    """A stand-in for the simulator: a team wins episode e of `key` iff u(key, e) < 0.1 + 0.08 * its mean heuristic id."""

    def outcomes(self, key, pop, n):
        rate = 0.1 + 0.08 * np.asarray(pop.hid, float).mean(axis=1)
        u = np.random.default_rng(np.asarray(jax.random.key_data(key)).tolist()).random(n)
        return u[None, :] < rate[:, None]

    def wins(self, key, pop, n):
        return self.outcomes(key, pop, n).sum(axis=1)


def _libraries():
    rng = np.random.default_rng(0)
    return {(r, b): Library(r, b, rng.integers(0, N_HEURISTICS, (4, b)).astype(np.int32), rng.integers(0, 2, (4, b)).astype(np.int32),
                            rng.integers(0, 1000, (4, b, 2)).astype(np.int32), rng.random((4, b, 3)).astype(np.float32),
                            rng.uniform(0.2, 0.8, 4))
            for r in (1, 2) for b in (1, 2, 3)}


def _scenario(out, proposal="model"):
    cfg = load_run_config("quick", overrides=[*SMALL, f"pipeline.proposal={proposal}"])
    table = SimpleNamespace(names=tuple(f"h{i}" for i in range(N_HEURISTICS)))
    p_heldout = np.array([[0.6, 0.3, 0.2], [0.8, 0.5, 0.4]])
    return run_scenario(cfg, table, HidEvaluator(), _libraries(), p_heldout, 3, 3, out, baselines=False)


class UniformGroup(Proposal):
    """A toy: each new chromosome an elite with one group's member drawn uniformly from its cell's library."""

    asked: list = []  # (round, n_new, members) per ask
    told: list = []  # (round, kinds) per tell

    def ask(self, rng, state):
        members, pairs = [], []
        for i in range(state.n_new):
            parent = state.elites[i % len(state.elites)]
            gi = int(rng.integers(len(parent.used)))
            r, b, _ = parent.used[gi]
            lib = state.libs[(r, b)]
            j = int(rng.integers(len(lib.w)))
            arrays = {f: np.array(v, copy=True) for f, v in parent.arrays.items()}
            for f in ("hid", "warehouse", "igenes", "fgenes"):
                arrays[f][arrays["squad"] == gi] = getattr(lib, f)[j]
            used = list(parent.used)
            used[gi] = (r, b, j)
            members.append(Member(arrays, used, "uniform"))
            pairs.append((parent.used, used))
        self.asked.append((state.rounds_done, state.n_new, pairs))
        return members

    def tell(self, state, members, wins):
        self.told.append((state.rounds_done - 1, [m.kind for m in members]))
        return state


@pytest.fixture
def uniform_group():
    UniformGroup.asked, UniformGroup.told = [], []
    register("uniform_group")(UniformGroup)
    yield UniformGroup
    del PROPOSALS["uniform_group"]


def test_a_proposal_registered_outside_runtime_runs_stage4_by_name(tmp_path, uniform_group):
    res = _scenario(tmp_path / "R3_B3", proposal="uniform_group")
    assert [r["round"] for r in res["rounds"]] == [0, 1]
    assert len(uniform_group.asked) == 1  # round 0 is Stage 3's assembly; round 1 asks the proposal
    rnd, n_new, pairs = uniform_group.asked[0]
    assert rnd == 1 and n_new == 8 and len(pairs) == 8
    for parent_used, child_used in pairs:  # one group at the most changed, within its cell
        assert sum(p != c for p, c in zip(parent_used, child_used)) <= 1
        assert [u[:2] for u in parent_used] == [u[:2] for u in child_used]
    assert uniform_group.told == [(0, ["fresh"] * 10), (1, ["elite"] * 2 + ["uniform"] * 8)]
    assert res["methods"]["stage4"]["selection"]["candidates"] == res["rounds"][1]["distinct_so_far"]


def test_the_config_names_the_registered_proposals(uniform_group):
    assert {"sample", "swap", "mutate", "model", "uniform_group"} <= set(PROPOSALS)
    assert load_run_config("quick", overrides=["pipeline.proposal=uniform_group"]).pipeline.proposal == "uniform_group"
    with pytest.raises(ConfigError, match="pipeline.proposal.*unknown Stage 4 proposal 'nope'.*uniform_group"):
        load_run_config("quick", overrides=["pipeline.proposal=nope"])


def test_a_rerun_rewrites_a_deleted_best_npz(tmp_path):
    out = tmp_path / "R3_B3"
    first = _scenario(out)
    best, meta = read_arrays(out / "best.npz")
    (out / "best.npz").unlink()
    again = _scenario(out)
    assert (out / "best.npz").exists()
    best2, meta2 = read_arrays(out / "best.npz")
    assert meta2 == meta and best2.keys() == best.keys() and all(np.array_equal(best[k], best2[k]) for k in best)
    drop = lambda r: {k: v for k, v in r.items() if k != "seconds"}  # noqa: E731
    assert drop(again) == drop(first) == drop(json.loads((out / "result.json").read_text()))
