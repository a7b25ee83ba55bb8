# hdsl prelude: the runtime support every compiled heuristic module carries.
#
# This file is real, importable Python (so it is tested like any module), and
# its text is also copied verbatim into every module `hdslc compile` writes, so
# that a compiled table imports with jax alone. It must therefore import nothing
# but jax, jax.numpy and the standard library.
#
# Conventions: a heuristic function sees ONE agent (scalars, vec2 as shape (2,),
# sets as arrays with a leading member axis and an `alive` membership mask);
# the table vmaps it over agents. Every helper is total: finite in, finite out.

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

_EPS = 1e-9
_BIG = 1e30  # masked-out key for argmin/argmax; finite, so no inf ever appears
_OUT_LIMIT = 1e6  # outputs are clipped to this box
SEEK, MOVE, STEER = 0, 1, 2


class TeamView(NamedTuple):
    """What one team's programs see at a step. Built by the simulator.

    N = own team size, M = opposing team size."""

    pos: jax.Array  # (N, 2)
    vel: jax.Array  # (N, 2)
    heading: jax.Array  # (N,)
    speed: jax.Array  # (N,)
    alive: jax.Array  # (N,) bool
    spawn_pos: jax.Array  # (N, 2)
    spawn_heading: jax.Array  # (N,)
    squad: jax.Array  # (N,) int32: the sub-team each agent belongs to
    slot: jax.Array  # (N,) int32: index of the agent within its sub-team
    squad_size: jax.Array  # (N,) int32: size of the agent's sub-team
    min_speed: jax.Array  # ()
    max_speed: jax.Array  # ()
    turn_rate: jax.Array  # ()
    foe_pos: jax.Array  # (M, 2)
    foe_vel: jax.Array  # (M, 2)
    foe_heading: jax.Array  # (M,)
    foe_speed: jax.Array  # (M,)
    foe_alive: jax.Array  # (M,) bool
    foe_group: jax.Array  # (M,) int32: the sub-team each foe is allocated to
    foe_max_speed: jax.Array  # ()
    target: jax.Array  # (2,)
    t: jax.Array  # ()
    dt: jax.Array  # ()


class Intent(NamedTuple):
    """Per-agent steering intent: kind SEEK (vec = point), MOVE (vec = velocity)
    or STEER (vec = (turn, accel))."""

    kind: jax.Array  # (N,) int32
    vec: jax.Array  # (N, 2)


class Agent(NamedTuple):
    pos: jax.Array  # (2,)
    vel: jax.Array  # (2,)
    heading: jax.Array  # ()
    speed: jax.Array  # ()
    alive: jax.Array  # () bool
    index: jax.Array  # () int32
    max_speed: jax.Array  # ()


class AgentSet(NamedTuple):
    """Members are the rows whose `alive` is true; dead agents are never members."""

    pos: jax.Array  # (K, 2)
    vel: jax.Array  # (K, 2)
    heading: jax.Array  # (K,)
    speed: jax.Array  # (K,)
    alive: jax.Array  # (K,) bool: membership
    index: jax.Array  # (K,) int32
    max_speed: jax.Array  # (K,)


class Me(NamedTuple):
    pos: jax.Array  # (2,)
    vel: jax.Array  # (2,)
    heading: jax.Array  # ()
    speed: jax.Array  # ()
    alive: jax.Array  # () bool
    index: jax.Array  # () int32
    max_speed: jax.Array  # ()
    min_speed: jax.Array  # ()
    turn_rate: jax.Array  # ()
    spawn_pos: jax.Array  # (2,)
    spawn_heading: jax.Array  # ()
    squad: jax.Array  # () int32
    slot: jax.Array  # () int32
    squad_size: jax.Array  # () int32


class Obs(NamedTuple):
    me: Me
    target: jax.Array  # (2,)
    foes: AgentSet  # `reds` for a heuristic, `blues` for an attacker
    allocated: AgentSet  # foes allocated to my sub-team
    mates: AgentSet  # living members of my sub-team, without me
    team: AgentSet  # every living member of my team, me included
    t: jax.Array  # ()
    dt: jax.Array  # ()


