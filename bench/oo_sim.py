"""An object-oriented, one-episode-at-a-time simulator in plain Python + NumPy.

This is the simulator written the way the paper's original code was: a class
per heuristic with a `get_action(obs, ...)` method called once per agent per
step, drone objects that own their state, and a loop over steps. It serves two
purposes:

* the **oracle** of tests/reference/test_differential.py: it implements the
  model of docs/simulator.md independently of runtime/sim.py and
  runtime/controller.py (it imports neither: the controller, the dynamics, the
  collisions, the termination rule and the launch are written again here in
  NumPy float32), and the heuristics run through the NumPy reference
  interpreter (compiler/reference.py), which shares no code with the compiled
  JAX either;
* benchmark (a) of bench/sim.py: what one episode costs in object-oriented
  Python.

The heuristic classes are generated, one per program of a HeuristicTable
(`policy_classes(table)`): each wraps `reference.run_program` for its
CheckedProgram. There are no hand-written heuristics here.

Randomness. To agree with the JAX simulator, the same keys are used, derived
with the same `jax.random` calls (the launch draws are re-done here with the
same calls on the same keys, not taken from `sim.reset`):

* the episode key splits into 5: red launch, blue launch, step root, blue
  per-episode key, red per-episode key (`jax.random.split(key, 5)`);
* reds: u = uniform(red_launch, (R, 3)): bearing 2π·u0, distance
  lo + (hi − lo)·u1, speed v_min + (v_max − v_min)·u2; blues: heading
  2π·uniform(blue_launch, (N,)), wrapped;
* at step t the blue table's key is fold_in(root, 2t), the red table's
  fold_in(root, 2t + 1); agent i of a team gets fold_in(key, i) and
  fold_in(team ekey, i) (as `prelude._dispatch` and `reference.run_table` do).

Cost notes (they matter for the benchmark): a `draw` depends only on spawn-time
values (the checker enforces it), so each policy object evaluates its draws
once per episode and keeps them, as hand-written code would (`cache_draws`;
the values are identical either way, and a test checks it). Per-agent keys are
derived only for programs that use them: the per-episode key for programs with
random draws, the step key for programs with random calls outside draws (none
of the shipped library). Eager `jax.random` calls cost ~0.3 ms each.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path

import jax
import numpy as np

from hdsl.compiler import reference
from hdsl.compiler.prelude import MOVE, SEEK, TeamView
from hdsl.dsl import ast as A
from hdsl.dsl.ops import OPS
from hdsl.dsl.parser import deep_recursion
from hdsl.runtime.chromosome import default_genes

f32 = np.float32
_HUGE = f32(1e30)
_TWO_PI = 2.0 * math.pi

# Causes, as in sim.Cause
RUNNING, REDS_DESTROYED, TARGET_HIT, BLUES_DESTROYED, TIMEOUT = 0, 1, 2, 3, 4


# ---------------------------------------------------------------- policies (one class per program)


def _walk(node):
    """Every AST node under `node` (frozen dataclasses and tuples of them)."""
    if isinstance(node, tuple):
        for x in node:
            yield from _walk(x)
        return
    if not is_dataclass(node):
        return
    yield node
    for f in fields(node):
        if f.name.endswith("span"):
            continue
        yield from _walk(getattr(node, f.name))


def random_use(program: A.Program) -> tuple[bool, bool]:
    """(uses the per-episode key, uses the step key): random calls inside draws,
    and random calls anywhere else."""
    in_draw = outside = False
    for d in program.decls:
        hit = any(isinstance(n, A.Call) and n.func in OPS and OPS[n.func].random for n in _walk(d))
        if isinstance(d, A.Draw):
            in_draw |= hit
        else:
            outside |= hit
    out = program.output
    outside |= any(isinstance(n, A.Call) and n.func in OPS and OPS[n.func].random for n in _walk(out))
    return in_draw, outside


class _DrawCachingInterp(reference._Interp):
    """The reference interpreter, with the values of `draw` expressions kept from
    the first call of the episode (draws depend only on spawn-time values)."""

    def __init__(self, cp, obs, key, ekey, cache: dict):
        super().__init__(cp, obs, key, ekey)
        self._cache = cache

    def eval(self, e):
        if not self.in_draw:
            return super().eval(e)
        k = id(e)
        if k not in self._cache:
            self._cache[k] = super().eval(e)
        return self._cache[k]


class Policy:
    """Base class of the generated policy classes: one program of a table, with
    one agent's genes. One instance per agent per episode."""

    program = None  # CheckedProgram (class attribute of a generated class)
    name = ""
    uses_ekey = False
    uses_step_key = False

    def __init__(self, igenes, fgenes, ekey=None, *, cache_draws: bool = True):
        self.igenes = np.asarray(igenes, np.int32)
        self.fgenes = np.asarray(fgenes, np.float32)
        self.ekey = ekey
        self.cache_draws = cache_draws
        self._draws: dict = {}

    def get_action(self, obs, key=None):
        """The intent (kind, vec) for this step's observation (reference.Obs)."""
        if not self.cache_draws:
            return reference.run_program(self.program, obs, self.igenes, self.fgenes, key, self.ekey)
        with deep_recursion():
            return _DrawCachingInterp(self.program, obs, key, self.ekey, self._draws).run(self.igenes, self.fgenes)


