"""A vectorised NumPy simulator of the engagement: what a user would write instead of hdsl.

The same model as runtime/sim.py (docs/simulator.md): launch, controller,
dynamics, collisions, termination. Arrays run over (episodes, agents); the 11
shipped heuristics and the sinusoid attacker are written by hand in NumPy,
vectorised over agents of all episodes. Agents are grouped by heuristic with
index arrays (np.nonzero of hid == h among the living agents of running
episodes) and each heuristic is computed only for its own agents: with 11
heuristics that is ~1x the work of one, where computing all 11 for every agent
and selecting by hid would be ~11x (measured on this 2-core CPU, same outcomes
both ways: grouping is 1.2x faster at 64 episodes of 5x8, 3-4x at 2,048 episodes
of 5x8 and 10x15). Finished episodes are frozen by masks and
compacted away once 5% of the rows are done, so early termination saves work.

Parameters decode from the chromosome's genes exactly as compiled .hdsl does
(int: lo + |g| mod (hi - lo + 1); float: lo + (hi - lo) clip(u, 0, 1)), with the
ranges written out here by hand (`PARAMS`; a test checks them against the
compiled table), so the same chromosome is the same team.

Randomness: `rng="numpy"` (default, what a user would do) draws the launch and
the per-episode draws (circle's radius, the sinusoid's amplitude and wave count)
from a NumPy Generator. `rng="jax"` takes them from the JAX simulator's keys
instead (same key derivation: episode key -> split(5) -> launch / per-team
ekeys -> fold_in(agent) -> fold_in(site)), so that the two simulators can be
held against each other episode by episode; the arithmetic stays NumPy
float32, so they agree to float32 rounding, except where a rounding difference
flips a near-tie (a collision at the reach threshold, a rank tie).

    sim = NumpySim(config)
    out = sim.run(chromosomes, n_episodes, seed=0)             # rng="numpy"
    out = sim.run(chromosomes, keys=episode_keys, rng="jax")   # the JAX sim's episodes
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

f32 = np.float32
PI = f32(math.pi)
TWO_PI = f32(2 * math.pi)
_HUGE = f32(1e30)
_BIG = f32(1e30)
SEEK, MOVE, STEER = 0, 1, 2
RUNNING, REDS_DESTROYED, TARGET_HIT, BLUES_DESTROYED, TIMEOUT = 0, 1, 2, 3, 4

# The shipped heuristics in table order (heuristics/__init__.py PAPER_ORDER), with
# their parameters (name, type, lo, hi) in declaration order.
PARAMS = {
    "straight": [("bend", "float", -3.14159, 3.14159)],
    "chase": [("pick", "int", 0, 4)],
    "circle": [("direction", "int", 0, 1), ("spread", "float", 0.0, 0.25)],
    "predictive_interception": [("pick", "int", 0, 4), ("lead", "float", 0.0, 2.0)],
    "rotation_patrol": [("size", "float", 0.1, 0.6), ("orientation", "float", 0.0, 3.14159),
                        ("phase", "float", 0.0, 6.28318)],
    "zone_defense": [("zones", "int", 2, 8), ("radius", "float", 0.2, 0.7), ("offset", "int", 0, 7)],
    "defensive_perimeter": [("radius", "float", 0.15, 0.7), ("sides", "int", 0, 6), ("breach", "float", 0.0, 0.5)],
    "dynamic_positioning": [("depth", "float", 0.1, 0.9), ("engage", "float", 0.05, 0.5)],
    "threat_level_assessment": [("pick", "int", 0, 4), ("horizon", "float", 0.0, 3.0)],
    "adaptive_patrol_radius": [("margin", "float", 0.0, 0.4), ("min_radius", "float", 0.05, 0.4),
                               ("direction", "int", 0, 1)],
    "threat_weighted_positioning": [("zones", "int", 2, 8), ("zone", "int", 0, 7), ("weight", "float", 0.0, 1.0),
                                    ("radius", "float", 0.2, 0.8)],
}
NAMES = tuple(PARAMS)
# random call sites of the draws (the checker numbers random calls from 1 in program order)
CIRCLE_SITE = 1
SINUSOID_SITES = (1, 2)  # amp, waves


def decode_params(name: str, igenes: np.ndarray, fgenes: np.ndarray) -> dict[str, np.ndarray]:
    """Parameter values of heuristic `name` from genes (..., n_int) / (..., n_float)."""
    out, ni, nf = {}, 0, 0
    for pname, kind, lo, hi in PARAMS[name]:
        if kind == "int":
            out[pname] = (lo + np.mod(np.abs(igenes[..., ni]), hi - lo + 1)).astype(np.int32)
            ni += 1
        else:
            out[pname] = (f32(lo) + f32(hi - lo) * np.clip(fgenes[..., nf], f32(0), f32(1))).astype(np.float32)
            nf += 1
    return out


# ---------------------------------------------------------------- small vector helpers (last axis = x, y)


def _norm(v):
    return np.sqrt(v[..., 0] * v[..., 0] + v[..., 1] * v[..., 1])


def _unit(v):
    n = _norm(v)
    ok = n > 0
    return np.where(ok[..., None], v / np.where(ok, n, f32(1))[..., None], f32(0))


def _perp(v):
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def _from_angle(a):
    return np.stack([np.cos(a), np.sin(a)], axis=-1)


def _div(a, b):
    ok = b != 0
    with np.errstate(all="ignore"):
        r = np.where(ok, a / np.where(ok, b, f32(1)), f32(0))
    return np.nan_to_num(r, nan=0.0, posinf=_BIG, neginf=-_BIG).astype(np.float32)


def _wrap(a):
    return (np.mod(a + PI, TWO_PI) - PI).astype(np.float32)


def _atan2(y, x):
    ok = (x != 0) | (y != 0)
    return np.where(ok, np.arctan2(y, np.where(ok, x, f32(1))), f32(0)).astype(np.float32)


def _take(a, idx):
    """a (K, M, ...) rows idx (K,): a[k, idx[k]]."""
    return a[np.arange(a.shape[0]), idx]


def _rank_pick(key, member, k):
    """Index (K,) of the k-th member (0-based, clipped) in ascending (key, index) order, and (K,) whether any."""
    keyed = np.where(member, key, np.inf)
    order = np.argsort(keyed, axis=1, kind="stable")
    n = member.sum(axis=1)
    kk = np.clip(k, 0, np.maximum(n - 1, 0))
    return order[np.arange(key.shape[0]), kk], n > 0


def _argmin(key, member):
    keyed = np.where(member, key, np.inf)
    return np.argmin(keyed, axis=1), member.any(axis=1)


def _intercept(p_pos, s, r_pos, r_vel):
    """Where a pursuer at p_pos flying at speed s meets r (the DSL's `intercept`)."""
    with np.errstate(all="ignore"):
        d = r_pos - p_pos
        v = r_vel
        a = (v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1]) - s * s
        b = f32(2) * (d[:, 0] * v[:, 0] + d[:, 1] * v[:, 1])
        c = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
        disc = b * b - f32(4) * a * c
        sq = np.sqrt(np.maximum(disc, f32(0)))
        lin = np.abs(a) < 1e-9
        t_lin = _div(-c, b)
        a_safe = np.where(lin, f32(1), a)
        t1 = (-b - sq) / (f32(2) * a_safe)
        t2 = (-b + sq) / (f32(2) * a_safe)
        t1 = np.where(t1 > 0, t1, _BIG)
        t2 = np.where(t2 > 0, t2, _BIG)
        t_quad = np.where(disc >= 0, np.minimum(t1, t2), _BIG)
        t = np.where(lin, np.where(t_lin > 0, t_lin, _BIG), t_quad)
        t = np.where(t < _BIG, t, _norm(d) / np.maximum(s, f32(1e-6)))
        out = r_pos + v * t[:, None]
    return np.nan_to_num(out, nan=0.0, posinf=_BIG, neginf=-_BIG).astype(np.float32)


