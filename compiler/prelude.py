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
#
# Batch-last: every value may also carry trailing batch axes b (the simulator's
# pool passes b = (S,), S episodes): an agent scalar is (*b,), a vec2 (2, *b), a
# set field (K, *b) or (K, 2, *b), and `target` is (2, *b') with b' all ones or
# b. So components and members are leading axes and the episodes are the minor
# (contiguous) one, which is what XLA's CPU vectoriser needs; with b = () the
# shapes are exactly the one-agent shapes above. Helpers that build a vec2 from
# scalars take `target` to learn the rank of b, set helpers reduce over axis 0
# only, and a per-element value is broadcast to its element's batch axes
# (`_each_value`), since a constant one has none.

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
    target: jax.Array  # (2,); batched views: (2, 1) or (2, S)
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


_ROW_FIELDS = ("pos", "vel", "heading", "speed", "alive", "spawn_pos", "spawn_heading", "squad", "slot", "squad_size")


def _member_ids(alive):
    """The member index of every row of a set, shaped like its `alive` (K, *b)."""
    k = alive.shape[0]
    return jnp.broadcast_to(jnp.arange(k, dtype=jnp.int32).reshape((k,) + (1,) * (alive.ndim - 1)), alive.shape)


def _observe(view: TeamView, i, row) -> Obs:
    """The observation of agent i, whose own fields (row i of the view) are `row`."""
    me = Me(
        pos=row["pos"], vel=row["vel"], heading=row["heading"], speed=row["speed"],
        alive=row["alive"], index=jnp.int32(i), max_speed=view.max_speed,
        min_speed=view.min_speed, turn_rate=view.turn_rate,
        spawn_pos=row["spawn_pos"], spawn_heading=row["spawn_heading"],
        squad=row["squad"], slot=row["slot"], squad_size=row["squad_size"],
    )
    foes = AgentSet(
        view.foe_pos, view.foe_vel, view.foe_heading, view.foe_speed, view.foe_alive,
        _member_ids(view.foe_alive), jnp.broadcast_to(view.foe_max_speed, view.foe_alive.shape),
    )
    ids = _member_ids(view.alive)
    team = AgentSet(
        view.pos, view.vel, view.heading, view.speed, view.alive, ids,
        jnp.broadcast_to(view.max_speed, view.alive.shape),
    )
    allocated = foes._replace(alive=view.foe_alive & (view.foe_group == row["squad"]))
    mates = team._replace(alive=view.alive & (view.squad == row["squad"]) & (ids != i))
    return Obs(me, view.target, foes, allocated, mates, team, view.t, view.dt)


def observe(view: TeamView, i) -> Obs:
    """The observation of agent i of a team."""
    return _observe(view, i, {f: getattr(view, f)[i] for f in _ROW_FIELDS})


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
    """atan2, and 0 at (0, 0), in arithmetic only (|error| < 3e-7 rad).

    XLA's CPU arctan2 is a library call per element (~13 ns, against ~0.3 ns for
    a vectorised multiply-add). Here t = min(|x|, |y|) / max(|x|, |y|) in [0, 1]
    is reduced once more (t > tan(pi/8): pi/4 + atan((t - 1) / (t + 1))), atan
    on [-tan(pi/8), tan(pi/8)] is an odd polynomial of degree 9 (coefficients of
    Cephes' atanf), and the octant and quadrant are put back exactly: the
    reduction is exact over every finite input, so there is no range limit.
    The sign of y picks the sign of the result, as in atan2 (y = -0.0 and x < 0
    gives -pi)."""
    ok = (x != 0) | (y != 0)
    ax, ay = jnp.abs(x), jnp.abs(y)
    t = jnp.minimum(ax, ay) / jnp.where(ok, jnp.maximum(ax, ay), 1.0)
    far = t > 0.41421356  # tan(pi/8)
    z = jnp.where(far, (t - 1.0) / (t + 1.0), t)
    zz = z * z
    poly = (((0.0805374449538 * zz - 0.138776856032) * zz + 0.199777106478) * zz - 0.333329491539) * zz * z + z
    r = jnp.where(far, poly + math.pi / 4, poly)
    r = jnp.where(ay > ax, math.pi / 2 - r, r)
    r = jnp.where(x < 0, math.pi - r, r)
    return jnp.where(ok, jnp.where(jnp.signbit(y), -r, r), 0.0)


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