def _class_name(name: str) -> str:
    return "".join(p.capitalize() for p in re.split(r"[^A-Za-z0-9]+", name) if p) or "Program"


def policy_classes(table) -> list[type[Policy]]:
    """One Policy subclass per program of the table, in table order."""
    out = []
    for cp in table.programs:
        in_draw, outside = random_use(cp.program)
        out.append(type(_class_name(cp.name), (Policy,), {
            "program": cp, "name": cp.name, "uses_ekey": in_draw, "uses_step_key": outside,
            "__doc__": f"The '{cp.name}' {cp.kind} ({cp.path}), run by the reference interpreter.",
        }))
    return out


# ---------------------------------------------------------------- the controller and the dynamics


def _unit_turn(hx, hy, dx, dy, turn_limit):
    """(turn, margin): the turn toward direction d, and |c| when the goal is behind
    (k <= 0: bang-bang by sign(c), a discontinuity at c = 0), else inf."""
    dx = np.clip(dx, -_HUGE, _HUGE)
    dy = np.clip(dy, -_HUGE, _HUGE)
    m = max(abs(dx), abs(dy))
    if m == 0:
        return f32(0.0), math.inf
    dx, dy = dx / m, dy / m
    c = hx * dy - hy * dx  # |d| sin(err), |d| in [1, sqrt 2] after the scaling
    k = hx * dx + hy * dy  # |d| cos(err)
    denom = k * turn_limit
    if k > 0 and denom > 0:
        return f32(np.clip(c / denom, f32(-1), f32(1))), math.inf
    return (f32(-1.0) if c < 0 else f32(1.0)), float(abs(c))


def controller(kind, vec, pos, heading, speed, min_speed, max_speed, turn_rate, dt):
    """(turn, accel, margin, near) for one agent: docs/simulator.md, "Acting".

    Two conditioning diagnostics come with the action: margin is |c| of a
    goal-behind (bang-bang) turn, inf otherwise (how near the turn was to flipping
    sign); near is |d|, the distance to the SEEK point or the MOVE speed, of a
    proportional turn, inf otherwise (a goal this close makes the turn sensitive to
    rounding: an absolute error e in d turns the heading by ~e / |d|)."""
    vec = np.clip(np.asarray(vec, np.float32), -_HUGE, _HUGE)
    vx, vy = vec[0], vec[1]
    if kind != SEEK and kind != MOVE:  # STEER, or an unknown kind
        return f32(np.clip(vx, f32(-1), f32(1))), f32(np.clip(vy, f32(-1), f32(1))), math.inf, math.inf
    with np.errstate(over="ignore", invalid="ignore"):
        if kind == SEEK:
            dx, dy = vx - pos[0], vy - pos[1]
        else:
            dx, dy = vx, vy
        turn, margin = _unit_turn(np.cos(heading), np.sin(heading), dx, dy, f32(turn_rate) * f32(dt))
        near = math.hypot(float(dx), float(dy)) if margin == math.inf else math.inf
        if kind == SEEK:
            wanted = f32(max_speed)
        else:
            m = max(abs(vx), abs(vy))
            ms = m if m > 0 else f32(1)
            magnitude = m * np.sqrt((vx / ms) ** 2 + (vy / ms) ** 2)
            wanted = max(min(magnitude, f32(max_speed)), f32(min_speed))
        gap = np.clip(wanted - speed, -_HUGE, _HUGE)
        accel = f32(np.clip(gap / f32(dt), f32(-1), f32(1)))
    return turn, accel, margin, near


