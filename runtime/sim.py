"""The batched engagement simulator, in pure functional JAX.

The model (paper, supplementary "Formal Problem Definition"; constants in
`SimConfig`; the full write-up is docs/simulator.md):

* Every agent is (pos, heading θ, speed v, alive). Each step, each living agent's
  program returns an `Intent`; the controller turns it into (turn, accel) in
  [-1, 1]^2, and   θ += ω_max·turn·dt;  v = clip(v + accel·dt, v_min, v_max);
  pos += v·(cos θ, sin θ)·dt   (new v, new θ). Dead agents never move or act.
* Collisions, after every living agent has moved (simultaneous, symmetric):
  every red within blue_radius + red_radius of a living blue dies, and every blue
  within reach of a living red dies (so a blue touching two reds takes both down);
  a red within red_radius + target_radius of the target destroys it and dies.
  `SimConfig.collision_order` says which check comes first (default: blue-red).
* The episode ends when the target is hit, all reds are dead, all blues are dead,
  or t >= t_max steps. Several at once: the cause is the first of
  TARGET_HIT > REDS_DESTROYED > BLUES_DESTROYED > TIMEOUT, so blue wins
  (payoff 1) exactly when the cause is REDS_DESTROYED: every red dead, target up.

Layers (STYLE.md): `reset` / `step` (one episode, one step), `run_episode`
(`lax.while_loop` until done), `run_batch` (many episode keys) and
`evaluate_population` (many chromosomes x shared episode keys: common random
numbers). The last two run on a pool of `chunk` episode slots: slots step
together in blocks of `block` steps, and after each block every slot whose
episode has ended is refilled with the next episode of the work list, so a
finished episode costs nothing but the rest of its block, and memory is bounded
by the pool size. The work list is spread over all devices (in a multi-process
launch, every process's: runtime/distributed.py); on a CPU,
the commands ask JAX for one device per core first (runtime/devices.py), so
every core simulates its own part of the list.

Keys: every episode has its own key, `episode_keys(key, E)[e] = fold_in(key, e)`
(so episode e is the same episode whatever E is). `reset` and `step` both take
that episode key. It splits (once, `split_episode_key`) into five: the reds'
launch key, the blues' launch key, a step root (step t gives the blue table
fold_in(root, 2t) and the red table fold_in(root, 2t + 1)), and one per-episode
key per team (the tables' `ekey`, the same at every step). Keys are never stored
in the state. Same key, same chromosome => same result,
whatever the batch, the pool size or the number of devices.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path
from typing import Any, Protocol

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from hdsl.compiler.prelude import Intent, TeamView
from hdsl.runtime.chromosome import (
    Chromosome, assign_red_groups, default_genes, homogeneous_team, population_size, squad_slots, stack, take,
    validate,
)
from hdsl.runtime.config import SimConfig
from hdsl.runtime.controller import advance, heading_vector, to_action

_TWO_PI = 2.0 * math.pi


class Cause(enum.IntEnum):
    """Why an episode ended: ``REDS_DESTROYED`` (1, blue wins), ``TARGET_HIT`` (2),
    ``BLUES_DESTROYED`` (3), ``TIMEOUT`` (4); ``RUNNING`` (0) until then. When several
    hold at once the priority is 2 > 1 > 3 > 4. An ``IntEnum``: ``Cause(int(x))``
    names an outcome's ``cause``, and a member equals its int."""

    RUNNING = 0
    REDS_DESTROYED = 1  # every red is dead and the target stands: blue wins
    TARGET_HIT = 2  # a red reached the target
    BLUES_DESTROYED = 3  # every blue is dead (and some red lives)
    TIMEOUT = 4  # t reached t_max


class HeuristicTableLike(Protocol):
    """The part of `hdsl.compiler.table.HeuristicTable` the simulator uses."""

    names: tuple[str, ...]
    n_int: int
    n_float: int
    hash: str

    def act(self, key, ekey, view: TeamView, hid, igenes, fgenes) -> Intent:
        """Each agent's intent. hid -1 marks an agent whose intent will not be
        used (dead, or in a finished episode): any intent may be returned for it,
        and a table does well to skip it."""


def _act(table: HeuristicTableLike, key, ekey, view: TeamView, hid, igenes, fgenes) -> Intent:
    """table.act on one episode's view, or on a batch-last pool's view.

    A compiled table (`batch_last = True`) takes the pool's view as it is; any
    other table is written for one episode, so it is vmapped over the slot axis."""
    if jnp.ndim(view.alive) == 1 or getattr(table, "batch_last", False):
        return table.act(key, ekey, view, hid, igenes, fgenes)
    view = view._replace(target=view.target[:, 0])
    axes = TeamView(*(None if f == "target" or jnp.ndim(x) == 0 else -1 for f, x in zip(TeamView._fields, view)))
    return jax.vmap(table.act, in_axes=(0, 0, axes, -1, -1, -1), out_axes=-1)(key, ekey, view, hid, igenes, fgenes)


def _static_key(table):
    """How a table takes part in Tables' hash and equality: itself when hashable (a
    HeuristicTable compares by content hash), else its identity."""
    try:
        hash(table)
    except TypeError:
        return ("id", id(table))
    return table