def observe(view: TeamView, i) -> Obs:
    """The observation of agent i of a team."""
    n = view.pos.shape[0]
    m = view.foe_pos.shape[0]
    ids = jnp.arange(n, dtype=jnp.int32)
    squad = view.squad[i]
    me = Me(
        pos=view.pos[i], vel=view.vel[i], heading=view.heading[i], speed=view.speed[i],
        alive=view.alive[i], index=jnp.int32(i), max_speed=view.max_speed,
        min_speed=view.min_speed, turn_rate=view.turn_rate,
        spawn_pos=view.spawn_pos[i], spawn_heading=view.spawn_heading[i],
        squad=squad, slot=view.slot[i], squad_size=view.squad_size[i],
    )
    foes = AgentSet(
        view.foe_pos, view.foe_vel, view.foe_heading, view.foe_speed, view.foe_alive,
        jnp.arange(m, dtype=jnp.int32), jnp.broadcast_to(view.foe_max_speed, (m,)),
    )
    team = AgentSet(
        view.pos, view.vel, view.heading, view.speed, view.alive, ids,
        jnp.broadcast_to(view.max_speed, (n,)),
    )
    allocated = foes._replace(alive=view.foe_alive & (view.foe_group == squad))
    mates = team._replace(alive=view.alive & (view.squad == squad) & (ids != i))
    return Obs(me, view.target, foes, allocated, mates, team, view.t, view.dt)


# ---------------------------------------------------------------- params


def _param_float(gene, lo, hi):
    """A float gene u in [0, 1] mapped onto [lo, hi]."""
    return lo + (hi - lo) * jnp.clip(gene, 0.0, 1.0)


def _param_int(gene, lo, hi):
    """An integer gene g >= 0 mapped onto lo..hi by g mod (hi - lo + 1)."""
    return jnp.int32(lo) + jnp.mod(jnp.abs(gene), hi - lo + 1).astype(jnp.int32)


# ---------------------------------------------------------------- arithmetic


def _fin(x):
    """Saturate: NaN -> 0, +-inf -> +-1e30. Applied where an op could overflow."""
    return jnp.nan_to_num(x, nan=0.0, posinf=_BIG, neginf=-_BIG)


def _div(a, b):
    """a / b, and 0 where b == 0."""
    a = jnp.asarray(a, jnp.float32)
    b = jnp.asarray(b, jnp.float32)
    ok = b != 0
    return _fin(jnp.where(ok, a / jnp.where(ok, b, 1.0), 0.0))


def _vdiv(v, b):
    """vec2 / float, and (0, 0) where b == 0."""
    b = jnp.asarray(b, jnp.float32)
    ok = b != 0
    return _fin(jnp.where(ok, v / jnp.where(ok, b, 1.0), 0.0))


def _mod(a, b):
    """Floored modulo (the sign of b); 0 where b == 0."""
    ok = b != 0
    return jnp.where(ok, jnp.mod(a, jnp.where(ok, b, 1)), jnp.zeros_like(a))


def _sqrt(x):
    return jnp.sqrt(jnp.maximum(x, 0.0))


def _log(x):
    return jnp.log(jnp.maximum(x, 1e-30))


def _exp(x):
    return jnp.exp(jnp.minimum(x, 60.0))


def _atan2(y, x):
    """atan2, and 0 at (0, 0)."""
    ok = (x != 0) | (y != 0)
    return jnp.where(ok, jnp.arctan2(y, jnp.where(ok, x, 1.0)), 0.0)


def _wrap_angle(a):
    """An angle wrapped into [-pi, pi)."""
    return jnp.mod(a + math.pi, 2 * math.pi) - math.pi


def _sign(x):
    return jnp.sign(x)


def _floor(x):
    return jnp.clip(jnp.floor(x), -2**31, 2**31 - 1).astype(jnp.int32)


def _round(x):
    return jnp.clip(jnp.round(x), -2**31, 2**31 - 1).astype(jnp.int32)


def _ceil(x):
    return jnp.clip(jnp.ceil(x), -2**31, 2**31 - 1).astype(jnp.int32)


def _clip(x, lo, hi):
    """x limited to [lo, hi]; if lo > hi, the result is lo."""
    return jnp.maximum(jnp.minimum(x, hi), lo)


# ---------------------------------------------------------------- vectors


def _vec(x, y):
    return jnp.stack([jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32)])


def _norm(v):
    return jnp.sqrt(v[0] * v[0] + v[1] * v[1])


def _unit(v):
    """v / |v|, and (0, 0) for the zero vector."""
    n = _norm(v)
    ok = n > 0
    return jnp.where(ok, v / jnp.where(ok, n, 1.0), 0.0)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1]


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def _dist(a, b):
    return _norm(a - b)


def _angle_of(v):
    return _atan2(v[1], v[0])


def _from_angle(a):
    return jnp.stack([jnp.cos(a), jnp.sin(a)])