def _vec(x, y, target):
    """The vec2 (x, y), shaped (2, *b) like `target`'s batch (see Conventions)."""
    x, y = jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32)
    if jnp.ndim(target) > 1:  # batched: scalars become (1,) so they align with the batch axis
        x, y = jnp.atleast_1d(x), jnp.atleast_1d(y)
    return jnp.stack(jnp.broadcast_arrays(x, y))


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


def _from_angle(a, target):
    return _vec(jnp.cos(a), jnp.sin(a), target)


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
    return Agent(target, jnp.zeros_like(target), z, z, jnp.bool_(False), jnp.int32(-1), z)


def _take_hot(x, hot):
    """The row of x where the one-hot mask `hot` is true (zeros if none): a masked
    sum, which XLA fuses, rather than a gather, which it does not."""
    m = _members(hot, x)
    if x.dtype == jnp.bool_:
        return jnp.any(m & x, axis=0)
    return jnp.sum(jnp.where(m, x, jnp.zeros_like(x)), axis=0)


def _members(mask, x):
    """A (K, *b) member mask shaped to broadcast against x (K, *c, *b): axes for
    x's component dims c are inserted after the member axis."""
    return mask[(slice(None),) + (None,) * (x.ndim - mask.ndim)]


def _pick_hot(s: AgentSet, hot, valid, target) -> Agent:
    a = Agent(*(_take_hot(x, hot) for x in s))
    return _select(valid, a, _null_agent(target))


def _select(c, a, b):
    """Branch-free `if c then a else b` for scalars, vectors and agents.

    Agents reach here as different records (self, `it` -- an element of a set,
    a reduction's result): both sides are recast to an Agent first."""
    if hasattr(a, "alive"):
        a, b = (Agent(*(getattr(x, f) for f in Agent._fields)) for x in (a, b))
    return jax.tree_util.tree_map(lambda x, y: jnp.where(c, x, y), a, b)


def _select_set(c, a: AgentSet, b: AgentSet) -> AgentSet:
    """`if c then a else b` for sets; sets of different sizes (say team and
    reds) are padded with non-member rows to the larger size."""
    k = max(a.alive.shape[0], b.alive.shape[0])
    a, b = (AgentSet(*[jnp.concatenate([x, jnp.zeros((k - x.shape[0],) + x.shape[1:], x.dtype)]) for x in s])
            for s in (a, b))
    return AgentSet(*(jnp.where(c, x, y) for x, y in zip(a, b)))  # c (*b) aligns with the trailing batch axes


def _argmin(s: AgentSet, key, target) -> Agent:
    k = jnp.where(s.alive, key, _BIG)
    ids = _member_ids(s.alive)
    idx = jnp.min(jnp.where(s.alive & (k == jnp.min(k, axis=0)), ids, k.shape[0]), axis=0)  # the first member at the minimum
    return _pick_hot(s, ids == idx, idx < k.shape[0], target)


def _argmax(s: AgentSet, key, target) -> Agent:
    return _argmin(s, -key, target)


def _nearest(s: AgentSet, p, target) -> Agent:
    d = s.pos - p
    return _argmin(s, d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1], target)  # (K, *b): p (2, *b) broadcasts


def _rank(s: AgentSet, k, key, target) -> Agent:
    """The k-th member by ascending key (0-based); k is clipped to the members."""
    # Sort-free (XLA's CPU sort is slow for tiny rows): a member's rank is the
    # number of members before it in (key, index) order.
    # A loop over the members j (not a (K, K) broadcast): XLA's CPU fusion would
    # otherwise recompute the key expression for every pair; the loop's operands
    # are computed once.
    keyed = jnp.where(s.alive, key, _BIG)
    ids = _member_ids(s.alive)

    def count_before(j, rank):
        kj = keyed[j]
        before = (kj < keyed) | ((kj == keyed) & (j < ids))
        return rank + (before & s.alive[j]).astype(jnp.int32)

    rank = jax.lax.fori_loop(0, keyed.shape[0], count_before, jnp.zeros(keyed.shape, jnp.int32))
    n = jnp.sum(s.alive.astype(jnp.int32), axis=0)
    kk = jnp.clip(k, 0, jnp.maximum(n - 1, 0))
    return _pick_hot(s, s.alive & (rank == kk), n > 0, target)


def _count(s: AgentSet):
    return jnp.sum(s.alive.astype(jnp.int32), axis=0)


def _each_value(x, alive):
    """A per-member scalar, shaped like the member's `alive` (its batch axes):
    a value that does not depend on `it` (a constant, say) has none of them."""
    return jnp.broadcast_to(x, jnp.shape(alive))