class Tables:
    """The two policies of an engagement: the blue heuristic table and the red
    (attacker) table. A static argument under jit, never traced: two Tables are
    equal when their tables are (a HeuristicTable compares by its content hash;
    an object without a hash, by identity), so equal tables reuse compiled code."""

    __slots__ = ("blue", "red")

    def __init__(self, blue: HeuristicTableLike, red: HeuristicTableLike):
        self.blue = blue
        self.red = red

    def _key(self):
        return (_static_key(self.blue), _static_key(self.red))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Tables) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        return f"Tables(blue={getattr(self.blue, 'names', '?')}, red={getattr(self.red, 'names', '?')})"


# ---------------------------------------------------------------- pytrees


def _pytree(cls):
    return jax.tree_util.register_dataclass(dataclass(frozen=True)(cls))


@_pytree
class Team:
    """One side's agents. K = team size (N blues or R reds)."""

    pos: jax.Array  # (K, 2) float32
    heading: jax.Array  # (K,) float32, in [-π, π)
    speed: jax.Array  # (K,) float32
    alive: jax.Array  # (K,) bool
    # per-episode constants
    spawn_pos: jax.Array  # (K, 2) float32
    spawn_heading: jax.Array  # (K,) float32
    squad: jax.Array  # (K,) int32: blue sub-team / the group a red is allocated to
    slot: jax.Array  # (K,) int32: index within the squad
    squad_size: jax.Array  # (K,) int32: size of the squad
    # derived, carried so that a step computes it once: (cos, sin) of heading
    dir: jax.Array | None = None  # (K, 2) float32; None: derived from heading by reset / the step


@_pytree
class Attackers:
    """What every red runs: its attacker program and that program's genes."""

    hid: jax.Array  # (R,) int32: program index in the red table
    igenes: jax.Array  # (R, n_int_red) int32
    fgenes: jax.Array  # (R, n_float_red) float32


@_pytree
class State:
    """One episode. Stepping a finished episode (done) returns it unchanged."""

    blue: Team  # N agents
    red: Team  # R agents
    attackers: Attackers  # per-episode constant
    target_alive: jax.Array  # () bool
    t: jax.Array  # () int32: steps taken
    done: jax.Array  # () bool
    cause: jax.Array  # () int32: a Cause; RUNNING until done
    reds_destroyed: jax.Array  # () int32: reds killed by blues (not counting one that hit the target)
    # per-episode constants: each team's draw uniforms, drawn once at launch (see _episode_draws);
    # None when its table has no draw (or is not a compiled hdsl table): its ekey is used instead
    blue_draws: jax.Array | None = None  # (N, sites) float32
    red_draws: jax.Array | None = None  # (R, sites) float32


@_pytree
class Outcome:
    """How one episode ended (leaves gain leading axes in a batch: (E,), (P, E))."""

    win: jax.Array  # () bool: every red dead and the target standing (cause == REDS_DESTROYED)
    steps: jax.Array  # () int32: the step at which the episode ended
    cause: jax.Array  # () int32: a Cause
    reds_destroyed: jax.Array  # () int32: reds killed by blues
    blues_lost: jax.Array  # () int32: blues dead at the end (of those present: padding not counted)


@_pytree
class Evaluation:
    """A population's results over shared episodes."""

    outcomes: Outcome  # leaves (P, E)
    win_rate: jax.Array  # (P,) float32: mean of outcomes.win over the E episodes


# ---------------------------------------------------------------- keys


def episode_keys(key: jax.Array, n_episodes: int) -> jax.Array:
    """(E,) episode keys: key e is fold_in(key, e), independent of n_episodes."""
    return jax.vmap(lambda e: jax.random.fold_in(key, e))(jnp.arange(n_episodes, dtype=jnp.uint32))


@_pytree
class EpisodeKeys:
    """The keys one episode key splits into (one split, so none ever collides).

    Derived once per episode by `split_episode_key`; loops carry them so that a
    step costs one fold_in of keys, not a split of the episode key."""

    red_launch: jax.Array  # () key: the reds' launch draws
    blue_launch: jax.Array  # () key: the blues' launch draws
    steps: jax.Array  # () key: step t's keys are fold_in(steps, 2t) (blue) and fold_in(steps, 2t + 1) (red)
    blue: jax.Array  # () key: the blue table's per-episode key (ekey)
    red: jax.Array  # () key: the red table's per-episode key (ekey)


def split_episode_key(key: jax.Array) -> EpisodeKeys:
    k = jax.random.split(key, 5)
    return EpisodeKeys(red_launch=k[0], blue_launch=k[1], steps=k[2], blue=k[3], red=k[4])


def _step_keys(keys: EpisodeKeys, t):
    """(blue key, red key) of step t, from one batched fold_in (batch-last states:
    keys (S,), t (S,) give (S,) keys)."""
    if jnp.ndim(t):
        return jax.vmap(_step_keys)(keys, t)
    t = jnp.asarray(t, jnp.uint32)
    k = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(keys.steps, jnp.stack([2 * t, 2 * t + 1]))
    return k[0], k[1]


# ---------------------------------------------------------------- launch


def _red_program_index(table: HeuristicTableLike, program: str | None) -> int:
    """The index of config.red_program in the red table: by name, else by the stem
    of an .hdsl path, else the table's only program; the first one if None."""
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
    raise ValueError(f"sim.red_program: {program!r} is not in the attacker table {names}")