def to_action(kind, vec, pos, heading, speed, min_speed, max_speed, turn_rate, dt):
    """(turn, accel) in [-1, 1]^2 for one agent's intent."""
    return controller(kind, vec, pos, heading, speed, min_speed, max_speed, turn_rate, dt)[:2]


def _wrap(a):
    """An angle into [-pi, pi): mod(a + pi, 2 pi) - pi, in float32."""
    return f32(np.mod(a + f32(math.pi), f32(_TWO_PI)) - f32(math.pi))


def _wrap_array(a):
    return (np.mod(a + f32(math.pi), f32(_TWO_PI)) - f32(math.pi)).astype(np.float32)


class Drone:
    """One agent: its state, its limits and its policy."""

    def __init__(self, index, pos, heading, speed, alive, squad, slot, squad_size, *, min_speed, max_speed,
                 turn_rate, policy: Policy | None):
        self.index = index
        self.pos = np.asarray(pos, np.float32).copy()
        self.heading = f32(heading)
        self.speed = f32(speed)
        self.alive = bool(alive)
        self.spawn_pos = self.pos.copy()
        self.spawn_heading = self.heading
        self.squad, self.slot, self.squad_size = np.int32(squad), np.int32(slot), np.int32(squad_size)
        self.min_speed, self.max_speed, self.turn_rate = f32(min_speed), f32(max_speed), f32(turn_rate)
        self.policy = policy

    @property
    def velocity(self):
        return self.speed * np.array([np.cos(self.heading), np.sin(self.heading)], np.float32)

    def act(self, obs, key, dt):
        """The action (turn, accel, margin, near) for this step: the policy's intent through the controller."""
        kind, vec = self.policy.get_action(obs, key)
        return controller(kind, vec, self.pos, self.heading, self.speed, self.min_speed, self.max_speed,
                          self.turn_rate, dt)

    def move(self, turn, accel, dt):
        """The paper's dynamics: new heading and new speed, then the position with them."""
        dt = f32(dt)
        turn = np.clip(turn, f32(-1), f32(1))
        accel = np.clip(accel, f32(-1), f32(1))
        theta = _wrap(self.heading + self.turn_rate * turn * dt)
        v = max(min(self.speed + accel * dt, self.max_speed), self.min_speed)
        self.pos = (self.pos + np.array([np.cos(theta), np.sin(theta)], np.float32) * (v * dt)).astype(np.float32)
        self.heading, self.speed = f32(theta), f32(v)


# ---------------------------------------------------------------- launch helpers (the allocation rule)


def assign_red_groups(bearing, group_sizes):
    """(group, slot, size) per red: bearing order (ties by index), runs of group_sizes."""
    bearing = np.asarray(bearing, np.float32)
    r = bearing.shape[0]
    order = sorted(range(r), key=lambda j: (float(bearing[j]), j))
    rank = np.empty(r, np.int64)
    rank[order] = np.arange(r)
    sizes = np.maximum(np.asarray(group_sizes, np.int64), 0)
    ends = np.cumsum(sizes)
    g = sizes.shape[0]
    group = np.minimum(np.sum(rank[:, None] >= ends[None, :], axis=1), g - 1)
    slot = rank - (ends - sizes)[group]
    size = np.array([np.sum(group == x) for x in group], np.int64)
    return group.astype(np.int32), slot.astype(np.int32), size.astype(np.int32)