def _each_vec(v, alive):
    """A per-member vec2, shaped (2, *batch) (see _each_value)."""
    return jnp.broadcast_to(v, (2,) + jnp.shape(alive))


def _filter(s: AgentSet, keep) -> AgentSet:
    return s._replace(alive=s.alive & keep)


def _any(s: AgentSet, pred):
    return jnp.any(s.alive & pred, axis=0)


def _all(s: AgentSet, pred):
    return jnp.all(jnp.logical_not(s.alive) | pred, axis=0)


def _sum(s: AgentSet, vals):
    return _fin(jnp.sum(jnp.where(_members(s.alive, vals), vals, 0.0), axis=0))


def _mean(s: AgentSet, vals):
    n = jnp.sum(s.alive.astype(jnp.float32), axis=0)
    total = _sum(s, vals)
    return jnp.where(n > 0, total / jnp.maximum(n, 1.0), 0.0)


def _min_of(s: AgentSet, vals):
    """The smallest value over the members; 0 for an empty set."""
    return jnp.where(jnp.any(s.alive, axis=0), jnp.min(jnp.where(s.alive, vals, _BIG), axis=0), 0.0)


def _max_of(s: AgentSet, vals):
    return jnp.where(jnp.any(s.alive, axis=0), jnp.max(jnp.where(s.alive, vals, -_BIG), axis=0), 0.0)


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


def _is_key(k):
    return jax.dtypes.issubdtype(jnp.asarray(k).dtype if not hasattr(k, "dtype") else k.dtype, jax.dtypes.prng_key)


def _uniform(key, site, lo, hi):
    """A uniform draw on [lo, hi) from the agent's key, one stream per call site
    (a batch of keys (*b,) gives a batch of draws).

    In a draw, `key` may instead be the agent's episode uniforms drawn at launch
    (`_episode_uniforms`: float32 (sites, *b)), whose row `site` is exactly the
    value this call would compute from the agent's episode key."""
    if not _is_key(key):
        return lo + (hi - lo) * key[site]
    draw = lambda k: jax.random.uniform(jax.random.fold_in(k, site), (), jnp.float32)  # noqa: E731
    u = draw(key) if jnp.ndim(key) == 0 else jax.vmap(draw)(key)
    return lo + (hi - lo) * u


def _episode_uniforms(ekey, n, sites):
    """(n, sites) float32: row i, column j is uniform(fold_in(fold_in(ekey, i), j)),
    what draw-site j of agent i computes from its episode key (agent i's episode
    key is fold_in(ekey, i), see _dispatch). A simulator draws these once at
    launch and passes them as `ekey`, so the hashes are not recomputed every step."""
    def agent(i):
        k = jax.random.fold_in(ekey, i)
        return jax.vmap(lambda j: jax.random.uniform(jax.random.fold_in(k, j), (), jnp.float32))(
            jnp.arange(sites, dtype=jnp.int32))
    return jax.vmap(agent)(jnp.arange(n, dtype=jnp.int32))


# ---------------------------------------------------------------- outputs


def _out(kind, v):
    v = jnp.clip(jnp.nan_to_num(jnp.asarray(v, jnp.float32), nan=0.0, posinf=_OUT_LIMIT, neginf=-_OUT_LIMIT), -_OUT_LIMIT, _OUT_LIMIT)
    return jnp.int32(kind), v


def _seek(point):
    return _out(SEEK, point)


def _move(vel):
    return _out(MOVE, vel)


def _steer(turn, accel, target):
    return _out(STEER, jnp.clip(_vec(turn, accel, target), -1.0, 1.0))


# ---------------------------------------------------------------- dispatch


def _dispatch(programs, key, ekey, view: TeamView, hid, ig, fg, uses_key=True, uses_ekey=True,
              grouped=None) -> Intent:
    """Table dispatch: each agent's intent from the program its hid names.

    One episode: view fields (N, ...), hid (N,), ig (N, n_int), fg (N, n_float),
    key and ekey single keys. A batch of S episodes, batch-last (see
    Conventions): view fields (N, ..., S), hid (N, S), ig (N, n_int, S), key and
    ekey (S,) key arrays; the intent is then kind (N, S), vec (N, 2, S).

    Two strategies, the same results: `_dispatch_all` computes every program
    for every agent and selects (one episode, or a table of one program);
    `_dispatch_grouped` runs each program only on the agents that use it (a
    batch with several programs; `grouped` forces one or the other). Each agent
    gets its own key streams, derived only when some program draws from them
    (hashing a key costs as much as a small heuristic). `ekey` may instead be
    the agents' episode uniforms drawn at launch (`_episode_uniforms`, float32
    (N, sites, *b)): the same draws, without hashing every step. An agent whose
    hid names no program gets kind 0 and vec (0, 0)."""
    batch = view.alive.shape[1:]  # () or (S,)
    if batch and jnp.ndim(view.target) == 1:
        view = view._replace(target=view.target[:, None])
    if grouped is None:
        grouped = bool(batch) and len(programs) > 1
    if grouped:
        if not batch:
            raise ValueError("grouped dispatch needs a batch-last view")
        return _dispatch_grouped(programs, key, ekey, view, hid, ig, fg, uses_key, uses_ekey)
    return _dispatch_all(programs, key, ekey, view, hid, ig, fg, uses_key, uses_ekey)