def default_attackers(n_reds: int, table: HeuristicTableLike, config: SimConfig) -> Attackers:
    """Every red runs config.red_program (default: the table's first program) with
    its declared parameter defaults (`default_genes`)."""
    hid = _red_program_index(table, config.red_program)
    ig, fg = default_genes(table, hid)
    return Attackers(
        hid=jnp.full((n_reds,), hid, jnp.int32),
        igenes=jnp.broadcast_to(jnp.asarray(ig, jnp.int32), (n_reds, table.n_int)),
        fgenes=jnp.broadcast_to(jnp.asarray(fg, jnp.float32), (n_reds, table.n_float)),
    )


def _wrap(a):
    return jnp.mod(a + math.pi, _TWO_PI) - math.pi


def _episode_draws(table, ekey, n: int):
    """The uniforms of every `draw` of a compiled table for n agents, (n, sites)
    float32, drawn once at launch from the team's episode key (the generated
    module's `episode_uniforms`); the table's programs then read them instead of
    hashing the episode key at every step, with exactly the same values. None for
    a table without draws or one not compiled by hdsl (it gets the key)."""
    module = getattr(table, "_module", None)
    if not getattr(module, "DRAW_SITES", 0) or not getattr(table, "batch_last", False):
        return None
    return module.episode_uniforms(ekey, n)


def reset(key: jax.Array, chromosome: Chromosome, tables: Tables, config: SimConfig,
          attackers: Attackers | None = None) -> State:
    """The state at launch of the episode with this (episode) key.

    Reds: distance U[red_spawn_radius] from the target at a uniform bearing, speed
    U[red_min_speed, red_max_speed], heading at the target; allocated to sub-teams
    by `assign_red_groups` (bearing order, runs of chromosome.group_sizes).
    Blues: at warehouses[warehouse mod W], speed blue_min_speed, uniform heading."""
    n_reds, n_blues = chromosome.n_reds, chromosome.n_blues
    if attackers is None:
        attackers = default_attackers(n_reds, tables.red, config)
    keys = split_episode_key(key)
    target = jnp.asarray(config.target, jnp.float32)

    # One draw per team: the reds' launch never depends on the blue team (nor on its size).
    u = jax.random.uniform(keys.red_launch, (n_reds, 3), jnp.float32)
    lo, hi = config.red_spawn_radius
    bearing = _TWO_PI * u[:, 0]
    radius = lo + (hi - lo) * u[:, 1]
    if config.red_ring_reds is not None:  # a ring that widens with the swarm: bounded density at launch
        present = jnp.sum(jnp.maximum(chromosome.group_sizes, 0)).astype(jnp.float32)
        radius = radius * jnp.sqrt(jnp.maximum(present / jnp.float32(config.red_ring_reds), 1.0))
    red_pos = target + radius[:, None] * jnp.stack([jnp.cos(bearing), jnp.sin(bearing)], axis=-1)
    red_heading = _wrap(bearing + math.pi)
    red_speed = config.red_min_speed + (config.red_max_speed - config.red_min_speed) * u[:, 2]
    # Reds beyond sum(group_sizes) and blues with squad < 0 are absent: dead from
    # launch. This lets teams of many sizes share one compiled shape (padding).
    red_present = jnp.arange(n_reds) < jnp.sum(jnp.maximum(chromosome.group_sizes, 0))
    group, slot, size = assign_red_groups(jnp.where(red_present, bearing, 4 * math.pi), chromosome.group_sizes)
    red = Team(red_pos, red_heading, red_speed, red_present,
               red_pos, red_heading, group, slot, size, heading_vector(red_heading))

    houses = jnp.asarray(config.warehouses, jnp.float32)  # (W, 2)
    blue_pos = houses[jnp.mod(chromosome.warehouse, houses.shape[0])]
    blue_heading = _wrap(_TWO_PI * jax.random.uniform(keys.blue_launch, (n_blues,), jnp.float32))
    blue_speed = jnp.full((n_blues,), config.blue_min_speed, jnp.float32)
    b_slot, b_size = squad_slots(chromosome.squad)
    blue = Team(blue_pos, blue_heading, blue_speed, chromosome.squad >= 0,
                blue_pos, blue_heading, chromosome.squad, b_slot, b_size, heading_vector(blue_heading))

    return State(blue=blue, red=red, attackers=attackers, target_alive=jnp.bool_(True),
                 t=jnp.int32(0), done=jnp.bool_(False), cause=jnp.int32(Cause.RUNNING),
                 reds_destroyed=jnp.int32(0), blue_draws=_episode_draws(tables.blue, keys.blue, n_blues),
                 red_draws=_episode_draws(tables.red, keys.red, n_reds))


# ---------------------------------------------------------------- one step


def _limits(config: SimConfig, side: str):
    """(min_speed, max_speed, turn_rate) of a side, as float32 scalars."""
    f = jnp.float32
    if side == "blue":
        return f(config.blue_min_speed), f(config.blue_max_speed), f(config.blue_turn_rate)
    return f(config.red_min_speed), f(config.red_max_speed), f(config.red_turn_rate)


def _with_direction(team: Team) -> Team:
    """The team with its heading's unit vector filled in (a Team built by hand may lack it)."""
    return team if team.dir is not None else replace(team, dir=heading_vector(team.heading))


def _velocity(team: Team):
    return team.speed[:, None] * team.dir


def _target(config: SimConfig, like):
    """The target position (2,), or (2, 1) for a batch-last state (`like` = its t)."""
    return jnp.asarray(config.target, jnp.float32).reshape((2,) + (1,) * jnp.ndim(like))


