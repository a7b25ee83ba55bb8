"""The hand-written, paper-style OO simulator (bench/paper_oo.py, benchmark (a)) is
held to the compiled heuristics and runtime/sim.py: from the same launch (sim.reset's
state and draws), the same decisions.

Two checks:
- decisions, teacher-forced: at every step of a JAX episode, the paper classes'
  intents for the JAX state (loaded into the OO agents) equal the compiled table's
  intents: the same kind, the vector within float32 rounding (the OO code is
  float64 and uses the library's sin/cos/atan2, the compiled code float32 with
  polynomial sin/cos/atan2; errors ~1e-6 relative);
- free-running trajectories: stepped on their own, the two agree on every agent's
  alive flag and position (to 1e-3) over the first 40 steps. Later they may part:
  float32 and float64 roundings grow, and a collision decided by a hair or a tie
  in a rank or an argmin then goes one way in one and the other in the other.
"""

from __future__ import annotations


import jax
import numpy as np
import pytest

from hdsl.runtime import sim
from hdsl.runtime.chromosome import Chromosome
from hdsl.runtime.config import SimConfig

from .conftest import contact_trials, jax_contacts, load_bench


@pytest.fixture(scope="module")
def paper_oo():
    return load_bench("paper_oo")


def _team(table, n_reds, n_blues, seed, squads=1):
    rng = np.random.default_rng(seed)
    hid = np.arange(n_blues) % len(table.names)  # every heuristic present
    rng.shuffle(hid)
    squad = np.arange(n_blues) % squads
    sizes = np.full(squads, n_reds // squads)
    sizes[0] += n_reds - sizes.sum()
    return Chromosome(hid.astype(np.int32), rng.integers(0, 5, n_blues).astype(np.int32),
                      rng.integers(0, 720720, (n_blues, table.n_int)).astype(np.int32),
                      rng.random((n_blues, table.n_float), dtype=np.float32), squad.astype(np.int32),
                      sizes.astype(np.int32), n_reds=n_reds)


def _load(ep, state):
    """Overwrite the OO agents' dynamic state with a JAX state's."""
    for team, src in ((ep.blues, state.blue), (ep.reds, state.red)):
        pos, heading, speed, alive = (np.asarray(getattr(src, f)) for f in ("pos", "heading", "speed", "alive"))
        for i, d in enumerate(team):
            d.x, d.y = float(pos[i, 0]), float(pos[i, 1])
            d.heading, d.speed, d.alive = float(heading[i]), float(speed[i]), bool(alive[i])
            d.update_velocity()
    ep.t = int(np.asarray(state.t))


def test_classes_follow_the_table_order(paper_oo, library):
    blue, _ = library
    assert tuple(paper_oo.HEURISTICS) == tuple(blue.names)
    for name, cls in paper_oo.HEURISTICS.items():
        cp = blue.programs[blue.index(name)]
        ints = tuple((p.name, int(p.lo.value), int(p.hi.value)) for p in cp.params if p.type == "int")
        floats = tuple((p.name, float(p.lo.value), float(p.hi.value)) for p in cp.params if p.type == "float")
        assert cls.INT_PARAMS == ints and tuple((n, lo, hi) for n, lo, hi in cls.FLOAT_PARAMS) == floats, name


# the default scenario (paper-fit) on every shape; dense-ring (contacts sampled at the end of
# each step) on the cheapest, so both collision tests are held to runtime/sim.py
@pytest.mark.parametrize("seed,shape,squads,scenario", [
    (0, (5, 11), 1, "paper-fit"), (1, (10, 15), 1, "paper-fit"), (2, (6, 11), 2, "paper-fit"), (3, (3, 4), 1, "paper-fit"),
    (3, (3, 4), 1, "dense-ring"),
])
def test_same_decisions_as_the_compiled_table(paper_oo, library, seed, shape, squads, scenario):
    blue, red = library
    tables = sim.Tables(blue, red)
    config = SimConfig(scenario=scenario)
    n_reds, n_blues = shape
    chrom = _team(blue, n_reds, n_blues, seed, squads)
    key = jax.random.key(100 + seed)
    state = sim.reset(key, chrom, tables, config)
    ep = paper_oo.Engagement(paper_oo.launch_from_state(state, chrom), config, paper_oo.table_classes(blue.names))
    keys = sim.split_episode_key(key)

    @jax.jit
    def intents_and_step(s):
        kb, kr = sim._step_keys(keys, s.t)
        bi = sim._act(blue, kb, s.blue_draws, sim.team_view(s, "blue", config), chrom.hid, chrom.igenes, chrom.fgenes)
        ri = sim._act(red, kr, s.red_draws, sim.team_view(s, "red", config), s.attackers.hid, s.attackers.igenes,
                      s.attackers.fgenes)
        return bi, ri, sim._step(keys, s, chrom, tables, config)

    compared = contacts = 0
    while not bool(state.done):
        bi, ri, nxt = intents_and_step(state)
        _load(ep, state)
        ep.step()
        # the same contacts from the same state (swept over the step on paper-fit, at its end on dense-ring)
        np.testing.assert_array_equal([d.alive for d in ep.blues], np.asarray(nxt.blue.alive), f"step {int(state.t)}")
        np.testing.assert_array_equal([d.alive for d in ep.reds], np.asarray(nxt.red.alive), f"step {int(state.t)}")
        contacts += int(np.sum(np.asarray(state.blue.alive) & ~np.asarray(nxt.blue.alive)))
        kinds = np.concatenate([np.asarray(bi.kind), np.asarray(ri.kind)])
        vecs = np.concatenate([np.asarray(bi.vec), np.asarray(ri.vec)])
        for a, got in enumerate(ep.last_intents):
            if got is None:
                continue
            assert got[0] == kinds[a], (int(state.t), a)
            np.testing.assert_allclose(got[1], vecs[a], rtol=2e-4, atol=2e-5, err_msg=f"step {int(state.t)} agent {a}")
            compared += 1
        state = nxt
    assert compared > 10 * n_blues
    print(f"{scenario} {shape}: {contacts} blues lost in contacts")


@pytest.mark.parametrize("scenario", ["paper-fit", "dense-ring"])
def test_contacts_match_jax(paper_oo, library, scenario):
    """The hand-written blue-red test (float64) against runtime/sim.py's resolve_collisions on
    random pre- and post-move positions where pairs come near: the same agents are hit
    (paper-fit: at the pair's closest approach over the step; dense-ring: at its end)."""
    blue, red = library
    config = SimConfig(scenario=scenario)
    n_blues, n_reds = 4, 5
    tr = contact_trials(config, n_blues, n_reds, 400, seed=81)
    chrom = _team(blue, n_reds, n_blues, 82)
    jb, jr, _ = jax_contacts(library, config, chrom, tr)
    ep = paper_oo.Engagement(paper_oo.launch_from_state(sim.reset(jax.random.key(83), chrom, sim.Tables(blue, red),
                                                                  config), chrom), config,
                             paper_oo.table_classes(blue.names))
    checked = 0
    for e in np.flatnonzero(tr.clear):
        for team, pos, alive in ((ep.blues, tr.b_to[e], tr.ba[e]), (ep.reds, tr.r_to[e], tr.ra[e])):
            for i, d in enumerate(team):
                d.x, d.y, d.alive = float(pos[i, 0]), float(pos[i, 1]), bool(alive[i])
        before = None if config.collision_test == "sampled" else (
            [tuple(map(float, p)) for p in tr.b_from[e]], [tuple(map(float, p)) for p in tr.r_from[e]])
        hit_b, hit_r = ep.contacts(before)
        got_b = np.array([a and i not in hit_b for i, a in enumerate(tr.ba[e])])
        got_r = np.array([a and j not in hit_r for j, a in enumerate(tr.ra[e])])
        assert np.array_equal(got_b, jb[e]) and np.array_equal(got_r, jr[e]), e
        checked += 1
    assert checked > 350


@pytest.mark.parametrize("seed,scenario", [(0, "paper-fit"), (1, "paper-fit"), (2, "paper-fit"), (0, "dense-ring")])
def test_same_trajectories_over_the_first_steps(paper_oo, library, seed, scenario):
    blue, red = library
    tables = sim.Tables(blue, red)
    config = SimConfig(scenario=scenario)
    chrom = _team(blue, 5, 11, 10 + seed)
    key = jax.random.key(200 + seed)
    state = sim.reset(key, chrom, tables, config)
    ep = paper_oo.Engagement(paper_oo.launch_from_state(state, chrom), config, paper_oo.table_classes(blue.names))
    step = jax.jit(lambda s: sim.step(key, s, chrom, tables, config))
    for t in range(40):
        state = step(state)
        ep.step()
        for team, src in ((ep.blues, state.blue), (ep.reds, state.red)):
            np.testing.assert_array_equal([d.alive for d in team], np.asarray(src.alive), err_msg=f"step {t + 1}")
            np.testing.assert_allclose([(d.x, d.y) for d in team], np.asarray(src.pos), atol=1e-3,
                                       err_msg=f"step {t + 1}")
        if bool(state.done):
            break
    assert ep.done == bool(state.done)


@pytest.mark.parametrize("scenario", ["paper-fit", "dense-ring"])
@pytest.mark.parametrize("reds,group_sizes", [(25, (25,)), (25, (3, 5)), (12, (12,))])
def test_numpy_launch_ring(paper_oo, library, scenario, reds, group_sizes):
    """The benchmark's own launch puts the reds on sim.reset's ring: [lo, hi] from the target,
    sqrt(R / red_ring_reds) times farther for a swarm of R > red_ring_reds present reds."""
    blue, _ = library
    config = SimConfig(scenario=scenario)
    chrom = _team(blue, reds, 4, 7)
    chrom = Chromosome(chrom.hid, chrom.warehouse, chrom.igenes, chrom.fgenes, chrom.squad,
                       np.asarray(group_sizes, np.int32), n_reds=reds)
    present = sum(group_sizes)
    widen = np.sqrt(max(present / config.red_ring_reds, 1.0)) if config.red_ring_reds else 1.0
    lo, hi = np.asarray(config.red_spawn_radius) * widen
    dist = []
    rng = np.random.default_rng(8)
    for _ in range(50):
        launch = paper_oo.random_launch(rng, chrom, config)
        assert launch.red_alive.sum() == present
        dist.append(np.hypot(*(launch.red_xy[launch.red_alive] - np.asarray(config.target)).T))
    dist = np.concatenate(dist)
    assert dist.min() >= lo and dist.max() <= hi
    assert dist.min() < lo + 0.02 * (hi - lo) and dist.max() > hi - 0.02 * (hi - lo)  # fills the ring


def test_numpy_launch_has_the_simulators_statistics(paper_oo, library):
    """The benchmark draws its own launches with NumPy: same distributions, so the same
    mean episode length and win rate within sampling noise as the JAX simulator.
    (On the default scenario only: 600 episodes; the launch ring of both scenarios
    is checked by test_numpy_launch_ring, the collisions step by step above.)"""
    blue, red = library
    config = SimConfig()
    chrom = _team(blue, 3, 4, 5)
    out, _, _ = paper_oo.run_episodes([chrom] * 200, config, blue.names, seed=1)
    ev = sim.evaluate_population(jax.random.key(9), jax.tree_util.tree_map(lambda x: x[None], chrom), 400,
                                 sim.Tables(blue, red), config)
    steps_oo = np.mean([o["steps"] for o in out])
    steps_jax = float(np.asarray(ev.outcomes.steps).mean())
    assert abs(steps_oo - steps_jax) < 0.1 * steps_jax
    assert abs(np.mean([o["win"] for o in out]) - float(ev.win_rate[0])) < 0.15