def _orbit(pos, target, radius, direction, max_speed):
    rel = pos - target
    ur = _unit(rel)
    sense = np.where(direction == 0, f32(1), f32(-1))
    tangent = _perp(ur) * sense[:, None]
    correction = ur * np.clip((radius - _norm(rel)) * f32(5), f32(-1), f32(1))[:, None]
    return _unit(tangent + correction) * max_speed


# ---------------------------------------------------------------- the heuristics, by hand


@dataclass
class Group:
    """The agents of one heuristic at one step (K of them), with what they see."""

    pos: np.ndarray  # (K, 2)
    spawn_heading: np.ndarray  # (K,)
    slot: np.ndarray  # (K,) int
    squad_size: np.ndarray  # (K,) int
    foe_pos: np.ndarray | None  # (K, R, 2)
    foe_vel: np.ndarray | None  # (K, R, 2)
    foe_alive: np.ndarray | None  # (K, R)
    allocated: np.ndarray | None  # (K, R)
    p: dict  # parameter values (K,)
    draw: np.ndarray | None  # (K,) the circle's drawn uniform
    target: np.ndarray  # (2,)
    t: np.float32  # seconds
    max_speed: np.float32


def h_straight(g: Group):
    return MOVE, _from_angle(g.spawn_heading + g.p["bend"]) * g.max_speed


def h_chase(g: Group):
    d = _norm(g.foe_pos - g.pos[:, None, :])
    idx, has = _rank_pick(d, g.allocated, g.p["pick"])
    return SEEK, np.where(has[:, None], _take(g.foe_pos, idx), g.target)