def team_view(state: State, side: str, config: SimConfig) -> TeamView:
    """What `side` ("blue" or "red") sees: its own team, the other as foes."""
    own, foe = (state.blue, state.red) if side == "blue" else (state.red, state.blue)
    own, foe = _with_direction(own), _with_direction(foe)
    lo, hi, turn = _limits(config, side)
    _, foe_hi, _ = _limits(config, "red" if side == "blue" else "blue")
    dt = jnp.float32(config.dt)
    return TeamView(
        pos=own.pos, vel=_velocity(own), heading=own.heading, speed=own.speed, alive=own.alive,
        spawn_pos=own.spawn_pos, spawn_heading=own.spawn_heading,
        squad=own.squad, slot=own.slot, squad_size=own.squad_size,
        min_speed=lo, max_speed=hi, turn_rate=turn,
        foe_pos=foe.pos, foe_vel=_velocity(foe), foe_heading=foe.heading, foe_speed=foe.speed,
        foe_alive=foe.alive, foe_group=foe.squad, foe_max_speed=foe_hi,
        target=_target(config, state.t),
        t=state.t.astype(jnp.float32) * dt,  # seconds
        dt=dt,
    )


def _fly(team: Team, intent: Intent, config: SimConfig, side: str) -> Team:
    """Controller + dynamics for the living members of a team; the dead stay put."""
    lo, hi, turn_rate = _limits(config, side)
    dt = jnp.float32(config.dt)
    turn, accel = to_action(intent, team.pos, team.heading, team.speed, lo, hi, turn_rate, dt, team.dir)
    pos, heading, speed, direction = advance(turn, accel, team.pos, team.heading, team.speed, lo, hi, turn_rate, dt)
    a = team.alive
    return replace(team, pos=jnp.where(a[:, None], pos, team.pos), heading=jnp.where(a, heading, team.heading),
                   speed=jnp.where(a, speed, team.speed), dir=jnp.where(a[:, None], direction, team.dir))


def _intercepts(blue_pos, blue_alive, red_pos, red_alive, reach, blue_from=None, red_from=None):
    """(blue_hit (N,), red_hit (R,)): living agents within reach of a living foe.

    With blue_from / red_from (the positions before this step's move), "within
    reach" means at any moment of the step, both moving in a straight line
    (the swept test); without, at the end of the step only (the sampled test)."""
    d = blue_pos[:, None] - red_pos[None]  # (N, R, 2) (batch-last: (N, R, 2, S))
    if blue_from is not None:
        # Closest approach of the pair's relative motion d0 -> d over the step.
        d0 = blue_from[:, None] - red_from[None]
        dd = d - d0
        den = dd[:, :, 0] * dd[:, :, 0] + dd[:, :, 1] * dd[:, :, 1]
        num = -(d0[:, :, 0] * dd[:, :, 0] + d0[:, :, 1] * dd[:, :, 1])
        u = jnp.clip(num / jnp.maximum(den, jnp.float32(1e-12)), 0.0, 1.0)
        d = d0 + u[:, :, None] * dd
    near = (d[:, :, 0] * d[:, :, 0] + d[:, :, 1] * d[:, :, 1]) <= reach * reach
    hit = near & blue_alive[:, None] & red_alive[None, :]
    return jnp.any(hit, axis=1), jnp.any(hit, axis=0)


def _at_target(red_pos, red_alive, target, reach):
    d = red_pos - target
    return red_alive & ((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]) <= reach * reach)


def resolve_collisions(state: State, config: SimConfig, before: State | None = None) -> State:
    """Remove the agents that collide at their current positions (see the module
    doc), update the target and the kill count. Time and termination unchanged.

    With config.collision_test == "swept", blue-red pairs are tested over the
    whole step, from `before`'s positions (the state before the move; None:
    no motion, the sampled test)."""
    f = jnp.float32
    swept = config.collision_test == "swept" and before is not None
    blue_from = before.blue.pos if swept else None
    red_from = before.red.pos if swept else None
    target = _target(config, state.t)
    pair = f(config.blue_radius + config.red_radius)
    strike = f(config.red_radius + config.target_radius)
    blue, red = state.blue, state.red
    red_alive = red.alive

    def strikes(red_alive):
        return _at_target(red.pos, red_alive, target, strike) & state.target_alive

    if config.collision_order == "target_first":
        at_target = strikes(red_alive)
        red_alive = red_alive & ~at_target
        blue_hit, red_hit = _intercepts(blue.pos, blue.alive, red.pos, red_alive, pair, blue_from, red_from)
        red_alive = red_alive & ~red_hit
    else:  # intercept_first
        blue_hit, red_hit = _intercepts(blue.pos, blue.alive, red.pos, red_alive, pair, blue_from, red_from)
        red_alive = red_alive & ~red_hit
        at_target = strikes(red_alive)
        red_alive = red_alive & ~at_target

    return replace(
        state,
        blue=replace(blue, alive=blue.alive & ~blue_hit),
        red=replace(red, alive=red_alive),
        target_alive=state.target_alive & ~jnp.any(at_target, axis=0),
        reds_destroyed=state.reds_destroyed + jnp.sum(red_hit, axis=0, dtype=jnp.int32),
    )