def _rotate(v, a):
    c, s = jnp.cos(a), jnp.sin(a)
    return jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _perp(v):
    return jnp.stack([-v[1], v[0]])


def _limit(v, m):
    """v shortened to length at most max(m, 0)."""
    n = _norm(v)
    m = jnp.maximum(m, 0.0)
    return jnp.where(n > m, _unit(v) * m, v)


def _lerp(a, b, t):
    return a + (b - a) * t


# ---------------------------------------------------------------- agents and sets


def _null_agent(target):
    """The result of a reduction over an empty set: a dead agent at the target, at rest."""
    z = jnp.float32(0.0)
    return Agent(target, jnp.zeros(2, jnp.float32), z, z, jnp.bool_(False), jnp.int32(-1), z)


def _take_hot(x, hot):
    """The row of x where the one-hot mask `hot` is true (zeros if none): a masked
    sum, which XLA fuses, rather than a gather, which it does not."""
    m = hot.reshape(hot.shape + (1,) * (x.ndim - 1))
    if x.dtype == jnp.bool_:
        return jnp.any(m & x, axis=0)
    return jnp.sum(jnp.where(m, x, jnp.zeros_like(x)), axis=0)


def _pick_hot(s: AgentSet, hot, valid, target) -> Agent:
    a = Agent(*(_take_hot(x, hot) for x in s))
    return _select(valid, a, _null_agent(target))


def _pick(s: AgentSet, idx, valid, target) -> Agent:
    return _pick_hot(s, jnp.arange(s.alive.shape[0]) == idx, valid, target)


def _select(c, a, b):
    """Branch-free `if c then a else b` for any value (scalars, vectors, agents, sets).

    Agents reach here as different records (self, `it`, a reduction's result):
    both sides are recast to one record first; sets of different sizes (say
    team and reds) are padded with non-member rows to the larger size."""
    if hasattr(a, "alive") and (type(a) is not type(b) or jnp.shape(a.alive) != jnp.shape(b.alive)):
        rec = AgentSet if jnp.ndim(a.alive) == 1 else Agent
        a, b = (rec(*(getattr(x, f) for f in rec._fields)) for x in (a, b))
        if rec is AgentSet:
            k = max(a.alive.shape[0], b.alive.shape[0])
            a, b = (AgentSet(*[jnp.concatenate([x, jnp.zeros((k - x.shape[0],) + x.shape[1:], x.dtype)]) for x in s]) for s in (a, b))
    return jax.tree_util.tree_map(lambda x, y: jnp.where(c, x, y), a, b)


def _argmin(s: AgentSet, key, target) -> Agent:
    k = jnp.where(s.alive, key, _BIG)
    ids = jnp.arange(k.shape[0], dtype=jnp.int32)
    idx = jnp.min(jnp.where(s.alive & (k == jnp.min(k)), ids, k.shape[0]))  # the first member at the minimum
    return _pick_hot(s, ids == idx, idx < k.shape[0], target)


def _argmax(s: AgentSet, key, target) -> Agent:
    return _argmin(s, -key, target)


def _nearest(s: AgentSet, p, target) -> Agent:
    d = s.pos - p
    return _argmin(s, d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1], target)


def _rank(s: AgentSet, k, key, target) -> Agent:
    """The k-th member by ascending key (0-based); k is clipped to the members."""
    # Sort-free (XLA's CPU sort is slow for tiny rows): a member's rank is the
    # number of members before it in (key, index) order.
    keyed = jnp.where(s.alive, key, _BIG)
    ids = jnp.arange(keyed.shape[0], dtype=jnp.int32)
    before = (keyed[None, :] < keyed[:, None]) | ((keyed[None, :] == keyed[:, None]) & (ids[None, :] < ids[:, None]))
    rank = jnp.sum((before & s.alive[None, :]).astype(jnp.int32), axis=1)
    n = jnp.sum(s.alive.astype(jnp.int32))
    kk = jnp.clip(k, 0, jnp.maximum(n - 1, 0))
    return _pick_hot(s, s.alive & (rank == kk), n > 0, target)


def _count(s: AgentSet):
    return jnp.sum(s.alive.astype(jnp.int32))


def _filter(s: AgentSet, keep) -> AgentSet:
    return s._replace(alive=s.alive & keep)


def _any(s: AgentSet, pred):
    return jnp.any(s.alive & pred)


def _all(s: AgentSet, pred):
    return jnp.all(jnp.logical_not(s.alive) | pred)