def h_circle(g: Group):
    radius = f32(0.35) + g.draw * g.p["spread"]
    return MOVE, _orbit(g.pos, g.target, radius, g.p["direction"], g.max_speed)


def h_predictive_interception(g: Group):
    d = _norm(g.foe_pos - g.pos[:, None, :])
    idx, has = _rank_pick(d, g.allocated, g.p["pick"])
    q_pos = np.where(has[:, None], _take(g.foe_pos, idx), g.target)
    q_vel = np.where(has[:, None], _take(g.foe_vel, idx), f32(0))
    eta = _norm(g.pos - q_pos) / max(g.max_speed, f32(1e-6))
    return SEEK, q_pos + q_vel * eta[:, None] * g.p["lead"][:, None]


def h_rotation_patrol(g: Group):
    size = g.p["size"]
    rate = f32(0.6) * g.max_speed / size
    s = rate * g.t + g.p["phase"] + f32(0.4)
    sn = np.sin(s)
    local = np.stack([sn, sn * np.cos(s)], axis=-1) * size[:, None]
    c, sa = np.cos(g.p["orientation"]), np.sin(g.p["orientation"])
    rot = np.stack([c * local[:, 0] - sa * local[:, 1], sa * local[:, 0] + c * local[:, 1]], axis=-1)
    return SEEK, g.target + rot


def _sector_members(g: Group, middle, width, strict: bool):
    rel = g.foe_pos - g.target
    off = np.abs(_wrap(_atan2(rel[..., 1], rel[..., 0]) - middle[:, None]))
    half = (width / f32(2))[:, None]
    inside = off < half if strict else off <= half
    return g.allocated & inside


def h_zone_defense(g: Group):
    zones = g.p["zones"]
    width = (f32(2) * PI) / zones.astype(np.float32)
    zone = np.mod(g.slot + g.p["offset"], zones)
    middle = (zone.astype(np.float32) + f32(0.5)) * width
    inside = _sector_members(g, middle, width, strict=True)
    idx, has = _argmin(_norm(g.foe_pos - g.target), inside)
    sweep = middle + np.sin(f32(0.8) * g.t) * width * f32(0.4)
    post = g.target + _from_angle(sweep) * g.p["radius"][:, None]
    return SEEK, np.where(has[:, None], _take(g.foe_pos, idx), post)


def h_defensive_perimeter(g: Group):
    radius, sides = g.p["radius"], g.p["sides"]
    n = np.maximum(sides, 3).astype(np.float32)
    a = f32(2) * PI * g.slot.astype(np.float32) / np.maximum(g.squad_size, 1).astype(np.float32) + f32(0.3) * g.t
    seg = f32(2) * PI / n
    polygon = _div(radius * np.cos(PI / n), np.cos(np.mod(a, seg) - seg / f32(2)))
    r = np.where(sides < 3, radius, polygon)
    station = g.target + _from_angle(a) * r[:, None]
    breached = g.foe_alive & (_norm(g.foe_pos - g.target) < (radius + g.p["breach"])[:, None])
    d = g.foe_pos - g.pos[:, None, :]
    idx, has = _argmin(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1], breached)
    return SEEK, np.where(has[:, None], _take(g.foe_pos, idx), station)


def h_dynamic_positioning(g: Group):
    m = np.maximum(_norm(g.foe_pos - g.target), f32(0.05))
    alloc = g.allocated
    weighted = np.sum(np.where(alloc[..., None], g.foe_pos / m[..., None], f32(0)), axis=1)
    weight = np.sum(np.where(alloc, f32(1) / m, f32(0)), axis=1)
    centroid = np.where((weight > 0)[:, None], _div(weighted, weight[:, None]), g.target)
    post = g.target + (centroid - g.target) * g.p["depth"][:, None]
    d = g.foe_pos - g.pos[:, None, :]
    idx, has = _argmin(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1], alloc)
    foe = _take(g.foe_pos, idx)
    close = has & (_norm(foe - g.pos) < g.p["engage"])
    return SEEK, np.where(close[:, None], foe, post)


def h_threat_level_assessment(g: Group):
    to_target = g.target - g.foe_pos
    u = _unit(to_target)
    closing = g.foe_vel[..., 0] * u[..., 0] + g.foe_vel[..., 1] * u[..., 1]
    key = _norm(g.foe_pos - g.target) - g.p["horizon"][:, None] * closing
    idx, has = _rank_pick(key, g.allocated, g.p["pick"])
    q_pos = np.where(has[:, None], _take(g.foe_pos, idx), g.target)
    q_vel = np.where(has[:, None], _take(g.foe_vel, idx), f32(0))
    return SEEK, _intercept(g.pos, g.max_speed, q_pos, q_vel)