def end_cause(state: State, config: SimConfig):
    """The Cause implied by the state now (RUNNING if none), by priority."""
    c = jnp.int32
    return jnp.where(
        ~state.target_alive, c(Cause.TARGET_HIT),
        jnp.where(~jnp.any(state.red.alive, axis=0), c(Cause.REDS_DESTROYED),
                  jnp.where(~jnp.any(state.blue.alive, axis=0), c(Cause.BLUES_DESTROYED),
                            jnp.where(state.t >= config.t_max, c(Cause.TIMEOUT), c(Cause.RUNNING)))))


def step(key: jax.Array, state: State, chromosome: Chromosome, tables: Tables, config: SimConfig) -> State:
    """One step of the episode whose key is `key` (the episode key, as for reset).

    Both teams observe the same (pre-move) state and act; every living agent
    moves; collisions are resolved; t advances; termination is checked. A done
    state is returned unchanged."""
    return _step(split_episode_key(key), state, chromosome, tables, config)


def _step(keys: EpisodeKeys, state: State, chromosome: Chromosome, tables: Tables, config: SimConfig) -> State:
    state = replace(state, blue=_with_direction(state.blue), red=_with_direction(state.red))
    k_blue, k_red = _step_keys(keys, state.t)
    ek_blue = keys.blue if state.blue_draws is None else state.blue_draws
    ek_red = keys.red if state.red_draws is None else state.red_draws
    blue_intent = _act(tables.blue, k_blue, ek_blue, team_view(state, "blue", config),
                       chromosome.hid, chromosome.igenes, chromosome.fgenes)
    red_intent = _act(tables.red, k_red, ek_red, team_view(state, "red", config),
                      state.attackers.hid, state.attackers.igenes, state.attackers.fgenes)
    moved = replace(state, blue=_fly(state.blue, blue_intent, config, "blue"),
                    red=_fly(state.red, red_intent, config, "red"))
    # Collisions run in a conditional (skipped once every episode of a batch has
    # ended). Its operands are materialised, which is the point: without it XLA
    # fuses the whole controller and dynamics into the pairwise collision test
    # and recomputes each agent's move once per foe, ~2x the cost of the rest
    # of a step. (XLA's CPU pipeline drops optimization barriers before fusion.)
    if config.collision_test == "swept":
        hit = lax.cond(jnp.all(moved.done), lambda s, b: s, lambda s, b: resolve_collisions(s, config, b), moved, state)
    else:
        hit = lax.cond(jnp.all(moved.done), lambda s: s, lambda s: resolve_collisions(s, config), moved)
    hit = replace(hit, t=hit.t + 1)
    cause = end_cause(hit, config)
    new = replace(hit, done=cause != Cause.RUNNING, cause=cause)
    return _select(state.done, state, new)


def _select(pred, on_true, on_false):
    """Branch-free `on_true if pred else on_false` over a pytree (a select, never a blend)."""
    return jax.tree_util.tree_map(lambda a, b: lax.select(jnp.broadcast_to(pred, a.shape), a, b),
                                  on_true, on_false)


def outcome(state: State) -> Outcome:
    """The outcome of an (ended) episode; of a running one: win False, cause RUNNING."""
    win = state.done & state.target_alive & ~jnp.any(state.red.alive, axis=0)
    return Outcome(
        win=win, steps=state.t, cause=state.cause, reds_destroyed=state.reds_destroyed,
        blues_lost=jnp.sum(~state.blue.alive & (state.blue.squad >= 0), axis=0, dtype=jnp.int32),  # absent (padding) blues not counted
    )


# ---------------------------------------------------------------- one episode


def check_inputs(chromosome: Chromosome, tables: Tables, attackers: Attackers | None = None) -> None:
    """Raise ValueError if the chromosome (or population) or the attackers do not fit
    the tables. Shapes are always checked; values (index ranges, group sizes) too
    when the arrays are concrete (not traced)."""
    if not isinstance(tables, Tables):
        raise TypeError(f"tables must be a sim.Tables, got {type(tables).__name__}")
    blue = tables.blue
    if chromosome.igenes.shape[-1] != blue.n_int or chromosome.fgenes.shape[-1] != blue.n_float:
        raise ValueError(
            f"chromosome genes ({chromosome.igenes.shape[-1]} int, {chromosome.fgenes.shape[-1]} float per blue) "
            f"do not fit the blue table ({blue.n_int} int, {blue.n_float} float)")
    if attackers is not None:
        r, red = chromosome.n_reds, tables.red
        if attackers.hid.shape != (r,) or attackers.igenes.shape != (r, red.n_int) \
                or attackers.fgenes.shape != (r, red.n_float):
            raise ValueError(f"attackers: shapes {attackers.hid.shape}, {attackers.igenes.shape}, "
                             f"{attackers.fgenes.shape} do not fit {r} reds and the red table "
                             f"({red.n_int} int, {red.n_float} float genes)")
    if not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(chromosome)):
        validate(chromosome, n_heuristics=len(blue.names), n_int=blue.n_int, n_float=blue.n_float)


def _run_episode(key, chromosome, tables, config, attackers=None):
    state = reset(key, chromosome, tables, config, attackers)
    keys = split_episode_key(key)
    final = lax.while_loop(lambda s: ~s.done, lambda s: _step(keys, s, chromosome, tables, config), state)
    return outcome(final)


_run_episode_jit = jax.jit(_run_episode, static_argnames=("tables", "config"))