def _sum(s: AgentSet, vals):
    m = s.alive.reshape(s.alive.shape + (1,) * (vals.ndim - 1))
    return _fin(jnp.sum(jnp.where(m, vals, 0.0), axis=0))


def _mean(s: AgentSet, vals):
    n = jnp.sum(s.alive.astype(jnp.float32))
    total = _sum(s, vals)
    return jnp.where(n > 0, total / jnp.maximum(n, 1.0), 0.0)


def _min_of(s: AgentSet, vals):
    """The smallest value over the members; 0 for an empty set."""
    return jnp.where(jnp.any(s.alive), jnp.min(jnp.where(s.alive, vals, _BIG)), 0.0)


def _max_of(s: AgentSet, vals):
    return jnp.where(jnp.any(s.alive), jnp.max(jnp.where(s.alive, vals, -_BIG)), 0.0)


def _intercept(p, r):
    """Where pursuer p, flying straight at p.max_speed, meets r if r keeps its velocity.

    Solves |r.pos + r.vel*t - p.pos| = s*t for the smallest t > 0. Fallback when
    there is no such t (r outruns p, or s == 0): lead by the time p needs to
    reach r's current position, r.pos + r.vel * |r.pos - p.pos| / max(s, 1e-6)."""
    d = r.pos - p.pos
    v = r.vel
    s = p.max_speed
    a = _dot(v, v) - s * s
    b = 2.0 * _dot(d, v)
    c = _dot(d, d)
    disc = b * b - 4.0 * a * c
    sq = _sqrt(disc)
    lin = jnp.abs(a) < 1e-9  # equal speeds: b t + c = 0
    t_lin = _div(-c, b)
    a_safe = jnp.where(lin, 1.0, a)
    t1 = (-b - sq) / (2.0 * a_safe)
    t2 = (-b + sq) / (2.0 * a_safe)
    big = jnp.float32(_BIG)
    t1 = jnp.where(t1 > 0, t1, big)
    t2 = jnp.where(t2 > 0, t2, big)
    t_quad = jnp.where(disc >= 0, jnp.minimum(t1, t2), big)
    t = jnp.where(lin, jnp.where(t_lin > 0, t_lin, big), t_quad)
    found = t < big
    t_fallback = _norm(d) / jnp.maximum(s, 1e-6)
    t = jnp.where(found, t, t_fallback)
    return _fin(r.pos + v * t)


# ---------------------------------------------------------------- randomness


def _uniform(key, site, lo, hi):
    """A uniform draw on [lo, hi) from the agent's key, one stream per call site."""
    u = jax.random.uniform(jax.random.fold_in(key, site), (), jnp.float32)
    return lo + (hi - lo) * u


# ---------------------------------------------------------------- outputs


def _out(kind, v):
    v = jnp.clip(jnp.nan_to_num(jnp.asarray(v, jnp.float32), nan=0.0, posinf=_OUT_LIMIT, neginf=-_OUT_LIMIT), -_OUT_LIMIT, _OUT_LIMIT)
    return jnp.int32(kind), v


def _seek(point):
    return _out(SEEK, point)


def _move(vel):
    return _out(MOVE, vel)


def _steer(turn, accel):
    return _out(STEER, jnp.clip(_vec(turn, accel), -1.0, 1.0))


# ---------------------------------------------------------------- dispatch


def _dispatch(programs, key, ekey, view: TeamView, hid, ig, fg, uses_key=True, uses_ekey=True) -> Intent:
    """Branch-free table dispatch: every program runs for every agent, and the
    one named by hid is selected. Each agent gets its own key streams (derived
    only when some program draws from them: hashing a key costs as much as a
    small heuristic)."""
    n = view.pos.shape[0]

    def one(i, h, igi, fgi):
        obs = observe(view, i)
        k = jax.random.fold_in(key, i) if uses_key else key
        ek = jax.random.fold_in(ekey, i) if uses_ekey else ekey
        outs = [p(obs, igi, fgi, k, ek) for p in programs]
        if len(outs) == 1:
            return outs[0]
        hot = jnp.arange(len(outs)) == h  # one-hot select: fused, no gather
        kind = jnp.sum(jnp.where(hot, jnp.stack([o[0] for o in outs]), 0))
        vec = jnp.sum(jnp.where(hot[:, None], jnp.stack([o[1] for o in outs]), 0.0), axis=0)
        return kind, vec

    kind, vec = jax.vmap(one)(jnp.arange(n, dtype=jnp.int32), hid, ig, fg)
    return Intent(kind, vec)