def h_adaptive_patrol_radius(g: Group):
    dist = _norm(g.foe_pos - g.target)
    alloc = g.allocated
    has = alloc.any(axis=1)
    closest = np.where(has, np.min(np.where(alloc, dist, _BIG), axis=1), f32(0))
    radius = np.where(has, np.maximum(closest - g.p["margin"], g.p["min_radius"]), g.p["min_radius"])
    return MOVE, _orbit(g.pos, g.target, radius, g.p["direction"], g.max_speed)


def h_threat_weighted_positioning(g: Group):
    zones = g.p["zones"]
    width = (f32(2) * PI) / zones.astype(np.float32)
    middle = (np.mod(g.p["zone"] + g.slot, zones).astype(np.float32) + f32(0.5)) * width
    centre = g.target + _from_angle(middle) * g.p["radius"][:, None]
    mine = _sector_members(g, middle, width, strict=False)
    idx, has = _argmin(_norm(g.foe_pos - g.target), mine)
    threat = _take(g.foe_pos, idx)
    return SEEK, np.where(has[:, None], centre + (threat - centre) * g.p["weight"][:, None], centre)


HEURISTICS = {
    "straight": h_straight, "chase": h_chase, "circle": h_circle,
    "predictive_interception": h_predictive_interception, "rotation_patrol": h_rotation_patrol,
    "zone_defense": h_zone_defense, "defensive_perimeter": h_defensive_perimeter,
    "dynamic_positioning": h_dynamic_positioning, "threat_level_assessment": h_threat_level_assessment,
    "adaptive_patrol_radius": h_adaptive_patrol_radius, "threat_weighted_positioning": h_threat_weighted_positioning,
}
_NEEDS_FOES = {n for n in NAMES if n not in ("straight", "circle", "rotation_patrol")}


def sinusoid(pos, speed, spawn_pos, amp, waves, target):
    """The sinusoid attacker for every red at once (leading axes anything)."""
    home = spawn_pos - target
    span = np.maximum(_norm(home), f32(0.001))
    axis = _unit(home)
    rel = pos - target
    ahead = np.maximum(rel[..., 0] * axis[..., 0] + rel[..., 1] * axis[..., 1] - f32(0.05), f32(0))
    taper = np.minimum(ahead / f32(0.2), f32(1))
    wave = amp * np.sin(f32(2) * PI * waves * ahead / span) * taper
    aim = target + axis * ahead[..., None] + _perp(axis) * wave[..., None]
    return _unit(aim - pos) * speed[..., None]


# ---------------------------------------------------------------- controller and dynamics (all agents at once)


def to_action(kind, vec, pos, heading, speed, min_speed, max_speed, turn_rate, dt):
    vec = np.clip(vec, -_HUGE, _HUGE)
    vx, vy = vec[..., 0], vec[..., 1]
    seek, move = kind == SEEK, kind == MOVE
    with np.errstate(all="ignore"):
        dx = np.clip(np.where(seek, vx - pos[..., 0], vx), -_HUGE, _HUGE)
        dy = np.clip(np.where(seek, vy - pos[..., 1], vy), -_HUGE, _HUGE)
        m = np.maximum(np.abs(dx), np.abs(dy))
        zero = m == 0
        m = np.where(zero, f32(1), m)
        dx, dy = dx / m, dy / m
        hx, hy = np.cos(heading), np.sin(heading)
        c = hx * dy - hy * dx
        k = hx * dx + hy * dy
        denom = k * (f32(turn_rate) * f32(dt))
        ahead = (k > 0) & (denom > 0)
        prop = np.clip(c / np.where(ahead, denom, f32(1)), f32(-1), f32(1))
        turn = np.where(zero, f32(0), np.where(ahead, prop, np.where(c < 0, f32(-1), f32(1))))
        mv = np.maximum(np.abs(vx), np.abs(vy))
        ms = np.where(mv > 0, mv, f32(1))
        mag = mv * np.sqrt((vx / ms) ** 2 + (vy / ms) ** 2)
        wanted = np.where(seek, f32(max_speed), np.maximum(np.minimum(mag, f32(max_speed)), f32(min_speed)))
        accel = np.clip(np.clip(wanted - speed, -_HUGE, _HUGE) / f32(dt), f32(-1), f32(1))
    steer = ~(seek | move)
    turn = np.where(steer, np.clip(vx, f32(-1), f32(1)), turn)
    accel = np.where(steer, np.clip(vy, f32(-1), f32(1)), accel)
    return turn.astype(np.float32), accel.astype(np.float32)


def apply_action(turn, accel, pos, heading, speed, min_speed, max_speed, turn_rate, dt):
    turn = np.clip(turn, f32(-1), f32(1))
    accel = np.clip(accel, f32(-1), f32(1))
    theta = _wrap(heading + f32(turn_rate) * turn * f32(dt))
    v = np.maximum(np.minimum(speed + accel * f32(dt), f32(max_speed)), f32(min_speed))
    return pos + _from_angle(theta) * (v * f32(dt))[..., None], theta, v.astype(np.float32)