def run_episode(key: jax.Array, chromosome: Chromosome, tables: Tables, config: SimConfig,
                attackers: Attackers | None = None) -> Outcome:
    """One whole episode: reset, then step until done (a `lax.while_loop`, so it
    stops as soon as the episode ends). `key` is the episode key."""
    check_inputs(chromosome, tables, attackers)
    return _run_episode_jit(key, chromosome, tables, config, attackers)


def _trajectory(key, chromosome, tables, config, attackers=None, n_steps=None):
    state = reset(key, chromosome, tables, config, attackers)
    keys = split_episode_key(key)

    def body(s, _):
        s = _step(keys, s, chromosome, tables, config)
        return s, s

    _, states = lax.scan(body, state, None, length=config.t_max if n_steps is None else n_steps)
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), state, states)


_trajectory_jit = jax.jit(_trajectory, static_argnames=("tables", "config", "n_steps"))


def trajectory(key: jax.Array, chromosome: Chromosome, tables: Tables, config: SimConfig,
               attackers: Attackers | None = None, n_steps: int | None = None) -> State:
    """The whole episode, state by state, for plots and inspection.

    Returns a State whose leaves have a leading (T + 1,) axis, the launch state
    first, T = n_steps (default config.t_max). It always runs T steps (once done,
    the state stays put), so prefer run_episode / run_batch for outcomes only."""
    check_inputs(chromosome, tables, attackers)
    return _trajectory_jit(key, chromosome, tables, config, attackers, n_steps)


# ---------------------------------------------------------------- the episode pool


def _pool(item_keys, item_pop, population, attackers, *, tables, config, slots, block):
    """Run a work list on a pool of `slots` episode slots.

    item_keys (W,) episode keys; item_pop (W,) int32 chromosome index of each
    item, or -1 for padding, which must come after every real item. Returns the
    Outcome of every item, leaves (W,); a padding item's outcome is meaningless.

    Slots step in lockstep, `block` steps at a time (a lax.scan; a done slot is
    frozen; blues dead or done when a block starts run no program in it,
    `_acting`). After each block, each slot whose episode ended writes its outcome
    and is given the next item, which the next block launches before it steps
    (the first block launches every slot). The loop ends when every slot is
    idle, that is, when the real items are done: padding costs nothing.

    The pool is batch-last: every leaf of the slots' states, chromosomes and
    keys has the slot axis LAST (pos (K, 2, S), alive (K, S), t (S,)), and `_step`
    runs on the whole pool at once, unvmapped. XLA's CPU code then vectorises
    over the slots (contiguous) instead of over tiny agent and component axes,
    which is several times faster than vmapping one episode's step."""
    n_items = item_pop.shape[0]
    idle = jnp.sum(item_pop >= 0, dtype=jnp.int32)  # the position after the last real item

    def load(position):
        """Key, chromosome and launch state of the item at `position` of the list."""
        at = jnp.minimum(position, n_items - 1)
        valid = position < idle
        key = item_keys[at]
        chrom = take(population, jnp.maximum(item_pop[at], 0))
        state = reset(key, chrom, tables, config, attackers)
        state = replace(state, done=state.done | ~valid)  # an idle slot holds a finished episode
        return split_episode_key(key), chrom, state

    def load_all(positions):
        """The items at `positions` (S,), loaded, as batch-last pytrees."""
        return _slots_last(jax.vmap(load)(positions))

    def run_block(carry):
        position, next_position, fresh, key, chrom, state, results = carry
        new_key, new_chrom, new_state = load_all(position)  # the one launch in the program (see below)
        key = _select_rows(fresh, new_key, key)
        chrom = _select_rows(fresh, new_chrom, chrom)
        state = _select_rows(fresh, new_state, state)
        acting = _acting(chrom, state)

        def one(s, _):
            return _step(key, s, acting, tables, config), None

        state, _ = lax.scan(one, state, None, length=block)
        finished = state.done & (position < idle)
        out = outcome(state)
        where = jnp.where(finished, position, n_items)  # out of range: dropped
        results = jax.tree_util.tree_map(lambda r, o: r.at[where].set(o, mode="drop"), results, out)
        order = jnp.cumsum(finished.astype(jnp.int32)) - 1
        position = jnp.where(finished, jnp.minimum(next_position + order, idle), position)
        next_position = jnp.minimum(next_position + jnp.sum(finished, dtype=jnp.int32), idle)
        return position, next_position, finished, key, chrom, state, results

    # Every slot is loaded by the first block's refill, so the launch (`reset`, a
    # large part of the program) is traced and compiled once, not twice; the
    # loop starts from placeholders of the right shapes, all replaced then.
    position = jnp.minimum(jnp.arange(slots, dtype=jnp.int32), idle)
    shapes = jax.eval_shape(load_all, position)
    key, chrom, state = jax.tree_util.tree_map(partial(_placeholder, item_keys[0]), shapes)
    results = jax.tree_util.tree_map(lambda x: jnp.zeros((n_items,) + x.shape[:-1], x.dtype),
                                     jax.eval_shape(outcome, state))
    carry = (position, jnp.minimum(jnp.int32(slots), idle), jnp.ones((slots,), bool), key, chrom, state, results)
    carry = lax.while_loop(lambda c: jnp.any(c[0] < idle), run_block, carry)
    return carry[-1]