def squad_slots(squad):
    squad = np.asarray(squad)
    slot = np.array([np.sum(squad[:i] == squad[i]) for i in range(squad.shape[0])], np.int32)
    size = np.array([np.sum(squad == s) for s in squad], np.int32)
    return slot, size


def red_program_index(table, program) -> int:
    """config.red_program in the red table: by name, by .hdsl stem, the only one; the first if None."""
    if program is None:
        return 0
    names = tuple(table.names)
    if program in names:
        return names.index(program)
    stem = Path(program).stem if program.endswith(".hdsl") else None
    if stem in names:
        return names.index(stem)
    if stem is not None and len(names) == 1:
        return 0
    raise ValueError(f"red_program {program!r} is not in the attacker table {names}")


# ---------------------------------------------------------------- one episode


@dataclass
class Outcome:
    win: bool
    steps: int
    cause: int
    reds_destroyed: int
    blues_lost: int


@dataclass
class Snapshot:
    """The state after a step (or at launch), for trajectory comparisons."""

    t: int
    blue_pos: np.ndarray
    blue_heading: np.ndarray
    blue_speed: np.ndarray
    blue_alive: np.ndarray
    red_pos: np.ndarray
    red_heading: np.ndarray
    red_speed: np.ndarray
    red_alive: np.ndarray
    target_alive: bool
    done: bool
    cause: int
    reds_destroyed: int
    margin: float  # smallest |d^2 - reach^2| / reach^2 of the collision checks of this step (inf if none)
    turn_margin: float  # smallest |c| of a goal-behind turn among this step's actions (inf if none)
    near: float  # smallest |d| of a proportional turn among this step's actions (inf if none)


