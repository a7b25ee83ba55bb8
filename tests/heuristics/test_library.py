"""The shipped heuristics: total on any observation, and doing what their names say.

The whole library is compiled once per module and the jitted `act` is reused:
every hand-made observation is padded to the same shapes (4 blues, 5 reds,
dead agents as padding: dead agents are in no set), so it traces once.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hdsl.compiler import reference
from hdsl.compiler.certify import certify, example_view
from hdsl.compiler.prelude import MOVE, SEEK, STEER, TeamView
from hdsl.compiler.table import build_table
from hdsl.heuristics import PAPER_ORDER, attacker_path, library_paths

N, M = 4, 5  # padded team sizes of the hand-made observations
f32 = np.float32


@pytest.fixture(scope="module")
def table():
    return build_table(paths=library_paths())


@pytest.fixture(scope="module")
def act(table):
    return jax.jit(table.act)


@pytest.fixture(scope="module")
def attackers():
    t = build_table(paths=[attacker_path()], kind="attacker")
    return t, jax.jit(t.act)


# ---------------------------------------------------------------- building observations


def make_view(blues, reds, *, t=1.0, dt=0.05, n=N, m=M, min_speed=0.05, max_speed=0.2, foe_max_speed=0.15,
              turn_rate=3.0, target=(0.0, 0.0)) -> TeamView:
    """A TeamView from lists of agents (dicts), padded with dead agents to n blues and m reds.

    blue: pos, heading=0, speed=max_speed, squad=0, slot=(its rank in the squad), alive=True,
          spawn_pos=pos, spawn_heading=heading.   red: pos, vel=(0, 0), group=0, alive=True."""
    assert len(blues) <= n and len(reds) <= m
    pos = np.zeros((n, 2), f32)
    heading = np.zeros(n, f32)
    speed = np.zeros(n, f32)
    alive = np.zeros(n, bool)
    spawn_pos = np.zeros((n, 2), f32)
    spawn_heading = np.zeros(n, f32)
    squad = np.full(n, 99, np.int32)
    slot = np.zeros(n, np.int32)
    for i, b in enumerate(blues):
        pos[i] = b["pos"]
        heading[i] = b.get("heading", 0.0)
        speed[i] = b.get("speed", max_speed)
        alive[i] = b.get("alive", True)
        spawn_pos[i] = b.get("spawn_pos", b["pos"])
        spawn_heading[i] = b.get("spawn_heading", heading[i])
        squad[i] = b.get("squad", 0)
    for i, b in enumerate(blues):
        slot[i] = b.get("slot", int(np.sum(squad[:i] == squad[i])))
    squad_size = np.array([int(np.sum(squad[: len(blues)] == s)) for s in squad], np.int32)
    vel = np.stack([speed * np.cos(heading), speed * np.sin(heading)], -1).astype(f32)
    foe_pos = np.zeros((m, 2), f32)
    foe_vel = np.zeros((m, 2), f32)
    foe_alive = np.zeros(m, bool)
    foe_group = np.full(m, 99, np.int32)
    for j, r in enumerate(reds):
        foe_pos[j] = r["pos"]
        foe_vel[j] = r.get("vel", (0.0, 0.0))
        foe_alive[j] = r.get("alive", True)
        foe_group[j] = r.get("group", 0)
    foe_heading = np.arctan2(foe_vel[:, 1], foe_vel[:, 0]).astype(f32)
    foe_speed = np.linalg.norm(foe_vel, axis=1).astype(f32)
    a = jnp.asarray
    return TeamView(
        pos=a(pos), vel=a(vel), heading=a(heading), speed=a(speed), alive=a(alive), spawn_pos=a(spawn_pos),
        spawn_heading=a(spawn_heading), squad=a(squad), slot=a(slot), squad_size=a(squad_size),
        min_speed=jnp.float32(min_speed), max_speed=jnp.float32(max_speed), turn_rate=jnp.float32(turn_rate),
        foe_pos=a(foe_pos), foe_vel=a(foe_vel), foe_heading=a(foe_heading), foe_speed=a(foe_speed),
        foe_alive=a(foe_alive), foe_group=a(foe_group), foe_max_speed=jnp.float32(foe_max_speed),
        target=a(np.asarray(target, f32)), t=jnp.float32(t), dt=jnp.float32(dt),
    )


def genes(table, name: str, n: int = N, **values):
    """hid, int genes and float genes that make every agent run `name` with the given
    parameter values (the rest at their defaults)."""
    h = table.index(name)
    ig = np.zeros((n, table.n_int), np.int32)
    fg = np.zeros((n, table.n_float), f32)
    ni = nf = 0
    for spec in table.params[h]:
        v = values.pop(spec.name, spec.default)
        if spec.type == "int":
            ig[:, ni] = int(v) - int(spec.lo)
            ni += 1
        else:
            fg[:, nf] = (v - spec.lo) / (spec.hi - spec.lo)
            nf += 1
    assert not values, f"{name} has no params {sorted(values)}"
    return jnp.full((n,), h, jnp.int32), jnp.asarray(ig), jnp.asarray(fg)


def run(table, act, name, view, key=0, ekey=1, **params):
    """The intent of every agent running `name`: (kinds (n,), vecs (n, 2)) as NumPy."""
    hid, ig, fg = genes(table, name, view.pos.shape[0], **params)
    out = act(jax.random.key(key), jax.random.key(ekey), view, hid, ig, fg)
    return np.asarray(out.kind), np.asarray(out.vec)


def assert_sane(kinds, vecs):
    assert set(np.unique(kinds).tolist()) <= {SEEK, MOVE, STEER}
    assert np.all(np.isfinite(vecs))
    assert np.all(np.abs(vecs) <= 1e6)
    steer = kinds == STEER
    assert np.all(np.abs(vecs[steer]) <= 1.0)


def test_library_is_the_papers_eleven_in_order(table):
    assert table.names == PAPER_ORDER
    assert all(c.ok for c in certify(table))


def test_gene_encoding_round_trips(table):
    hid, ig, fg = genes(table, "threat_weighted_positioning", zones=6, zone=3, weight=0.25, radius=0.6)
    got = table.decode_params(int(hid[0]), np.asarray(ig[0]), np.asarray(fg[0]))
    assert got["zones"] == 6 and got["zone"] == 3
    assert got["weight"] == pytest.approx(0.25) and got["radius"] == pytest.approx(0.6)


# ---------------------------------------------------------------- totality


@given(seed=st.integers(0, 2**31 - 1))
def test_random_observations_give_sane_actions(table, act, seed):
    rng = np.random.default_rng(seed)
    view = example_view(N, M, seed)._replace(t=jnp.float32(rng.uniform(0, 60)))
    hid = jnp.asarray(rng.integers(0, len(table), N), jnp.int32)
    ig = jnp.asarray(rng.integers(-5, 50, (N, table.n_int)), jnp.int32)
    fg = jnp.asarray(rng.uniform(-0.5, 1.5, (N, table.n_float)), jnp.float32)
    key, ekey = jax.random.key(seed), jax.random.key(seed ^ 1)
    out = act(key, ekey, view, hid, ig, fg)
    kinds, vecs = np.asarray(out.kind), np.asarray(out.vec)
    assert_sane(kinds, vecs)
    ref_kinds, ref_vecs = reference.run_table(table.programs, view, np.asarray(hid), np.asarray(ig), np.asarray(fg), key, ekey)
    np.testing.assert_array_equal(kinds, ref_kinds)
    np.testing.assert_allclose(vecs, ref_vecs, rtol=1e-5, atol=1e-5)


def _degenerate():
    p = (0.3, -0.2)
    return {
        "coincident": make_view([{"pos": p}] * 4, [{"pos": p, "vel": (0.1, 0.0)}] * 5),
        "all_at_target": make_view([{"pos": (0, 0), "speed": 0.0}] * 4, [{"pos": (0, 0)}] * 5),
        "every_red_dead": make_view([{"pos": (0.1 * i, 0.2)} for i in range(4)], [{"pos": (0.5, 0.5), "alive": False}] * 5),
        "nothing_allocated": make_view([{"pos": (0.1, 0.2)}, {"pos": (0.2, 0.1)}], [{"pos": (0.5, 0.5), "group": 3}] * 3),
        "zero_speeds": make_view([{"pos": (0.1 * i, -0.1), "speed": 0.0} for i in range(4)], [{"pos": (0.4, 0.1 * j)} for j in range(5)],
                                 min_speed=0.0, max_speed=0.0, foe_max_speed=0.0),
        "far_away": make_view([{"pos": (1e4, -1e4)}, {"pos": (-1e4, 3e3)}], [{"pos": (1e4, 1e4), "vel": (0.1, -0.1)}, {"pos": (-1e4, -1e4)}]),
        "far_target": make_view([{"pos": (0.0, 0.0)}], [{"pos": (0.5, 0.0)}], target=(1e4, 1e4)),
        "time_zero": make_view([{"pos": (0.2, 0.2)}], [{"pos": (0.5, 0.5), "vel": (-0.1, -0.1)}], t=0.0, dt=0.0),
        "fast_quarry": make_view([{"pos": (0.2, 0.2)}], [{"pos": (0.5, 0.5), "vel": (50.0, 0.0)}]),
        "late": make_view([{"pos": (0.2, 0.2)}], [{"pos": (0.5, 0.5)}], t=1e6),
    }


DEGENERATE = _degenerate()


@pytest.mark.parametrize("case", sorted(DEGENERATE))
@pytest.mark.parametrize("name", PAPER_ORDER)
def test_degenerate_observations_give_sane_actions(table, act, case, name):
    view = DEGENERATE[case]
    kinds, vecs = run(table, act, name, view)
    assert_sane(kinds, vecs)
    hid, ig, fg = genes(table, name)
    ref_kinds, ref_vecs = reference.run_table(table.programs, view, np.asarray(hid), np.asarray(ig), np.asarray(fg),
                                              jax.random.key(0), jax.random.key(1))
    np.testing.assert_array_equal(kinds, ref_kinds)
    np.testing.assert_allclose(vecs, ref_vecs, rtol=1e-5, atol=1e-4)


@pytest.mark.parametrize("alive", [True, False])
def test_a_single_agent_against_a_single_attacker(table, alive):
    view = make_view([{"pos": (0.1, 0.1)}], [{"pos": (0.6, -0.2), "vel": (-0.1, 0.0), "alive": alive}], n=1, m=1)
    act1 = jax.jit(table.act)
    for name in PAPER_ORDER:
        kinds, vecs = run(table, act1, name, view)
        assert_sane(kinds, vecs)
        if name == "chase":
            np.testing.assert_allclose(vecs[0], (0.6, -0.2) if alive else (0.0, 0.0), atol=1e-6)


@given(seed=st.integers(0, 2**31 - 1), data=st.data())
def test_random_degenerate_mixtures(table, act, seed, data):
    """Random observations with clusters of coincident agents, dead teams and zero speeds."""
    rng = np.random.default_rng(seed)
    spots = rng.uniform(-1, 1, (2, 2)) * data.draw(st.sampled_from([0.0, 1.0, 1e4]))
    blues = [{"pos": spots[rng.integers(2)], "speed": data.draw(st.sampled_from([0.0, 0.2])),
              "heading": rng.uniform(-4, 4), "alive": bool(rng.integers(2) or i == 0), "squad": int(rng.integers(2))} for i in range(N)]
    reds = [{"pos": spots[rng.integers(2)], "vel": rng.uniform(-0.2, 0.2, 2) * rng.integers(2),
             "alive": bool(rng.integers(2)), "group": int(rng.integers(2))} for _ in range(M)]
    view = make_view(blues, reds, t=float(rng.uniform(0, 100)))
    hid = jnp.asarray(rng.integers(0, len(table), N), jnp.int32)
    ig = jnp.asarray(rng.integers(0, 10, (N, table.n_int)), jnp.int32)
    fg = jnp.asarray(rng.uniform(0, 1, (N, table.n_float)), jnp.float32)
    out = act(jax.random.key(seed), jax.random.key(seed + 1), view, hid, ig, fg)
    assert_sane(np.asarray(out.kind), np.asarray(out.vec))


# ---------------------------------------------------------------- behaviour


def test_chase_seeks_the_nearest_allocated_attacker(table, act):
    view = make_view(
        [{"pos": (0.5, 0.0)}],
        [{"pos": (0.55, 0.0), "group": 1},  # nearest, but allocated to another sub-team
         {"pos": (0.8, 0.2)},  # nearest of mine
         {"pos": (-0.6, 0.4)},  # farther, mine
         {"pos": (0.51, 0.01), "alive": False}],  # dead: in no set
    )
    kinds, vecs = run(table, act, "chase", view)
    assert kinds[0] == SEEK
    np.testing.assert_allclose(vecs[0], (0.8, 0.2), atol=1e-6)
    _, vecs = run(table, act, "chase", view, pick=1)  # the next one by distance
    np.testing.assert_allclose(vecs[0], (-0.6, 0.4), atol=1e-6)
    _, vecs = run(table, act, "chase", view, pick=4)  # past the end: clipped to the farthest
    np.testing.assert_allclose(vecs[0], (-0.6, 0.4), atol=1e-6)


def test_predictive_interception_leads_a_moving_attacker(table, act):
    red_pos, red_vel = np.array([0.6, 0.3]), np.array([-0.1, 0.05])
    view = make_view([{"pos": (0.0, -0.2)}], [{"pos": red_pos, "vel": red_vel}])
    kinds, vecs = run(table, act, "predictive_interception", view, lead=1.0)
    assert kinds[0] == SEEK
    ahead = vecs[0] - red_pos
    assert np.dot(ahead, red_vel) > 0  # ahead of it along its velocity
    assert abs(ahead[0] * red_vel[1] - ahead[1] * red_vel[0]) < 1e-6  # on its track
    eta = np.linalg.norm(red_pos - (0.0, -0.2)) / 0.2
    np.testing.assert_allclose(vecs[0], red_pos + red_vel * eta, rtol=1e-5)
    _, half = run(table, act, "predictive_interception", view, lead=0.5)
    np.testing.assert_allclose(half[0], red_pos + red_vel * eta * 0.5, rtol=1e-5)
    _, none = run(table, act, "predictive_interception", view, lead=0.0)  # no lead: pure pursuit
    np.testing.assert_allclose(none[0], red_pos, atol=1e-6)


def _controller(kind, vec, pos, heading, speed, omega, dt, vmin, vmax):
    """A simple controller (in the test, independent of the runtime's): turn toward the
    desired direction as fast as allowed, and accelerate toward the desired speed."""
    if kind == SEEK:
        want_dir, want_speed = vec - pos, vmax
    elif kind == MOVE:
        want_dir, want_speed = vec, np.linalg.norm(vec)
    else:
        return float(vec[0]), float(vec[1])
    err = math.atan2(want_dir[1], want_dir[0]) - heading
    err = (err + math.pi) % (2 * math.pi) - math.pi
    turn = float(np.clip(err / (omega * dt), -1, 1))
    accel = float(np.clip((want_speed - speed) / dt, -1, 1))
    return turn, accel


def simulate(act_fn, view: TeamView, steps: int, i: int = 0):
    """Forward-Euler roll-out of agent i under the paper's dynamics:
    θ += ω·turn·dt;  v = clip(v + accel·dt, v_min, v_max);  x += v·(cos θ, sin θ)·dt."""
    pos = np.asarray(view.pos[i], np.float64).copy()
    heading, speed = float(view.heading[i]), float(view.speed[i])
    dt, omega = float(view.dt), float(view.turn_rate)
    vmin, vmax = float(view.min_speed), float(view.max_speed)
    path, intents = [], []
    for k in range(steps):
        vel = speed * np.array([math.cos(heading), math.sin(heading)])
        view = view._replace(
            pos=view.pos.at[i].set(pos.astype(f32)), vel=view.vel.at[i].set(vel.astype(f32)),
            heading=view.heading.at[i].set(heading), speed=view.speed.at[i].set(speed), t=jnp.float32(k * dt))
        kind, vec = act_fn(view)
        intents.append((kind, vec))
        turn, accel = _controller(kind, vec, pos, heading, speed, omega, dt, vmin, vmax)
        heading += omega * turn * dt
        speed = float(np.clip(speed + accel * dt, vmin, vmax))
        pos = pos + speed * np.array([math.cos(heading), math.sin(heading)]) * dt
        path.append(pos.copy())
    return np.array(path), intents


def _drawn(table_or_programs, name, view, ig, fg, ekey, binding):
    """The value a `draw` took for agent 0, read from the reference interpreter."""
    programs = table_or_programs.programs
    cp = next(p for p in programs if p.name == name)
    interp = reference._Interp(cp, reference.observe(view, 0), jax.random.fold_in(jax.random.key(0), 0),
                               jax.random.fold_in(ekey, 0))
    interp.run(np.asarray(ig[0]), np.asarray(fg[0]))
    return float(interp.env[binding])


@pytest.mark.parametrize("ekey, direction", [(1, 0), (2, 1), (3, 0)])
def test_circle_keeps_its_drawn_radius(table, act, ekey, direction):
    view = make_view([{"pos": (0.1, 0.05), "heading": 2.0, "speed": 0.1}], [{"pos": (0.9, 0.9)}])
    hid, ig, fg = genes(table, "circle", direction=direction, spread=0.25)
    radius = _drawn(table, "circle", view, ig, fg, jax.random.key(ekey), "radius")
    assert 0.1 <= radius <= 0.6

    def step(v):
        out = act(jax.random.key(0), jax.random.key(ekey), v, hid, ig, fg)
        return int(out.kind[0]), np.asarray(out.vec[0], np.float64)

    path, intents = simulate(step, view, 500)
    r = np.linalg.norm(path, axis=1)
    settled = r[250:]
    assert np.all(np.abs(settled - radius) < 0.03), (radius, settled.min(), settled.max())
    angle = np.unwrap(np.arctan2(path[250:, 1], path[250:, 0]))
    turned = angle[-1] - angle[0]
    assert turned > 1.0 if direction == 0 else turned < -1.0  # counter-clockwise / clockwise


def test_circle_radius_is_fixed_per_episode_and_varies_across_episodes(table, act):
    view = make_view([{"pos": (0.1, 0.05)}], [{"pos": (0.9, 0.9)}])
    hid, ig, fg = genes(table, "circle", spread=0.25)
    radii = {_drawn(table, "circle", view, ig, fg, jax.random.key(k), "radius") for k in range(6)}
    assert len(radii) == 6 and all(0.1 <= r <= 0.6 for r in radii)
    a = run(table, act, "circle", view, key=0, ekey=5, spread=0.25)[1]
    b = run(table, act, "circle", view, key=9, ekey=5, spread=0.25)[1]  # a new step key: same draw
    np.testing.assert_array_equal(a, b)


def test_zone_defense_engages_inside_its_sector_only(table, act):
    # zones=4, offset=0, slot 0: sector 0 spans bearings (0, pi/2) around the target.
    inside = {"pos": (0.6 * math.cos(0.7), 0.6 * math.sin(0.7))}
    outside = {"pos": (0.3 * math.cos(2.5), 0.3 * math.sin(2.5))}  # nearer the target, but in another sector
    me = {"pos": (0.2, 0.0)}
    kinds, vecs = run(table, act, "zone_defense", make_view([me], [outside, inside]), zones=4, radius=0.4, offset=0)
    assert kinds[0] == SEEK
    np.testing.assert_allclose(vecs[0], inside["pos"], atol=1e-6)
    _, vecs = run(table, act, "zone_defense", make_view([me], [outside]), zones=4, radius=0.4, offset=0)
    assert np.linalg.norm(vecs[0] - outside["pos"]) > 0.2  # ignored
    assert np.linalg.norm(vecs[0]) == pytest.approx(0.4, abs=1e-5)  # back to sweeping its arc
    bearing = math.atan2(vecs[0][1], vecs[0][0])
    assert 0.0 <= bearing <= math.pi / 2
    _, vecs = run(table, act, "zone_defense", make_view([me], [outside]), zones=4, radius=0.4, offset=1)
    np.testing.assert_allclose(vecs[0], outside["pos"], atol=1e-6)  # sector 1 (pi/2, pi) holds it


def test_threat_level_assessment_prefers_the_fastest_closer(table, act):
    near_slow = {"pos": (0.3, 0.0), "vel": (0.0, 0.01)}  # near, drifting sideways
    far_fast = {"pos": (0.0, 0.6), "vel": (0.0, -0.2)}  # farther, closing fast
    me = {"pos": (-0.3, 0.3)}
    view = make_view([me], [near_slow, far_fast])
    kinds, vecs = run(table, act, "threat_level_assessment", view, horizon=3.0)
    assert kinds[0] == SEEK
    point = vecs[0]
    assert abs(point[0]) < 1e-5 and point[1] < 0.6  # on the fast one's track, ahead of it
    _, vecs = run(table, act, "threat_level_assessment", view, horizon=0.0)  # no horizon: the nearer one
    assert abs(vecs[0][0] - 0.3) < 1e-5 and vecs[0][1] > 0
    # the seek point is where a pursuer at max speed meets it: equal flight times
    t_me = np.linalg.norm(point - me["pos"]) / 0.2
    t_it = np.linalg.norm(point - far_fast["pos"]) / 0.2
    assert t_me == pytest.approx(t_it, rel=1e-4)


@pytest.mark.parametrize("ekey", [1, 2, 3, 4])
def test_sinusoid_attacker_heads_at_the_target_and_weaves(attackers, ekey):
    table, act_a = attackers
    bearing = 0.9
    start = 0.85 * np.array([math.cos(bearing), math.sin(bearing)])
    heading = bearing + math.pi  # launched at the target
    view = make_view([{"pos": start, "heading": heading, "speed": 0.1, "spawn_pos": start}], [{"pos": (0.0, 0.0)}],
                     n=1, m=1, max_speed=0.1, min_speed=0.05)
    hid, ig, fg = jnp.zeros(1, jnp.int32), jnp.zeros((1, 0), jnp.int32), jnp.zeros((1, 0), jnp.float32)
    amp = _drawn(table, "sinusoid", view, ig, fg, jax.random.key(ekey), "amp")
    assert -0.2 <= amp <= 0.2

    def step(v):
        out = act_a(jax.random.key(0), jax.random.key(ekey), v, hid, ig, fg)
        return int(out.kind[0]), np.asarray(out.vec[0], np.float64)

    path, intents = simulate(step, view, 320)
    assert all(kind == MOVE for kind, _ in intents)
    to_target = -start / np.linalg.norm(start)
    dist = np.linalg.norm(path, axis=1)
    first = dist > 0.3
    mean_dir = np.mean([v / np.linalg.norm(v) for (_, v), f in zip(intents, first) if f], axis=0)
    assert np.dot(mean_dir / np.linalg.norm(mean_dir), to_target) > math.cos(math.radians(20))  # on average, at the target
    assert dist.min() < 0.05  # it gets there (and, with no collision here, hovers about)
    arrive = int(np.argmax(dist < 0.05))
    assert np.all(dist[20:arrive:20] < dist[:arrive - 20:20])  # closing in all the way
    axis = start / np.linalg.norm(start)
    lateral = path @ np.array([-axis[1], axis[0]])
    reach = dist > 0.25  # before the wave tapers off
    assert np.max(np.abs(lateral[reach])) > 0.3 * abs(amp)  # the path deviates from the straight line
    if abs(amp) > 0.05:
        assert np.max(np.abs(lateral[reach])) > 0.02


def test_sinusoid_draws_differ_per_attacker(attackers):
    table, _ = attackers
    view = make_view([{"pos": (0.5, 0.5)}] * 3, [{"pos": (0.0, 0.0)}], n=3, m=1)
    ig, fg = jnp.zeros((3, 0), jnp.int32), jnp.zeros((3, 0), jnp.float32)
    cp = table.programs[0]
    amps = []
    for i in range(3):
        interp = reference._Interp(cp, reference.observe(view, i), jax.random.fold_in(jax.random.key(0), i),
                                   jax.random.fold_in(jax.random.key(7), i))
        interp.run(np.asarray(ig[i]), np.asarray(fg[i]))
        amps.append(float(interp.env["amp"]))
    assert len(set(amps)) == 3