def _placeholder(key_like, shape):
    """An array of `shape` (a jax.ShapeDtypeStruct) whose values are never used:
    zeros, or `key_like` (a key) broadcast where the dtype is a key."""
    if jax.dtypes.issubdtype(shape.dtype, jax.dtypes.prng_key):
        return jnp.broadcast_to(key_like, shape.shape)
    return jnp.zeros(shape.shape, shape.dtype)


def _acting(chrom: Chromosome, state: State) -> Chromosome:
    """The chromosomes as a block of steps runs them: a blue that is dead, or in a
    slot whose episode has ended, when the block starts gets hid -1, no program.

    Its intent would be unused (the dead stay put, a done slot is frozen), so
    outcomes are unchanged; a compiled table's grouped dispatch then skips it.
    hid stays constant through the block, so the dispatch's ordering by program
    is computed once a block, not once a step."""
    return replace(chrom, hid=jnp.where(state.blue.alive & ~state.done, chrom.hid, -1))


def _slots_last(tree):
    """A batch-first pytree (leading slot axis) made batch-last (the slot axis last)."""
    return jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, 0, -1), tree)


def _select_rows(mask, on_true, on_false):
    """Per-slot select over a batch-last pytree: slot s from on_true where mask[s] (keys included)."""
    def sel(a, b):
        return lax.select(jnp.broadcast_to(mask, a.shape), a, b)
    return jax.tree_util.tree_map(sel, on_true, on_false)


def _run_items(item_keys, item_pop, population, attackers, *, tables, config, slots, block, mesh):
    """The work list's outcomes, on one pool of `slots` or one pool per device.

    On n devices, device d runs items d, d + n, d + 2n, ...: each gets its share
    of the real items (the padding, a suffix of the list, stays a suffix of every
    part), and the list is padded with idle items to a multiple of n."""
    if attackers is None:
        attackers = default_attackers(population.n_reds, tables.red, config)
    run = partial(_pool, tables=tables, config=config, slots=slots, block=block)
    if mesh is None:
        return run(item_keys, item_pop, population, attackers)
    n_dev, w = mesh.devices.size, item_pop.shape[0]
    pad = -w % n_dev
    item_keys = jnp.concatenate([item_keys, jnp.broadcast_to(item_keys[:1], (pad,) + item_keys.shape[1:])])
    item_pop = jnp.concatenate([item_pop, jnp.full((pad,), -1, jnp.int32)])
    deal = lambda x: jnp.swapaxes(x.reshape((-1, n_dev) + x.shape[1:]), 0, 1).reshape(x.shape)  # noqa: E731
    undeal = lambda x: jnp.swapaxes(x.reshape((n_dev, -1) + x.shape[1:]), 0, 1).reshape(x.shape)[:w]  # noqa: E731
    spec = PartitionSpec("d")
    out = jax.shard_map(
        run, mesh=mesh, in_specs=(spec, spec, PartitionSpec(), PartitionSpec()),
        out_specs=spec, check_vma=False,
    )(deal(item_keys), deal(item_pop), population, attackers)
    if mesh.is_multi_process:  # every process gets every outcome (an all-gather; runtime/distributed.py)
        out = lax.with_sharding_constraint(out, NamedSharding(mesh, PartitionSpec()))
    return jax.tree_util.tree_map(undeal, out)


_run_items_jit = jax.jit(_run_items, static_argnames=("tables", "config", "slots", "block", "mesh"))


def _evaluate(key, population, attackers, *, n_episodes, tables, config, slots, block, mesh, n_items):
    keys = episode_keys(key, n_episodes)
    work = jnp.arange(n_items, dtype=jnp.int32)
    results = _run_items(keys[work % n_episodes], work // n_episodes, population, attackers, tables=tables,
                         config=config, slots=slots, block=block, mesh=mesh)
    p = population_size(population)
    outcomes = jax.tree_util.tree_map(lambda x: x.reshape((p, n_episodes) + x.shape[1:]), results)
    return Evaluation(outcomes=outcomes, win_rate=jnp.mean(outcomes.win.astype(jnp.float32), axis=1))


_evaluate_jit = jax.jit(
    _evaluate, static_argnames=("n_episodes", "tables", "config", "slots", "block", "mesh", "n_items"))

_MESHES: dict[tuple, Mesh] = {}


def _mesh(devices) -> Mesh | None:
    """The 1-D mesh "d" over `devices` (default: every device of every process of the
    launch, jax.devices(); one process: its own devices), or None for one device."""
    devices = tuple(jax.devices() if devices is None else devices)
    if len(devices) <= 1:
        return None
    ids = tuple(d.id for d in devices)
    if ids not in _MESHES:
        _MESHES[ids] = Mesh(np.array(devices), ("d",))
    return _MESHES[ids]