class Engagement:
    """One episode: `Engagement(key, chromosome, blue_table, red_table, config)`,
    then `step()` until `done`, or `run()`.

    chromosome: a runtime.chromosome.Chromosome (JAX or NumPy leaves), or any
    object with hid, warehouse, igenes, fgenes, squad, group_sizes, n_reds.
    attackers: optional (hid, igenes, fgenes) per red; default every red runs
    config.red_program at its declared defaults."""

    def __init__(self, key, chromosome, blue_table, red_table, config, attackers=None, *,
                 blue_classes=None, red_classes=None, cache_draws: bool = True):
        self.config = config
        self.cache_draws = cache_draws
        blue_classes = policy_classes(blue_table) if blue_classes is None else blue_classes
        red_classes = policy_classes(red_table) if red_classes is None else red_classes
        c = {k: np.asarray(getattr(chromosome, k)) for k in ("hid", "warehouse", "igenes", "fgenes", "squad",
                                                               "group_sizes")}
        n_reds, n_blues = int(chromosome.n_reds), c["hid"].shape[0]
        if attackers is None:
            h = red_program_index(red_table, config.red_program)
            ig, fg = default_genes(red_table, h)
            attackers = (np.full(n_reds, h), np.broadcast_to(ig, (n_reds, ig.size)),
                         np.broadcast_to(fg, (n_reds, fg.size)))
        a_hid, a_ig, a_fg = (np.asarray(x) for x in attackers)

        k = jax.random.split(key, 5)
        self._root, ekey_blue, ekey_red = k[2], k[3], k[4]
        target = np.asarray(config.target, np.float32)
        self.target = target

        # reds: the same jax.random draws as the JAX simulator, the arithmetic in NumPy float32
        u = np.asarray(jax.random.uniform(k[0], (n_reds, 3), np.float32))
        lo, hi = config.red_spawn_radius
        bearing = (f32(_TWO_PI) * u[:, 0]).astype(np.float32)
        radius = lo + (hi - lo) * u[:, 1]
        if config.red_ring_reds is not None:  # the ring widens as sqrt(present / red_ring_reds) beyond that many reds
            n_present = np.sum(np.maximum(c["group_sizes"], 0)).astype(np.float32)
            radius = radius * np.sqrt(np.maximum(n_present / f32(config.red_ring_reds), f32(1)))
        pos = target + radius[:, None] * np.stack([np.cos(bearing), np.sin(bearing)], axis=-1)
        heading = _wrap_array((bearing + f32(math.pi)).astype(np.float32))
        speed = config.red_min_speed + (config.red_max_speed - config.red_min_speed) * u[:, 2]
        present = np.arange(n_reds) < np.sum(np.maximum(c["group_sizes"], 0))
        group, slot, size = assign_red_groups(np.where(present, bearing, f32(4 * math.pi)), c["group_sizes"])
        self.reds = []
        for j in range(n_reds):
            cls = red_classes[int(a_hid[j])]
            ek = jax.random.fold_in(ekey_red, j) if cls.uses_ekey else None
            self.reds.append(Drone(j, pos[j], heading[j], speed[j], present[j], group[j], slot[j], size[j],
                                   min_speed=config.red_min_speed, max_speed=config.red_max_speed,
                                   turn_rate=config.red_turn_rate,
                                   policy=cls(a_ig[j], a_fg[j], ek, cache_draws=cache_draws)))

        houses = np.asarray(config.warehouses, np.float32)
        bpos = houses[np.mod(c["warehouse"], houses.shape[0])]
        bheading = np.asarray(jax.random.uniform(k[1], (n_blues,), np.float32))
        bheading = _wrap_array((f32(_TWO_PI) * bheading).astype(np.float32))
        b_slot, b_size = squad_slots(c["squad"])
        self.blues = []
        for i in range(n_blues):
            cls = blue_classes[int(c["hid"][i])]
            ek = jax.random.fold_in(ekey_blue, i) if cls.uses_ekey else None
            self.blues.append(Drone(i, bpos[i], bheading[i], config.blue_min_speed, c["squad"][i] >= 0,
                                    c["squad"][i], b_slot[i], b_size[i], min_speed=config.blue_min_speed,
                                    max_speed=config.blue_max_speed, turn_rate=config.blue_turn_rate,
                                    policy=cls(c["igenes"][i], c["fgenes"][i], ek, cache_draws=cache_draws)))
        self.target_alive = True
        self.t = 0
        self.done = False
        self.cause = RUNNING
        self.reds_destroyed = 0
        self.margin = math.inf
        self.turn_margin = math.inf
        self.near = math.inf

    # -------------------------------------------------------------- observation

    def view(self, side: str) -> TeamView:
        """What one side sees (the same pre-move state for both sides), as NumPy arrays."""
        cfg = self.config
        own, foe = (self.blues, self.reds) if side == "blue" else (self.reds, self.blues)
        foe_max = cfg.red_max_speed if side == "blue" else cfg.blue_max_speed

        def arr(team, f, dtype, shape=()):
            if not team:
                return np.zeros((0,) + shape, dtype)
            return np.array([getattr(a, f) for a in team], dtype)

        def vel(team):
            return np.array([a.velocity for a in team], np.float32).reshape(-1, 2)

        lo, hi, turn = ((cfg.blue_min_speed, cfg.blue_max_speed, cfg.blue_turn_rate) if side == "blue"
                        else (cfg.red_min_speed, cfg.red_max_speed, cfg.red_turn_rate))
        return TeamView(
            pos=arr(own, "pos", np.float32, (2,)), vel=vel(own), heading=arr(own, "heading", np.float32),
            speed=arr(own, "speed", np.float32), alive=arr(own, "alive", bool),
            spawn_pos=arr(own, "spawn_pos", np.float32, (2,)), spawn_heading=arr(own, "spawn_heading", np.float32),
            squad=arr(own, "squad", np.int32), slot=arr(own, "slot", np.int32),
            squad_size=arr(own, "squad_size", np.int32),
            min_speed=f32(lo), max_speed=f32(hi), turn_rate=f32(turn),
            foe_pos=arr(foe, "pos", np.float32, (2,)), foe_vel=vel(foe), foe_heading=arr(foe, "heading", np.float32),
            foe_speed=arr(foe, "speed", np.float32), foe_alive=arr(foe, "alive", bool),
            foe_group=arr(foe, "squad", np.int32), foe_max_speed=f32(foe_max),
            target=self.target.copy(), t=f32(self.t) * f32(cfg.dt), dt=f32(cfg.dt),
        )

    def _step_key(self, side: str):
        return jax.random.fold_in(self._root, np.uint32(2 * self.t + (side == "red")))

    def _actions(self, side: str):
        team = self.blues if side == "blue" else self.reds
        view = self.view(side)
        key = None
        out = []
        for i, drone in enumerate(team):
            if not drone.alive:  # the dead never act
                out.append(None)
                continue
            k = None
            if drone.policy.uses_step_key:
                key = self._step_key(side) if key is None else key
                k = jax.random.fold_in(key, i)
            out.append(drone.act(reference.observe(view, i), k, self.config.dt))
        return out

    # -------------------------------------------------------------- one step

    def step(self) -> None:
        """Observe, act, move, collide, advance t, check termination. No-op once done."""
        if self.done:
            return
        cfg = self.config
        blue_actions = self._actions("blue")
        red_actions = self._actions("red")
        self.turn_margin = self.near = math.inf
        before = (np.array([b.pos for b in self.blues], np.float32).reshape(-1, 2),
                  np.array([r.pos for r in self.reds], np.float32).reshape(-1, 2))  # positions before the move
        for drone, a in zip(self.blues + self.reds, blue_actions + red_actions):
            if a is not None:
                drone.move(a[0], a[1], cfg.dt)
                self.turn_margin = min(self.turn_margin, a[2])
                self.near = min(self.near, a[3])
        self._collide(before)
        self.t += 1
        self.cause = self._end_cause()
        self.done = self.cause != RUNNING

    def _collide(self, before=None) -> None:
        """Blue-red contacts and strikes on the target, at the positions after the move.

        before: (blue, red) positions before this step's move; with collision_test
        "swept" a blue-red pair is tested at its closest approach over the step
        (both moving in a straight line), and `margin` is taken from that distance."""
        cfg = self.config
        pair = f32(cfg.blue_radius + cfg.red_radius)
        strike = f32(cfg.red_radius + cfg.target_radius)
        margin = math.inf
        blue_alive = np.array([b.alive for b in self.blues], bool)
        red_alive = np.array([r.alive for r in self.reds], bool)
        bpos = np.array([b.pos for b in self.blues], np.float32).reshape(-1, 2)
        rpos = np.array([r.pos for r in self.reds], np.float32).reshape(-1, 2)
        swept = cfg.collision_test == "swept" and before is not None

        def intercepts(red_alive):
            nonlocal margin
            d = bpos[:, None, :] - rpos[None, :, :]
            if swept:  # closest approach of the pair's relative motion d0 -> d over the step
                d0 = before[0][:, None, :] - before[1][None, :, :]
                dd = d - d0
                den = dd[..., 0] * dd[..., 0] + dd[..., 1] * dd[..., 1]
                num = -(d0[..., 0] * dd[..., 0] + d0[..., 1] * dd[..., 1])
                u = np.clip(num / np.maximum(den, f32(1e-12)), f32(0), f32(1))
                d = d0 + u[..., None] * dd
            d2 = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
            live = blue_alive[:, None] & red_alive[None, :]
            if live.any():
                margin = min(margin, float(np.min(np.abs(d2[live] - pair * pair))) / float(pair * pair))
            hit = (d2 <= pair * pair) & live
            return hit.any(axis=1), hit.any(axis=0)

        def strikes(red_alive):
            nonlocal margin
            d = rpos - self.target
            d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
            live = red_alive & self.target_alive
            if live.any():
                margin = min(margin, float(np.min(np.abs(d2[live] - strike * strike))) / float(strike * strike))
            return live & (d2 <= strike * strike)

        if cfg.collision_order == "target_first":
            at_target = strikes(red_alive)
            red_alive = red_alive & ~at_target
            blue_hit, red_hit = intercepts(red_alive)
            red_alive = red_alive & ~red_hit
        else:
            blue_hit, red_hit = intercepts(red_alive)
            red_alive = red_alive & ~red_hit
            at_target = strikes(red_alive)
            red_alive = red_alive & ~at_target
        for b, hit in zip(self.blues, blue_hit):
            b.alive = b.alive and not hit
        for r, alive in zip(self.reds, red_alive):
            r.alive = bool(alive)
        self.target_alive = self.target_alive and not at_target.any()
        self.reds_destroyed += int(red_hit.sum())
        self.margin = margin

    def _end_cause(self) -> int:
        if not self.target_alive:
            return TARGET_HIT
        if not any(r.alive for r in self.reds):
            return REDS_DESTROYED
        if not any(b.alive for b in self.blues):
            return BLUES_DESTROYED
        if self.t >= self.config.t_max:
            return TIMEOUT
        return RUNNING

    # -------------------------------------------------------------- whole episodes

    def outcome(self) -> Outcome:
        win = self.done and self.target_alive and not any(r.alive for r in self.reds)
        return Outcome(win=bool(win), steps=self.t, cause=self.cause, reds_destroyed=self.reds_destroyed,
                       blues_lost=sum(not b.alive for b in self.blues))

    def snapshot(self) -> Snapshot:
        def team(ts):
            return (np.array([a.pos for a in ts], np.float32).reshape(-1, 2),
                    np.array([a.heading for a in ts], np.float32), np.array([a.speed for a in ts], np.float32),
                    np.array([a.alive for a in ts], bool))
        b, r = team(self.blues), team(self.reds)
        return Snapshot(self.t, *b, *r, self.target_alive, self.done, self.cause, self.reds_destroyed, self.margin,
                        self.turn_margin, self.near)

    def load(self, state) -> None:
        """Overwrite the dynamic state with another simulator's (a runtime.sim.State of
        one episode, or anything with .blue/.red (pos, heading, speed, alive),
        .target_alive, .t, .done, .cause, .reds_destroyed); spawn-time values stay.
        For one-step ("teacher-forced") comparisons."""
        for team, src in ((self.blues, state.blue), (self.reds, state.red)):
            pos, heading, speed, alive = (np.asarray(getattr(src, f)) for f in ("pos", "heading", "speed", "alive"))
            for i, d in enumerate(team):
                d.pos = pos[i].astype(np.float32).copy()
                d.heading, d.speed, d.alive = f32(heading[i]), f32(speed[i]), bool(alive[i])
        self.target_alive = bool(np.asarray(state.target_alive))
        self.t = int(np.asarray(state.t))
        self.done = bool(np.asarray(state.done))
        self.cause = int(np.asarray(state.cause))
        self.reds_destroyed = int(np.asarray(state.reds_destroyed))

    def run(self, *, record: bool = False, max_steps: int | None = None):
        """Step until done (or max_steps). Returns the Outcome, and with record=True
        also the list of Snapshots (launch first, one per step)."""
        snaps = [self.snapshot()] if record else None
        n = 0
        while not self.done and (max_steps is None or n < max_steps):
            self.step()
            n += 1
            if record:
                snaps.append(self.snapshot())
        return (self.outcome(), snaps) if record else self.outcome()


