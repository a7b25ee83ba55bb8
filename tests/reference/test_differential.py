"""Differential tests: the JAX simulator against two independent implementations of
the same model.

* bench/oo_sim.py: object-oriented, one episode at a time, heuristics run by the
  NumPy reference interpreter, controller / dynamics / collisions / launch
  written again in NumPy. Same keys, so the same episodes.
* bench/numpy_sim.py: vectorised NumPy with hand-written heuristics; with
  rng="jax" it takes the JAX simulator's random draws, so it too replays the
  same episodes.

Every episode is checked two ways:

1. one step from the JAX state ("teacher-forced"): load the JAX state at step t
   into the OO simulator, step once, compare with the JAX state at t + 1 (tight
   float32 tolerance; alive masks, target, kill count, done and cause exact).
   This is the model equality itself and cannot drift.
2. free-running: the OO simulator from launch to the end against the JAX
   trajectory, step by step (positions, headings, speeds, alive masks, target,
   kills: tolerance growing mildly with t), then the outcome (win, cause, end
   step, reds destroyed, blues lost) exactly.

A free run may genuinely leave the JAX trajectory where float32 rounding (NumPy's
and XLA's sin / cos differ in the last bit; XLA fuses multiply-adds) meets a
discontinuity or an ill-conditioned spot of the model: a goal dead astern right
after an exact overshoot (the controller's bang-bang turn takes the sign of a c
that is pure rounding noise), a pair at exactly the collision reach, a goal a
hair's breadth from the agent, a rank / filter tie inside a heuristic. Where it
leaves, the test runs the JAX step from the OO's own previous state: if that
agrees with the OO step (the two maps are the same; only the input differed by
rounding), the divergence is recorded with its kind and the OO simulator is
resynchronised to the JAX state; if not, the models differ and the test fails.
The summary (pytest -s) lists every resynchronisation and one-step near-tie.
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest

from hdsl.runtime import chromosome as C
from hdsl.runtime import sim
from hdsl.runtime.config import SimConfig

from .conftest import contact_trials, jax_contacts

# one-step (teacher-forced) tolerances: a single step's rounding
STEP_POS, STEP_HEADING, STEP_SPEED = 1e-5, 1e-4, 1e-6


def free_tolerance(t: int) -> tuple[float, float, float]:
    """(pos, heading, speed) tolerances of a free run at step t: float32 drift, growing mildly."""
    return 1e-4 + 2e-6 * t, 1e-3 + 2e-5 * t, 1e-5 + 1e-7 * t


# ---------------------------------------------------------------- helpers


def angle_diff(a, b):
    return np.abs(np.mod(np.asarray(a, np.float64) - np.asarray(b, np.float64) + math.pi, 2 * math.pi) - math.pi)


def at(states, t):
    return jax.tree_util.tree_map(lambda x: x[t], states)


def jax_outcome(states) -> dict:
    done = np.asarray(states.done)
    end = int(np.argmax(done)) if done.any() else len(done) - 1
    s = at(states, end)
    return dict(win=bool(s.done and s.target_alive and not s.red.alive.any()), steps=int(s.t), cause=int(s.cause),
                reds_destroyed=int(s.reds_destroyed), blues_lost=int((~s.blue.alive).sum())), end


def mismatch(a: dict, b: dict, tol) -> str | None:
    """Compare two states given as dicts of (blue|red)_(pos|heading|speed|alive); None if they agree."""
    pos, heading, speed = tol
    for side in ("blue", "red"):
        if not np.array_equal(a[f"{side}_alive"], b[f"{side}_alive"]):
            return f"{side} alive {a[side + '_alive'].astype(int)} vs {b[side + '_alive'].astype(int)}"
        e = np.abs(a[f"{side}_pos"] - b[f"{side}_pos"]).max(initial=0)
        if e > pos:
            return f"{side} pos off by {e:.3g}"
        e = angle_diff(a[f"{side}_heading"], b[f"{side}_heading"]).max(initial=0)
        if e > heading:
            return f"{side} heading off by {e:.3g}"
        e = np.abs(a[f"{side}_speed"] - b[f"{side}_speed"]).max(initial=0)
        if e > speed:
            return f"{side} speed off by {e:.3g}"
    return None


def jax_dict(s) -> dict:
    return {f"{side}_{f}": np.asarray(getattr(getattr(s, side), f)) for side in ("blue", "red")
            for f in ("pos", "heading", "speed", "alive")}


def oo_dict(snap) -> dict:
    return {f"{side}_{f}": getattr(snap, f"{side}_{f}") for side in ("blue", "red")
            for f in ("pos", "heading", "speed", "alive")}


def np_dict(row) -> dict:
    return dict(blue_pos=row["bp"], blue_heading=row["bh"], blue_speed=row["bv"], blue_alive=row["ba"],
                red_pos=row["rp"], red_heading=row["rh"], red_speed=row["rv"], red_alive=row["ra"])


def population(blue, n_reds, n_blues, n, seed, config, squad=None, group_sizes=None):
    """n random chromosomes over the whole table, every gene uniform (as C.random_population
    draws them, but from NumPy: no per-shape compile)."""
    rng = np.random.default_rng(seed)
    squad = np.zeros(n_blues, np.int32) if squad is None else np.asarray(squad, np.int32)
    sizes = np.array([n_reds], np.int32) if group_sizes is None else np.asarray(group_sizes, np.int32)
    return C.Chromosome(
        hid=rng.integers(0, len(blue.names), (n, n_blues)).astype(np.int32),
        warehouse=rng.integers(0, config.n_warehouses, (n, n_blues)).astype(np.int32),
        igenes=rng.integers(0, C.INT_GENE_SPAN, (n, n_blues, blue.n_int)).astype(np.int32),
        fgenes=rng.random((n, n_blues, blue.n_float), dtype=np.float32),
        squad=np.broadcast_to(squad, (n, n_blues)).copy(), group_sizes=np.broadcast_to(sizes, (n,) + sizes.shape).copy(),
        n_reds=n_reds)


_JAX_STEP = jax.jit(sim.step, static_argnames=("tables", "config"))
SCALARS = ("target_alive", "done", "cause", "reds_destroyed")


def step_tolerance(near: float):
    """One-step tolerances; a proportional turn toward a goal |d| = near away is
    sensitive to rounding (XLA fuses the heuristic's arithmetic with the
    controller's, FMAs included): a position error e moves the heading by ~e / near."""
    h = STEP_HEADING + 1e-6 / max(near, 1e-12)
    return STEP_POS + 0.02 * h, h, STEP_SPEED


def scalars_differ(snap, state) -> str | None:
    return next((f"{f}: {getattr(snap, f)} vs {np.asarray(getattr(state, f))}" for f in SCALARS
                 if getattr(snap, f) != np.asarray(getattr(state, f))), None)


def tie_kind(snaps) -> str | None:
    """The near-tie the OO simulator saw in its last few steps, if any."""
    last = snaps[-3:]
    if last[-1].margin < 1e-2:
        return "collision reach"
    if min(x.turn_margin for x in last) < 1e-3:
        return "goal dead astern"
    near = min(x.near for x in last)
    if near < 1e-2:
        return f"goal {near:.1e} away"
    return None


def as_jax_state(template, snap):
    """The JAX state at the OO snapshot's values (spawn-time fields from template)."""
    import dataclasses

    def team(t, side):
        return dataclasses.replace(t, pos=getattr(snap, f"{side}_pos"), heading=getattr(snap, f"{side}_heading"),
                                   speed=getattr(snap, f"{side}_speed"), alive=getattr(snap, f"{side}_alive"))
    return dataclasses.replace(template, blue=team(template.blue, "blue"), red=team(template.red, "red"),
                               target_alive=np.bool_(snap.target_alive), t=np.int32(snap.t), done=np.bool_(snap.done),
                               cause=np.int32(snap.cause), reds_destroyed=np.int32(snap.reds_destroyed))


def check_episode(oo_sim, library, config, key, chrom):
    """Both checks on one episode; returns a report dict (raises AssertionError on a real mismatch)."""
    blue, red = library
    tables = sim.Tables(blue, red)
    states = jax.tree_util.tree_map(np.asarray, sim.trajectory(key, chrom, tables, config))
    want, end = jax_outcome(states)
    classes = oo_sim.policy_classes(blue), oo_sim.policy_classes(red)
    report = dict(outcome=want, near_ties=[], resyncs=[], max_step_err=0.0, max_free_err=0.0, steps=end)

    def new():
        return oo_sim.Engagement(key, chrom, blue, red, config, blue_classes=classes[0], red_classes=classes[1])

    # 1. one step from every JAX state
    ep = new()
    bad = mismatch(oo_dict(ep.snapshot()), jax_dict(at(states, 0)), (1e-6, 1e-6, 1e-7))  # XLA's FMAs: 1 ulp
    assert bad is None, f"launch states differ: {bad}"
    for t in range(end):
        ep.load(at(states, t))
        ep.step()
        nxt = at(states, t + 1)
        snap = ep.snapshot()
        got, exp = oo_dict(snap), jax_dict(nxt)
        report["max_step_err"] = max(report["max_step_err"], float(np.abs(got["blue_pos"] - exp["blue_pos"]).max(initial=0)),
                                     float(np.abs(got["red_pos"] - exp["red_pos"]).max(initial=0)))
        bad = mismatch(got, exp, step_tolerance(snap.near)) or scalars_differ(snap, nxt)
        if bad is not None:
            # from the same state, only a tie at a discontinuity may tell the two apart
            tie = "collision reach" if snap.margin < 1e-3 else "goal dead astern" if snap.turn_margin < 1e-4 else None
            assert tie is not None, f"one step from the JAX state at t={t}: {bad} (collision margin {snap.margin:.3g}, " \
                                    f"turn margin {snap.turn_margin:.3g}, goal distance {snap.near:.3g})"
            report["near_ties"].append((t, tie, bad))

    # 2. free run from launch; where it leaves the JAX trajectory, the JAX step from the OO's own state
    # must still agree with the OO step (else the models differ); then resynchronise and go on
    ep = new()
    snaps = [ep.snapshot()]
    since = 0
    while not ep.done:
        t = ep.t + 1
        assert t <= end, f"the OO episode outlives the JAX one (JAX ended at {end})"
        ep.step()
        snap = ep.snapshot()
        exp = at(states, t)
        report["max_free_err"] = max(report["max_free_err"],
                                     float(np.abs(snap.blue_pos - exp.blue.pos).max(initial=0)),
                                     float(np.abs(snap.red_pos - exp.red.pos).max(initial=0)))
        bad = mismatch(oo_dict(snap), jax_dict(exp), free_tolerance(t - since)) or scalars_differ(snap, exp)
        if bad is not None:
            j = jax.tree_util.tree_map(np.asarray, _JAX_STEP(key, as_jax_state(at(states, t - 1), snaps[-1]), chrom,
                                                             tables=tables, config=config))
            same = mismatch(oo_dict(snap), jax_dict(j), step_tolerance(snap.near)) or scalars_differ(snap, j)
            kind = tie_kind(snaps + [snap])
            assert same is None or kind in ("collision reach", "goal dead astern"), \
                f"free run, t={t}: {bad}; and from the OO's own state the JAX step differs: {same}"
            report["resyncs"].append((t, kind or "drift through a heuristic's discontinuity", bad))
            ep.load(exp)
            snap = ep.snapshot()
            since = t
        snaps.append(snap)
    got = ep.outcome()
    got = dict(win=got.win, steps=got.steps, cause=got.cause, reds_destroyed=got.reds_destroyed,
               blues_lost=got.blues_lost)
    assert got == want, f"outcomes differ: OO {got}, JAX {want}"
    return report, states


def summarise(name, reports):
    lines = [f"{name}: {len(reports)} episodes, largest one-step error "
             f"{max(r['max_step_err'] for r in reports):.2g}, largest free-run error "
             f"{max(r['max_free_err'] for r in reports):.2g}"]
    for i, r in enumerate(reports):
        if r["resyncs"] or r["near_ties"]:
            lines.append(f"  episode {i} ({r['steps']} steps): free-run resynchronised at {r['resyncs']}; "
                         f"one-step near-ties {r['near_ties']}")
    print("\n".join(lines))
    return sum(len(r["resyncs"]) for r in reports), sum(r["steps"] for r in reports)


# ---------------------------------------------------------------- cases

CONFIG = SimConfig()
# The scenarios checked: the default (paper-fit: swept contacts, the widening ring) and
# dense-ring (contacts sampled at the end of each step), which the older runs used.
CONFIGS = {"paper-fit": SimConfig(scenario="paper-fit"), "dense-ring": SimConfig(scenario="dense-ring")}
assert CONFIGS["paper-fit"] == CONFIG
# (reds, blues, episodes, seed, squads): squads = (squad of each blue, group sizes) or None (one sub-team)
# The two 5x8 cases share one compiled shape (two sub-teams): all reds to six blues
# while two face none (empty allocated sets), and an even split into two sectors.
DEFAULT_CASES = [
    (1, 1, 8, 11, None),
    (3, 4, 5, 12, None),
    (5, 8, 3, 13, ((0, 0, 0, 0, 0, 0, 1, 1), (5, 0))),
    (5, 8, 3, 14, ((0, 1, 0, 1, 0, 1, 0, 1), (2, 3))),
]
# every case on the default scenario; two of them (one compiled shape each) on dense-ring too
SCENARIO_CASES = [("paper-fit", c) for c in DEFAULT_CASES] + [("dense-ring", DEFAULT_CASES[1]),
                                                              ("dense-ring", DEFAULT_CASES[3])]


def run_case(oo_sim, library, config, reds, blues, n, seed, squads):
    blue, _ = library
    sq, gs = squads if squads else (None, None)
    pop = population(blue, reds, blues, n, seed, config, squad=sq, group_sizes=gs)
    keys = sim.episode_keys(jax.random.key(seed + 1000), n)
    reports, trajs = [], []
    for e in range(n):
        r, states = check_episode(oo_sim, library, config, keys[e], C.take(pop, e))
        reports.append(r)
        trajs.append(states)
    return pop, keys, reports, trajs


_CACHE: dict = {}


def _case_id(sc) -> str:
    scenario, c = sc
    return f"{scenario}-{c[0]}x{c[1]}" + (f"-groups{c[4][1]}".replace(" ", "") if c[4] else "")


@pytest.fixture(scope="module", params=SCENARIO_CASES, ids=_case_id)
def case(request, oo_sim, library):
    scenario, c = request.param
    if request.param not in _CACHE:
        _CACHE[request.param] = run_case(oo_sim, library, CONFIGS[scenario], *c)
    return scenario, c, _CACHE[request.param]


def test_oo_simulator_matches_jax(case):
    scenario, (reds, blues, n, _, _), (_, _, reports, _) = case
    resyncs, steps = summarise(f"{scenario} {reds}x{blues}", reports)
    assert resyncs <= max(1, steps // 50), f"{resyncs} resynchronisations in {steps} steps"


def test_numpy_simulator_replays_the_jax_episodes(case, numpy_sim):
    """The hand-vectorised NumPy simulator, fed the JAX draws, replays the same episodes."""
    scenario, (reds, blues, n, _, _), (pop, keys, reports, trajs) = case
    out, history = numpy_sim.NumpySim(CONFIGS[scenario]).run(pop, keys=keys, rng="jax", record=True)
    diverged = 0
    for e in range(n):
        want, end = jax_outcome(trajs[e])
        div = None
        for t in range(end + 1):
            row = history[t].get(e)
            if row is None:
                break
            bad = mismatch(np_dict(row), jax_dict(at(trajs[e], t)), free_tolerance(t))
            if bad is not None:
                div = (t, bad)
                break
        if div is not None:
            diverged += 1
            print(f"{scenario} {reds}x{blues} episode {e}: NumPy free run diverges at {div}")
            continue
        got = dict(win=bool(out.win[e]), steps=int(out.steps[e]), cause=int(out.cause[e]),
                   reds_destroyed=int(out.reds_destroyed[e]), blues_lost=int(out.blues_lost[e]))
        assert got == want, f"episode {e}: NumPy {got}, JAX {want}"
    assert diverged <= max(1, n // 2)


def test_numpy_parameter_ranges_are_the_tables(library, numpy_sim):
    blue, _ = library
    assert blue.names == numpy_sim.NAMES
    for h, name in enumerate(blue.names):
        assert [(p.name, p.type, p.lo, p.hi) for p in blue.params[h]] == numpy_sim.PARAMS[name]
    # the random call sites the NumPy simulator replays
    for table, name, sites in ((blue, "circle", (numpy_sim.CIRCLE_SITE,)), (library[1], "sinusoid", numpy_sim.SINUSOID_SITES)):
        cp = table.programs[table.names.index(name)]
        assert tuple(sorted(cp.sites.values())) == tuple(sites)


def test_numpy_threefry_is_jaxs(numpy_sim):
    """The NumPy simulator replays JAX episodes with a NumPy copy of JAX's threefry."""
    key = jax.random.key(2024)
    raw = np.asarray(jax.random.key_data(key))
    np.testing.assert_array_equal(numpy_sim.key_split(raw, 5), np.asarray(jax.random.key_data(jax.random.split(key, 5))))
    np.testing.assert_array_equal(numpy_sim.key_fold_in(raw, 12345),
                                  np.asarray(jax.random.key_data(jax.random.fold_in(key, 12345))))
    for shape in ((), (7,), (4, 3)):
        np.testing.assert_array_equal(numpy_sim.key_uniform(raw, shape), np.asarray(jax.random.uniform(key, shape)))
    keys = sim.episode_keys(key, 6)
    u_red, u_blue, circle, amp, waves = numpy_sim.jax_draws(keys, 3, 4)
    for e in range(6):
        k = sim.split_episode_key(keys[e])
        np.testing.assert_array_equal(u_red[e], np.asarray(jax.random.uniform(k.red_launch, (3, 3))))
        np.testing.assert_array_equal(u_blue[e], np.asarray(jax.random.uniform(k.blue_launch, (4,))))
        j = 2
        u = jax.random.uniform(jax.random.fold_in(jax.random.fold_in(k.red, j), numpy_sim.SINUSOID_SITES[1]), ())
        assert waves[e, j] == np.float32(1) + np.float32(3) * np.float32(u)


def test_cached_draws_are_the_interpreters_draws(oo_sim, library):
    """Policies keep their draws for the episode; the values equal re-drawing every step."""
    blue, red = library
    h = blue.names.index("circle")
    pop = population(blue, 2, 3, 1, 5, CONFIG)
    chrom = C.take(pop, 0)
    chrom = C.Chromosome(np.full(3, h, np.int32), chrom.warehouse, chrom.igenes, chrom.fgenes, chrom.squad,
                         chrom.group_sizes, chrom.n_reds)
    key = jax.random.key(3)
    a = oo_sim.Engagement(key, chrom, blue, red, CONFIG, cache_draws=True).run(record=True, max_steps=12)[1]
    b = oo_sim.Engagement(key, chrom, blue, red, CONFIG, cache_draws=False).run(record=True, max_steps=12)[1]
    for x, y in zip(a, b):
        for k, v in oo_dict(x).items():
            np.testing.assert_array_equal(v, oo_dict(y)[k])


# ---------------------------------------------------------------- the launch ring and the collision test


@pytest.mark.parametrize("scenario", list(CONFIGS))
@pytest.mark.parametrize("reds,group_sizes", [(25, (25,)), (25, (3, 5)), (12, (12,))],
                         ids=["25-present", "25-padded-to-8", "12-present"])
def test_launch_ring_matches_jax(oo_sim, numpy_sim, library, scenario, reds, group_sizes):
    """The reds' launch of both reference simulators is sim.reset's, on the ring that
    widens with the swarm (red_ring_reds) as on the fixed one: a swarm of R present
    reds beyond red_ring_reds launches sqrt(R / red_ring_reds) farther out."""
    config = CONFIGS[scenario]
    blue, red = library
    n_blues, n = 3, 4
    pop = population(blue, reds, n_blues, n, 61, config, group_sizes=group_sizes)
    keys = sim.episode_keys(jax.random.key(62), n)
    f = {k: np.asarray(getattr(pop, k)) for k in ("hid", "warehouse", "igenes", "fgenes", "squad", "group_sizes")}
    s = numpy_sim.NumpySim(config).launch(f["hid"], f["warehouse"], f["igenes"], f["fgenes"], f["squad"],
                                          f["group_sizes"], numpy_sim.jax_draws(keys, reds, n_blues))
    classes = oo_sim.policy_classes(blue), oo_sim.policy_classes(red)
    present = sum(group_sizes)
    widen = math.sqrt(max(present / config.red_ring_reds, 1.0)) if config.red_ring_reds else 1.0
    if scenario == "paper-fit" and present > config.red_ring_reds:
        assert widen > 1.09  # the case does exercise the widening
    lo, hi = config.red_spawn_radius
    for e in range(n):
        chrom = C.take(pop, e)
        want = jax_dict(sim.reset(keys[e], chrom, sim.Tables(blue, red), config))
        snap = oo_sim.Engagement(keys[e], chrom, blue, red, config, blue_classes=classes[0],
                                 red_classes=classes[1]).snapshot()
        bad = mismatch(oo_dict(snap), want, (1e-6, 1e-6, 1e-7))
        assert bad is None, f"OO launch, episode {e}: {bad}"
        row = dict(bp=s["bp"][e], bh=s["bh"][e], bv=s["bv"][e], ba=s["ba"][e], rp=s["rp"][e], rh=s["rh"][e],
                   rv=s["rv"][e], ra=s["ra"][e])
        bad = mismatch(np_dict(row), want, (1e-6, 1e-6, 1e-7))
        assert bad is None, f"NumPy launch, episode {e}: {bad}"
        dist = np.hypot(*(want["red_pos"][want["red_alive"]] - np.asarray(config.target)).T)
        assert dist.size == present
        assert np.all(dist >= lo * widen - 1e-5) and np.all(dist <= hi * widen + 1e-5), (dist, widen)


@pytest.mark.parametrize("scenario", list(CONFIGS))
def test_collisions_match_jax(oo_sim, numpy_sim, library, scenario):
    """The blue-red test of both reference simulators against runtime/sim.py's
    resolve_collisions, on random pre- and post-move positions where pairs come near:
    the same agents die (paper-fit: at the pair's closest approach over the step;
    dense-ring: at the end of the step), and the OO simulator's `margin` is the
    relative distance to the reach threshold at that test point."""
    config = CONFIGS[scenario]
    blue, red = library
    n_blues, n_reds = 4, 5
    tr = contact_trials(config, n_blues, n_reds, 400, seed=71)
    E = len(tr.ba)
    chrom = C.take(population(blue, n_reds, n_blues, 1, 72, config), 0)
    jb, jr, jk = jax_contacts(library, config, chrom, tr)

    # bench/numpy_sim.py
    s = dict(bp=tr.b_to.copy(), rp=tr.r_to.copy(), ba=tr.ba.copy(), ra=tr.ra.copy(), target_alive=np.ones(E, bool),
             reds_destroyed=np.zeros(E, np.int32))
    numpy_sim.NumpySim(config)._collide(s, (tr.b_from, tr.r_from))

    # bench/oo_sim.py
    ep = oo_sim.Engagement(jax.random.key(73), chrom, blue, red, config)
    tx, ty = config.target
    strike = float(np.float32(config.red_radius + config.target_radius))
    for e in range(E):
        for team, pos, alive in ((ep.blues, tr.b_to[e], tr.ba[e]), (ep.reds, tr.r_to[e], tr.ra[e])):
            for i, d in enumerate(team):
                d.pos, d.alive = pos[i].copy(), bool(alive[i])
        ep.target_alive, ep.reds_destroyed = True, 0
        ep._collide((tr.b_from[e], tr.r_from[e]))
        oo_b = np.array([d.alive for d in ep.blues])
        oo_r = np.array([d.alive for d in ep.reds])
        # margin: the blue-red pairs' relative distance to the threshold, or a live red's to the strike reach
        r_live = tr.ra[e] & ~tr.red_hit[e]
        s2 = ((tr.r_to[e, :, 0] - tx) ** 2 + (tr.r_to[e, :, 1] - ty) ** 2)[r_live]
        margin = min(tr.rel[e], float(np.min(np.abs(s2 - strike * strike) / (strike * strike), initial=np.inf)))
        assert ep.margin == pytest.approx(margin, rel=1e-3, abs=1e-4), e
        if not tr.clear[e]:
            continue
        want_b, want_r = tr.ba[e] & ~tr.blue_hit[e], tr.ra[e] & ~tr.red_hit[e]
        for name, (b, r) in (("JAX", (jb[e], jr[e])), ("NumPy", (s["ba"][e], s["ra"][e])), ("OO", (oo_b, oo_r))):
            assert np.array_equal(b, want_b) and np.array_equal(r, want_r), (name, e)
        assert jk[e] == s["reds_destroyed"][e] == ep.reds_destroyed == tr.red_hit[e].sum()


# ---------------------------------------------------------------- longer sweeps


SLOW_CASES = [
    (1, 1, 24, 21, None), (1, 2, 12, 22, None), (2, 3, 12, 23, None), (3, 3, 10, 24, None), (3, 4, 10, 25, None),
    (4, 6, 8, 26, None), (5, 5, 8, 27, None), (5, 8, 8, 28, None),
    (5, 8, 6, 29, ((0, 0, 1, 1, 1, 2, 2, 2), (1, 2, 2))),
    (10, 15, 3, 30, None),
]


@pytest.mark.slow
@pytest.mark.parametrize("reds,blues,n,seed,squads", SLOW_CASES)
@pytest.mark.parametrize("order", ["intercept_first", "target_first"])
def test_oo_simulator_matches_jax_sweep(oo_sim, library, reds, blues, n, seed, squads, order):
    config = SimConfig(collision_order=order)
    _, _, reports, _ = run_case(oo_sim, library, config, reds, blues, n, seed + (order == "target_first") * 100, squads)
    resyncs, steps = summarise(f"{reds}x{blues} {order}", reports)
    assert resyncs <= max(1, steps // 50), f"{resyncs} resynchronisations in {steps} steps"


@pytest.mark.slow
def test_batched_pool_outcomes_match_oo(oo_sim, library):
    """The production path (evaluate_population: episode pool, refills, CRN keys) against the OO oracle."""
    blue, red = library
    tables = sim.Tables(blue, red)
    reds, blues, P, E = 3, 4, 4, 6
    pop = population(blue, reds, blues, P, 41, CONFIG)
    key = jax.random.key(42)
    ev = sim.evaluate_population(key, pop, E, tables, CONFIG, chunk=8, block=4)
    keys = sim.episode_keys(key, E)
    classes = oo_sim.policy_classes(blue), oo_sim.policy_classes(red)
    agree = 0
    for p in range(P):
        for e in range(E):
            o = oo_sim.Engagement(keys[e], C.take(pop, p), blue, red, CONFIG, blue_classes=classes[0],
                                  red_classes=classes[1]).run()
            got = (o.win, o.steps, o.cause, o.reds_destroyed, o.blues_lost)
            want = tuple(np.asarray(getattr(ev.outcomes, f))[p, e].item()
                         for f in ("win", "steps", "cause", "reds_destroyed", "blues_lost"))
            agree += got == want
    assert agree >= P * E - max(1, P * E // 10), f"{agree} of {P * E} outcomes agree"


@pytest.mark.slow
def test_numpy_simulator_statistics(library, numpy_sim):
    """2,000 episodes: with the JAX draws, the same outcome in (nearly) every episode;
    with its own NumPy RNG, the same win rate within sampling noise."""
    blue, red = library
    tables = sim.Tables(blue, red)
    reds, blues, P, E = 3, 4, 20, 100
    pop = population(blue, reds, blues, P, 51, CONFIG)
    # a population that wins sometimes: seed half of it with chase / threat_level_assessment teams
    hid = np.asarray(pop.hid).copy()
    hid[: P // 2] = np.where(np.arange(blues) % 2, blue.names.index("chase"), blue.names.index("threat_level_assessment"))
    pop = C.Chromosome(hid, pop.warehouse, pop.igenes, pop.fgenes, pop.squad, pop.group_sizes, reds)
    key = jax.random.key(52)
    ev = sim.evaluate_population(key, pop, E, tables, CONFIG)
    keys = sim.episode_keys(key, E)
    flat = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x), E, axis=0), pop)
    flat = C.Chromosome(flat.hid, flat.warehouse, flat.igenes, flat.fgenes, flat.squad, flat.group_sizes, reds)
    item_keys = keys[np.tile(np.arange(E), P)]
    ns = numpy_sim.NumpySim(CONFIG)
    same = ns.run(flat, keys=item_keys, rng="jax")
    jax_win = np.asarray(ev.outcomes.win).reshape(-1)
    identical = np.mean((same.win == jax_win) & (same.steps == np.asarray(ev.outcomes.steps).reshape(-1)))
    assert identical >= 0.98, identical
    own = ns.run(flat, P * E, seed=53)
    p1, p2 = jax_win.mean(), own.win.mean()
    # the JAX side uses common random numbers (all P teams meet the same E episodes), so its
    # standard error comes from the E per-episode means; the NumPy side's P * E episodes are independent
    per_episode = np.asarray(ev.outcomes.win, np.float64).mean(axis=0)
    se = math.sqrt(per_episode.var(ddof=1) / E + p2 * (1 - p2) / (P * E))
    print(f"win rate: JAX {p1:.4f}, NumPy (JAX draws) {same.win.mean():.4f}, NumPy (own RNG) {p2:.4f} "
          f"(se {se:.4f}); identical outcomes with the JAX draws: {identical:.4f}")
    assert abs(p1 - p2) <= 4 * se + 1e-9