# ---------------------------------------------------------------- launch


def assign_red_groups(bearing, group_sizes):
    """(group, slot, size) (E, R): reds in bearing order (ties by index) cut into runs of group_sizes (E, G)."""
    e, r = bearing.shape
    order = np.argsort(bearing, axis=1, kind="stable")
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.broadcast_to(np.arange(r), (e, r)), axis=1)
    sizes = np.maximum(group_sizes, 0)
    ends = np.cumsum(sizes, axis=1)
    g = sizes.shape[1]
    group = np.minimum(np.sum(rank[:, :, None] >= ends[:, None, :], axis=2), g - 1)
    slot = rank - np.take_along_axis(ends - sizes, group, axis=1)
    size = np.sum(group[:, :, None] == group[:, None, :], axis=2)
    return group.astype(np.int32), slot.astype(np.int32), size.astype(np.int32)


def squad_slots(squad):
    n = squad.shape[1]
    same = squad[:, :, None] == squad[:, None, :]
    before = np.arange(n)[None, :] < np.arange(n)[:, None]
    return np.sum(same & before, axis=2).astype(np.int32), np.sum(same, axis=2).astype(np.int32)


# ---- JAX's threefry PRNG in NumPy (jax_threefry_partitionable = True, the default since JAX 0.5), so the
# NumPy simulator can replay the JAX simulator's episodes without compiling anything.


def _rotl(x, d):
    return (x << np.uint32(d)) | (x >> np.uint32(32 - d))


def threefry2x32(k1, k2, x1, x2):
    """The Threefry-2x32 hash (20 rounds), elementwise over uint32 arrays."""
    k1, k2, x1, x2 = (np.asarray(v, np.uint32) for v in (k1, k2, x1, x2))
    k1, k2, x1, x2 = np.broadcast_arrays(k1, k2, x1, x2)
    ks = [k1, k2, k1 ^ k2 ^ np.uint32(0x1BD11BDA)]
    rot = [(13, 15, 26, 6), (17, 29, 16, 24)]
    with np.errstate(over="ignore"):
        x = [x1 + ks[0], x2 + ks[1]]
        for i in range(5):
            for r in rot[i % 2]:
                x[0] = x[0] + x[1]
                x[1] = _rotl(x[1], r) ^ x[0]
            x[0] = x[0] + ks[(i + 1) % 3]
            x[1] = x[1] + ks[(i + 2) % 3] + np.uint32(i + 1)
    return x[0], x[1]


def key_split(key, n: int):
    """jax.random.split(key, n) on raw keys (..., 2) -> (..., n, 2)."""
    k1, k2 = key[..., 0:1], key[..., 1:2]
    b1, b2 = threefry2x32(k1, k2, np.zeros(n, np.uint32), np.arange(n, dtype=np.uint32))
    return np.stack([b1, b2], axis=-1)


def key_fold_in(key, data):
    """jax.random.fold_in(key, data) on raw keys (..., 2); data broadcasts against key[..., 0]."""
    b1, b2 = threefry2x32(key[..., 0], key[..., 1], np.zeros_like(np.asarray(data, np.uint32)),
                         np.asarray(data, np.uint32))
    return np.stack([b1, b2], axis=-1)


def key_uniform(key, shape=()):
    """jax.random.uniform(key, shape, float32) on raw keys (..., 2) -> (..., *shape)."""
    n = int(np.prod(shape))
    lo = np.arange(n, dtype=np.uint32).reshape(shape) if shape else np.zeros((), np.uint32)
    pad = (1,) * len(shape)
    k1 = key[..., 0].reshape(key.shape[:-1] + pad)
    k2 = key[..., 1].reshape(key.shape[:-1] + pad)
    b1, b2 = threefry2x32(k1, k2, np.zeros_like(lo), lo)
    bits = ((b1 ^ b2) >> np.uint32(9)) | np.uint32(0x3F800000)
    return np.maximum(f32(0), bits.view(np.float32) - f32(1))