def run_episodes(keys, chromosomes, blue_table, red_table, config, *, max_seconds: float | None = None,
                 cache_draws: bool = True):
    """Episodes one after another: keys[e] with chromosomes[e]. Stops early (between
    steps) once max_seconds have passed. Returns (outcomes, agent_steps, seconds):
    agent_steps = (reds + blues) x steps simulated of each episode."""
    import time

    blue_classes, red_classes = policy_classes(blue_table), policy_classes(red_table)
    keys, chromosomes = list(keys), list(chromosomes)  # unstacking a key array compiles: not in the timing
    outcomes, agent_steps = [], 0
    t0 = time.perf_counter()
    for key, chrom in zip(keys, chromosomes):
        ep = Engagement(key, chrom, blue_table, red_table, config, blue_classes=blue_classes,
                        red_classes=red_classes, cache_draws=cache_draws)
        n_agents = len(ep.blues) + len(ep.reds)
        while not ep.done:
            ep.step()
            agent_steps += n_agents
            if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
                break
        if ep.done:
            outcomes.append(ep.outcome())
        if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
            break
    return outcomes, agent_steps, time.perf_counter() - t0


__all__ = ["Drone", "Engagement", "Outcome", "Policy", "Snapshot", "controller", "policy_classes", "run_episodes",
           "to_action"]