def _fold(key, i):
    """fold_in(key, i) for a single key, or for a batch of keys (and of i)."""
    if jnp.ndim(key) == 0:
        return jax.random.fold_in(key, i)
    return jax.vmap(jax.random.fold_in, in_axes=(0, None if jnp.ndim(i) == 0 else 0))(key, i)


def _dispatch_all(programs, key, ekey, view, hid, ig, fg, uses_key, uses_ekey) -> Intent:
    """Every program computed for every agent, the one named by hid selected
    with a one-hot mask (fused, no gather)."""
    n = view.pos.shape[0]
    batch = view.alive.shape[1:]
    rows = {f: getattr(view, f) for f in _ROW_FIELDS}

    drawn = not _is_key(ekey)  # the episode's uniforms, (N, sites, *b)

    def one(i, row, h, igi, fgi, eki):
        obs = _observe(view, i, row)
        k = _fold(key, i) if uses_key else key
        ek = eki if drawn else _fold(ekey, i) if uses_ekey else ekey
        outs = [p(obs, igi, fgi, k, ek) for p in programs]
        kinds = [jnp.broadcast_to(o[0], batch) for o in outs]
        vecs = [jnp.broadcast_to(o[1], (2,) + batch) for o in outs]
        hot = jnp.arange(len(outs)).reshape((-1,) + (1,) * len(batch)) == h
        kind = jnp.sum(jnp.where(hot, jnp.stack(kinds), 0), axis=0)
        vec = jnp.sum(jnp.where(hot[:, None], jnp.stack(vecs), 0.0), axis=0)
        return kind, vec

    ek_rows = ekey if drawn else jnp.zeros((n,), jnp.int32)
    kind, vec = jax.vmap(one)(jnp.arange(n, dtype=jnp.int32), rows, hid, ig, fg, ek_rows)
    return Intent(kind, vec)