def jax_draws(keys, n_reds: int, n_blues: int):
    """The launch and per-episode uniforms of the JAX simulator's episodes `keys` (E,),
    computed with the NumPy threefry above: (u_red (E, R, 3), u_blue (E, N), circle
    (E, N), amp (E, R), waves (E, R)), the last three mapped as the programs map them
    (circle: uniform(-1, 1); amp: uniform(-0.2, 0.2); waves: uniform(1, 4)).

    Key tree (runtime/sim.py, compiler/prelude.py): episode key -> split(5): red launch,
    blue launch, step root, blue ekey, red ekey; agent i's ekey = fold_in(team ekey, i);
    a draw at random call site s = uniform(fold_in(agent ekey, s))."""
    import jax

    if not jax.config.jax_threefry_partitionable:
        raise RuntimeError("jax_draws replays jax_threefry_partitionable=True keys only")
    raw = np.asarray(jax.random.key_data(keys), np.uint32).reshape(-1, 2)
    k = key_split(raw, 5)  # (E, 5, 2)
    u_red = key_uniform(k[:, 0], (n_reds, 3))
    u_blue = key_uniform(k[:, 1], (n_blues,))

    def site(ekey, n, s):
        agent = key_fold_in(ekey[:, None, :], np.arange(n, dtype=np.uint32)[None, :])  # (E, n, 2)
        return key_uniform(key_fold_in(agent, s))

    circle = site(k[:, 3], n_blues, CIRCLE_SITE)
    amp = site(k[:, 4], n_reds, SINUSOID_SITES[0])
    waves = site(k[:, 4], n_reds, SINUSOID_SITES[1])
    return (u_red, u_blue, f32(-1) + f32(2) * circle, f32(-0.2) + (f32(0.2) - f32(-0.2)) * amp,
            f32(1) + f32(3) * waves)


def numpy_draws(rng: np.random.Generator, n_episodes: int, n_reds: int, n_blues: int):
    u_red = rng.random((n_episodes, n_reds, 3), dtype=np.float32)
    u_blue = rng.random((n_episodes, n_blues), dtype=np.float32)
    circle = f32(-1) + f32(2) * rng.random((n_episodes, n_blues), dtype=np.float32)
    amp = f32(-0.2) + (f32(0.2) - f32(-0.2)) * rng.random((n_episodes, n_reds), dtype=np.float32)
    waves = f32(1) + f32(3) * rng.random((n_episodes, n_reds), dtype=np.float32)
    return u_red, u_blue, circle, amp, waves


# ---------------------------------------------------------------- the simulator


@dataclass
class Outcomes:
    win: np.ndarray  # (E,) bool
    steps: np.ndarray  # (E,) int
    cause: np.ndarray  # (E,) int
    reds_destroyed: np.ndarray
    blues_lost: np.ndarray