def evaluate_population(key: jax.Array, chromosomes: Chromosome, n_episodes: int, tables: Tables,
                        config: SimConfig, *, attackers: Attackers | None = None, chunk: int = 512,
                        block: int = 16, devices: Any = None) -> Evaluation:
    """Every chromosome of a population (leading axis P) against the same E episodes.

    Episode e has key fold_in(key, e) for every chromosome (common random numbers),
    so differences in win rate come from the teams, not the draws.

    chunk: the number of episodes simulated at once (the pool size; memory is
      O(chunk), whatever P * E is). The default, 512, was the fastest on a 2-core
      CPU for the shipped table (docs/simulator.md); an accelerator wants far
      more (tens of thousands). block: steps between refills of the pool; a
      finished episode idles for at most block - 1 steps. devices: where to run
      (default: all devices, jax.devices()); the P * E work list is dealt over them
      (see _run_items), each with a pool of chunk // devices slots.
      Results do not depend on chunk, block or the number of devices."""
    if n_episodes < 1:
        raise ValueError("n_episodes must be >= 1")
    if chunk < 1 or block < 1:
        raise ValueError("chunk and block must be >= 1")
    p = population_size(chromosomes)
    check_inputs(chromosomes, tables, attackers)
    mesh = _mesh(devices)
    n_dev = 1 if mesh is None else mesh.devices.size
    n_items = p * n_episodes
    slots = max(1, min(chunk // n_dev, -(-n_items // n_dev)))
    return _evaluate_jit(key, chromosomes, attackers, n_episodes=n_episodes, tables=tables, config=config,
                         slots=slots, block=block, mesh=mesh, n_items=n_items)


def evaluate_items(item_keys: jax.Array, item_pop: jax.Array, population: Chromosome, tables: Tables,
                   config: SimConfig, *, attackers: Attackers | None = None, slots: int = 512, block: int = 16,
                   devices: Any = None) -> Outcome:
    """Outcomes of an explicit work list: item i is chromosome item_pop[i] on the
    episode with key item_keys[i]; item_pop = -1 marks padding, which must come
    after every real item and costs nothing. Outcome leaves (W,).

    With fixed W, population size and slots, calls of any real length share one
    compiled program; the pipeline uses this to compile once per team shape.
    On several devices, device d runs items d, d + n, d + 2n, ... (n devices; the
    list is padded to a multiple of n), each on a pool of slots // n slots.

    `slots` is an upper bound: on CPU devices the pool is at most CPU_POOL_SLOTS
    in all (`pool_slots`), since a larger CPU pool only lengthens the tail of
    slots stepped after their episodes end; results never depend on it."""
    mesh = _mesh(devices)
    n_dev = 1 if mesh is None else mesh.devices.size
    slots = pool_slots(slots, devices)
    return _run_items_jit(item_keys, jnp.asarray(item_pop, jnp.int32), population, attackers, tables=tables,
                          config=config, slots=max(1, slots // n_dev), block=block, mesh=mesh)


CPU_POOL_SLOTS = 512  # evaluate_population's default chunk: the fastest CPU pool measured (docs/simulator.md)


def pool_slots(slots: int, devices: Any = None) -> int:
    """The pool size (over all devices) evaluate_items uses for `slots`: at most
    CPU_POOL_SLOTS on CPU devices, `slots` on an accelerator. Measured on the paper
    preset's Stage 1 (bench/ga.py, 1,024 x 128 episodes a generation, padded 5x8):
    65,536 slots, 19.1 s (1x1) and 51.1 s (5x8) a generation; 512 slots, 7.8 s and
    14.7 s, with the same outcomes."""
    devices = tuple(jax.devices() if devices is None else devices)
    if devices and all(d.platform == "cpu" for d in devices):
        return min(slots, CPU_POOL_SLOTS)
    return slots


def run_batch(key: jax.Array, chromosome: Chromosome, n_episodes: int, tables: Tables, config: SimConfig,
              **kwargs) -> Outcome:
    """One chromosome over E episodes (keys fold_in(key, e)); Outcome leaves (E,).

    Keyword arguments as for evaluate_population (attackers, chunk, block, devices)."""
    pop = jax.tree_util.tree_map(lambda x: x[None], chromosome)
    ev = evaluate_population(key, pop, n_episodes, tables, config, **kwargs)
    return jax.tree_util.tree_map(lambda x: x[0], ev.outcomes)


@functools.cache
def default_red_table():
    """The shipped default attacker (heuristics/attackers/sinusoid.hdsl), compiled once."""
    from hdsl.compiler.table import build_table
    from hdsl.heuristics import attacker_path

    return build_table(paths=[str(attacker_path())], kind="attacker")


def evaluate_table_homogeneous(table: HeuristicTableLike, reds: int, blues: int, episodes: int, seed: int, *,
                               red_table: HeuristicTableLike | None = None, config: SimConfig | None = None,
                               **kwargs) -> list[float]:
    """The win rate of each program of `table`, in table order, when all `blues`
    defenders run it with its default parameters (blue i at warehouse i mod W)
    against `reds` attackers, over `episodes` episodes from key(seed) -- the same
    episodes for every program. red_table defaults to the shipped attacker,
    config to SimConfig(); other keyword arguments go to evaluate_population."""
    config = SimConfig() if config is None else config
    red_table = default_red_table() if red_table is None else red_table
    teams = stack([homogeneous_team(table, h, blues, reds, config.n_warehouses) for h in range(len(table.names))])
    ev = evaluate_population(jax.random.key(seed), teams, episodes, Tables(table, red_table), config, **kwargs)
    return [float(x) for x in np.asarray(ev.win_rate)]


__all__ = [
    "Attackers", "Cause", "EpisodeKeys", "Evaluation", "HeuristicTableLike", "Outcome", "State", "Tables", "Team",
    "CPU_POOL_SLOTS", "check_inputs", "default_attackers", "default_red_table", "end_cause", "evaluate_table_homogeneous", "episode_keys", "evaluate_population", "outcome", "pool_slots",
    "reset", "resolve_collisions", "run_batch", "run_episode", "split_episode_key", "step", "team_view",
    "trajectory",
]