def _chunk_size(rows, n_programs):
    """Agents per program call in grouped dispatch: about rows / (2 * programs),
    a power of two in [32, 1024] (the last call of each program is partly
    padding, so smaller wastes less; larger calls fewer loop iterations)."""
    target = max(rows // (2 * n_programs), 1)
    return max(32, min(1024, 1 << (target.bit_length() - 1)))


_FOE_FIELDS = ("foe_pos", "foe_vel", "foe_heading", "foe_speed", "foe_alive", "foe_group")


def _pack_foes(view: TeamView):
    """The view's per-foe fields of every episode as one slot-major float32 array
    (S, F) (bool as 0/1, int32 bit-cast: exact), and how to cut a row back up."""
    parts, layout, at = [], [], 0
    for name in _FOE_FIELDS:
        x = getattr(view, name)  # (M, ..., S)
        y = jnp.moveaxis(x, -1, 0).reshape(x.shape[-1], -1)
        if x.dtype == jnp.bool_:
            y = y.astype(jnp.float32)
        elif x.dtype != jnp.float32:
            y = jax.lax.bitcast_convert_type(y.astype(jnp.int32), jnp.float32)
        layout.append((name, at, y.shape[1], x.shape[:-1], x.dtype))
        at += y.shape[1]
        parts.append(y)
    return jnp.concatenate(parts, axis=1), layout


def _unpack_foes(rows, layout) -> dict:
    """The per-foe fields of the episodes whose packed rows (F, chunk) these are."""
    chunk = rows.shape[-1]
    out = {}
    for name, at, size, shape, dtype in layout:
        y = rows[at:at + size].reshape(shape + (chunk,))
        if dtype == jnp.bool_:
            y = y > 0.5
        elif dtype != jnp.float32:
            y = jax.lax.bitcast_convert_type(y, jnp.int32).astype(dtype)
        out[name] = y
    return out


def _program_order(h, p):
    """The rows (R,) ordered by program, stably, and each program's run of that
    order: (order (R,), starts (p,), counts (p,)) int32. Rows whose hid names no
    program (below 0 or p and above) come first and belong to no run.

    A counting sort (one-hot, prefix sums, one scatter): the same order as a
    stable argsort, which on a CPU costs about twice as much for a few thousand
    rows."""
    rows = h.shape[0]
    h = jnp.where((h >= 0) & (h < p), h, -1).astype(jnp.int32) + 1  # 0: no program
    hot = h[None, :] == jnp.arange(p + 1, dtype=jnp.int32)[:, None]  # (p + 1, R)
    seen = jnp.cumsum(hot.astype(jnp.int32), axis=1)  # rows of each program up to and including each row
    sizes = seen[:, -1]
    first = jnp.cumsum(sizes) - sizes
    dest = first[h] + jnp.sum(jnp.where(hot, seen, 0), axis=0) - 1
    order = jnp.zeros((rows,), jnp.int32).at[dest].set(jnp.arange(rows, dtype=jnp.int32), unique_indices=True)
    return order, first[1:], sizes[1:]


def _dispatch_grouped(programs, key, ekey, view, hid, ig, fg, uses_key, uses_ekey) -> Intent:
    """Each program run only on the agents whose hid names it.

    The N x S agents of the batch are ordered by hid (`_program_order`); program k
    takes its run of that order in calls of `chunk` agents (a while loop: as
    many calls as its agents need, none if it has none). A call gathers its
    agents' own rows and their episodes' columns of the view, so inside it the
    batch axis is the chunk, and scatters the intents back.

    The per-foe fields, which every program that reads a set of foes needs, are
    gathered as one block: packed once a step into a slot-major array (S, F), a
    call takes its episodes' rows of it in one gather (on a CPU, ~1.2x faster
    at 10 x 15 and ~1.3x at 30 x 45 than a gather per field; the values are the
    same bits). Other fields are gathered one by one, and only where a program
    reads them."""
    n, n_slots = view.alive.shape
    rows = n * n_slots
    p = len(programs)
    chunk = _chunk_size(rows, p)
    order, starts, counts = _program_order(hid.reshape(rows), p)
    lane = jnp.arange(chunk, dtype=jnp.int32)
    drawn = not _is_key(ekey)  # the episode's uniforms, (N, sites, S)
    foes, layout = _pack_foes(view)

    def columns(x, name, s):
        """Field x of the view at the episodes s (chunk,): batch axis -> chunk axis."""
        if jnp.ndim(x) == 0 or (name == "target" and x.shape[-1] == 1):
            return x
        return x[..., s]

    def cell(x, i, s):
        """x (N, ..., S) at agents i and episodes s: (..., chunk)."""
        return jnp.moveaxis(x[(i,) + (slice(None),) * (x.ndim - 2) + (s,)], 0, -1)

    kind = jnp.zeros((rows,), jnp.int32)
    vec = jnp.zeros((2, rows), jnp.float32)
    for k, prog in enumerate(programs):
        def call(carry, k=k, prog=prog):
            j, kind, vec = carry
            at = starts[k] + j * chunk + lane
            valid = at < starts[k] + counts[k]
            r = order[jnp.minimum(at, rows - 1)]
            i, s = r // n_slots, r % n_slots
            packed = _unpack_foes(foes[s].T, layout)
            sub = TeamView(*(packed[f] if f in packed else columns(x, f, s) for f, x in zip(TeamView._fields, view)))
            obs = _observe(sub, i, {f: cell(getattr(view, f), i, s) for f in _ROW_FIELDS})
            kk = _fold(key[s], i) if uses_key else key[s]
            ek = cell(ekey, i, s) if drawn else _fold(ekey[s], i) if uses_ekey else ekey[s]
            kd, v = prog(obs, cell(ig, i, s), cell(fg, i, s), kk, ek)
            dest = jnp.where(valid, r, rows)  # padding lanes write nowhere
            kind = kind.at[dest].set(jnp.broadcast_to(kd, (chunk,)), mode="drop")
            vec = vec.at[:, dest].set(jnp.broadcast_to(v, (2, chunk)), mode="drop")
            return j + 1, kind, vec

        _, kind, vec = jax.lax.while_loop(lambda c, k=k: c[0] * chunk < counts[k], call, (jnp.int32(0), kind, vec))
    return Intent(kind.reshape(n, n_slots), jnp.moveaxis(vec.reshape(2, n, n_slots), 0, 1))