class NumpySim:
    """Batched engagements in NumPy. Only the sinusoid attacker (every red runs it)."""

    def __init__(self, config):
        self.config = config
        if config.red_program not in (None, "sinusoid") and not str(config.red_program).endswith("sinusoid.hdsl"):
            raise ValueError("the NumPy simulator implements only the sinusoid attacker")

    # -------------------------------------------------------------- launch

    def launch(self, hid, warehouse, igenes, fgenes, squad, group_sizes, draws):
        """The state dict of E episodes. Chromosome fields carry a leading (E,) axis."""
        cfg = self.config
        u_red, u_blue, circle, amp, waves = draws
        e, r = u_red.shape[:2]
        target = np.asarray(cfg.target, np.float32)
        lo, hi = cfg.red_spawn_radius
        bearing = TWO_PI * u_red[..., 0]
        radius = lo + (hi - lo) * u_red[..., 1]
        if cfg.red_ring_reds is not None:  # the ring widens as sqrt(present / red_ring_reds) beyond that many reds
            n_present = np.sum(np.maximum(group_sizes, 0), axis=1).astype(np.float32)  # (E,)
            widen = np.sqrt(np.maximum(n_present / f32(cfg.red_ring_reds), f32(1)))
            radius = (radius * widen[:, None]).astype(np.float32)
        rpos = (target + radius[..., None] * _from_angle(bearing)).astype(np.float32)
        present = np.arange(r)[None, :] < np.sum(np.maximum(group_sizes, 0), axis=1)[:, None]
        group, _, _ = assign_red_groups(np.where(present, bearing, f32(4 * math.pi)), group_sizes)
        houses = np.asarray(cfg.warehouses, np.float32)
        bpos = houses[np.mod(warehouse, houses.shape[0])]
        slot, size = squad_slots(squad)
        s = dict(
            bp=bpos, bh=_wrap(TWO_PI * u_blue), bv=np.full(hid.shape, cfg.blue_min_speed, np.float32),
            ba=squad >= 0, b_spawn_h=None, slot=slot, size=size, squad=squad, hid=hid,
            rp=rpos, rh=_wrap(bearing + PI), rv=(cfg.red_min_speed + (cfg.red_max_speed - cfg.red_min_speed)
                                                 * u_red[..., 2]).astype(np.float32),
            ra=present, r_spawn=rpos.copy(), r_group=group, amp=amp, waves=waves, circle=circle,
            target_alive=np.ones(e, bool), reds_destroyed=np.zeros(e, np.int32), ids=np.arange(e),
        )
        s["b_spawn_h"] = s["bh"].copy()
        # parameters, decoded once per episode, for every agent and every heuristic
        s["params"] = {name: decode_params(name, igenes, fgenes) for name in NAMES}
        return s

    # -------------------------------------------------------------- one step

    def _intents(self, s, t_seconds):
        cfg = self.config
        e, n = s["hid"].shape
        kind = np.zeros((e, n), np.int32)
        vec = np.zeros((e, n, 2), np.float32)
        target = np.asarray(cfg.target, np.float32)
        rvel = s["rv"][..., None] * _from_angle(s["rh"])
        live = s["ba"]
        max_speed = f32(cfg.blue_max_speed)
        for h, name in enumerate(NAMES):
            ei, ai = np.nonzero(live & (s["hid"] == h))
            if ei.size == 0:
                continue
            foes = name in _NEEDS_FOES
            g = Group(
                pos=s["bp"][ei, ai], spawn_heading=s["b_spawn_h"][ei, ai], slot=s["slot"][ei, ai],
                squad_size=s["size"][ei, ai],
                foe_pos=s["rp"][ei] if foes else None, foe_vel=rvel[ei] if foes else None,
                foe_alive=s["ra"][ei] if foes else None,
                allocated=(s["ra"][ei] & (s["r_group"][ei] == s["squad"][ei, ai][:, None])) if foes else None,
                p={k: v[ei, ai] for k, v in s["params"][name].items()},
                draw=s["circle"][ei, ai] if name == "circle" else None,
                target=target, t=t_seconds, max_speed=max_speed,
            )
            k, v = HEURISTICS[name](g)
            kind[ei, ai] = k
            vec[ei, ai] = np.clip(np.nan_to_num(v, nan=0.0, posinf=1e6, neginf=-1e6), -1e6, 1e6)
        return kind, vec

    def step(self, s, t: int):
        """Advance every row of s by one step (rows are running episodes)."""
        cfg = self.config
        dt = f32(cfg.dt)
        t_seconds = f32(t) * dt
        kind, vec = self._intents(s, t_seconds)
        turn, accel = to_action(kind, vec, s["bp"], s["bh"], s["bv"], cfg.blue_min_speed, cfg.blue_max_speed,
                                cfg.blue_turn_rate, dt)
        bp, bh, bv = apply_action(turn, accel, s["bp"], s["bh"], s["bv"], cfg.blue_min_speed, cfg.blue_max_speed,
                                  cfg.blue_turn_rate, dt)
        target = np.asarray(cfg.target, np.float32)
        rvec = sinusoid(s["rp"], s["rv"], s["r_spawn"], s["amp"], s["waves"], target)
        turn, accel = to_action(np.full(s["ra"].shape, MOVE), rvec, s["rp"], s["rh"], s["rv"], cfg.red_min_speed,
                                cfg.red_max_speed, cfg.red_turn_rate, dt)
        rp, rh, rv = apply_action(turn, accel, s["rp"], s["rh"], s["rv"], cfg.red_min_speed, cfg.red_max_speed,
                                  cfg.red_turn_rate, dt)
        ba, ra = s["ba"], s["ra"]
        before = (s["bp"], s["rp"])  # every agent's position before the move (the swept test's start)
        s["bp"] = np.where(ba[..., None], bp, s["bp"])
        s["bh"] = np.where(ba, bh, s["bh"])
        s["bv"] = np.where(ba, bv, s["bv"])
        s["rp"] = np.where(ra[..., None], rp, s["rp"])
        s["rh"] = np.where(ra, rh, s["rh"])
        s["rv"] = np.where(ra, rv, s["rv"])
        self._collide(s, before)

    def _collide(self, s, before=None):
        """Blue-red contacts, then strikes on the target (collision_order says which first).

        before: (blue, red) positions before this step's move; with collision_test
        "swept" the blue-red test is at each pair's closest approach over the step."""
        cfg = self.config
        pair = f32(cfg.blue_radius + cfg.red_radius)
        strike = f32(cfg.red_radius + cfg.target_radius)
        target = np.asarray(cfg.target, np.float32)
        ba, ra = s["ba"], s["ra"]

        swept = cfg.collision_test == "swept" and before is not None

        def intercepts(red_alive):
            d = s["bp"][:, :, None, :] - s["rp"][:, None, :, :]  # (E, N, R, 2)
            if swept:  # closest approach of the pair's relative motion d0 -> d over the step
                d0 = before[0][:, :, None, :] - before[1][:, None, :, :]
                dd = d - d0
                den = dd[..., 0] * dd[..., 0] + dd[..., 1] * dd[..., 1]
                num = -(d0[..., 0] * dd[..., 0] + d0[..., 1] * dd[..., 1])
                u = np.clip(num / np.maximum(den, f32(1e-12)), f32(0), f32(1))
                d = d0 + u[..., None] * dd
            hit = ((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) <= pair * pair) & ba[:, :, None] & red_alive[:, None, :]
            return hit.any(axis=2), hit.any(axis=1)

        def strikes(red_alive):
            d = s["rp"] - target
            return red_alive & ((d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) <= strike * strike) \
                & s["target_alive"][:, None]

        if cfg.collision_order == "target_first":
            at_target = strikes(ra)
            ra = ra & ~at_target
            blue_hit, red_hit = intercepts(ra)
            ra = ra & ~red_hit
        else:
            blue_hit, red_hit = intercepts(ra)
            ra = ra & ~red_hit
            at_target = strikes(ra)
            ra = ra & ~at_target
        s["ba"] = ba & ~blue_hit
        s["ra"] = ra
        s["target_alive"] = s["target_alive"] & ~at_target.any(axis=1)
        s["reds_destroyed"] = s["reds_destroyed"] + red_hit.sum(axis=1, dtype=np.int32)

    # -------------------------------------------------------------- whole batches

    def run(self, chromosomes, n_episodes: int | None = None, *, seed: int = 0, keys=None, rng: str = "numpy",
            record: bool = False):
        """E episodes; chromosome fields with a leading (E,) axis (or one chromosome
        for all: no leading axis). rng="jax" needs `keys` (E,), the JAX episode keys.
        Returns Outcomes (and, with record=True, the per-step states of every episode)."""
        cfg = self.config
        f = {k: np.asarray(getattr(chromosomes, k)) for k in ("hid", "warehouse", "igenes", "fgenes", "squad",
                                                               "group_sizes")}
        n_reds = int(chromosomes.n_reds)
        if rng == "jax":
            n_episodes = len(keys)
        if f["hid"].ndim == 1:
            f = {k: np.broadcast_to(v, (n_episodes,) + v.shape) for k, v in f.items()}
        e, n_blues = f["hid"].shape
        draws = (jax_draws(keys, n_reds, n_blues) if rng == "jax"
                 else numpy_draws(np.random.default_rng(seed), e, n_reds, n_blues))
        s = self.launch(f["hid"], f["warehouse"], f["igenes"], f["fgenes"], f["squad"], f["group_sizes"], draws)
        out = Outcomes(np.zeros(e, bool), np.zeros(e, np.int32), np.zeros(e, np.int32), np.zeros(e, np.int32),
                       np.zeros(e, np.int32))
        history = [] if record else None
        if record:
            history.append(self._snapshot(s, e))
        running = np.ones(e, bool)
        t = 0
        while s["ids"].size:
            self.step(s, t)
            t += 1
            cause = np.where(~s["target_alive"], TARGET_HIT,
                             np.where(~s["ra"].any(axis=1), REDS_DESTROYED,
                                      np.where(~s["ba"].any(axis=1), BLUES_DESTROYED,
                                               np.where(t >= cfg.t_max, TIMEOUT, RUNNING))))
            ended = (cause != RUNNING) & running[s["ids"]]
            if ended.any():
                ids = s["ids"][ended]
                out.cause[ids] = cause[ended]
                out.win[ids] = cause[ended] == REDS_DESTROYED
                out.steps[ids] = t
                out.reds_destroyed[ids] = s["reds_destroyed"][ended]
                out.blues_lost[ids] = (~s["ba"][ended]).sum(axis=1)
                running[ids] = False
            if record:
                history.append(self._snapshot(s, e))
            # finished rows: frozen at once (nobody in them acts or moves), compacted away once 5% are
            keep = running[s["ids"]]
            if not keep.all():
                if (~keep).mean() >= 0.05 or not keep.any():
                    self._compact(s, keep)
                else:
                    s["ba"] = s["ba"] & keep[:, None]
                    s["ra"] = s["ra"] & keep[:, None]
        return (out, history) if record else out

    @staticmethod
    def _compact(s, keep):
        for k, v in list(s.items()):
            if k == "params":
                s[k] = {h: {p: a[keep] for p, a in d.items()} for h, d in v.items()}
            elif isinstance(v, np.ndarray):
                s[k] = v[keep]

    @staticmethod
    def _snapshot(s, e):
        """Per original episode: positions etc. of the rows still present (others None)."""
        return {int(i): dict(bp=s["bp"][j].copy(), bh=s["bh"][j].copy(), bv=s["bv"][j].copy(),
                             ba=s["ba"][j].copy(), rp=s["rp"][j].copy(), rh=s["rh"][j].copy(),
                             rv=s["rv"][j].copy(), ra=s["ra"][j].copy())
                for j, i in enumerate(s["ids"])}


__all__ = ["HEURISTICS", "NAMES", "PARAMS", "NumpySim", "Outcomes", "decode_params", "jax_draws", "sinusoid"]
