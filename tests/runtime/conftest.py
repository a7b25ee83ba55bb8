"""Fixtures for the simulator tests: small fake heuristic tables with the interface
of `hdsl.compiler.table.HeuristicTable` (names, n_int, n_float, hash, and a pure
`act(key, ekey, view, hid, igenes, fgenes) -> Intent`), written by hand in JAX.

They stand in for compiled tables so the simulator is tested on its own; the
simulator only ever uses that interface. (The sharding test's subprocess loads
this file by path to build the same tables.)"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

from hdsl.compiler.prelude import MOVE, SEEK, STEER, Intent, TeamView
from hdsl.runtime.chromosome import make_chromosome
from hdsl.runtime.config import SimConfig
from hdsl.runtime.sim import Tables

_BIG = 1e30


def _nearest(view: TeamView, mask):
    """(N,) index of the nearest foe among mask (N, M), and (N,) whether one exists."""
    d = view.pos[:, None, :] - view.foe_pos[None, :, :]
    d2 = jnp.where(mask, jnp.sum(d * d, axis=-1), _BIG)
    return jnp.argmin(d2, axis=1), jnp.any(mask, axis=1)


class FakeBlueTable:
    """Four blue heuristics, computed for every agent and selected by hid (like the real table).

    0 seek_nearest  seek the nearest living red allocated to my sub-team (any red if
                    none is allocated and alive; the target if no red lives)
    1 lead_pursuit  seek that red's position led by its velocity * eta * lead,
                    lead = 2 * fgene[0]
    2 orbit         circle the target at radius 0.1 + 0.5 * fgene[0] (MOVE)
    3 jitter        steer with a random turn from the step key, full throttle
    igene[0] is unused (present so the int-gene plumbing is exercised)."""

    names = ("seek_nearest", "lead_pursuit", "orbit", "jitter")
    n_int = 1
    n_float = 1
    hash = "fake-blue-1"

    def act(self, key, ekey, view: TeamView, hid, igenes, fgenes) -> Intent:
        n = view.pos.shape[0]
        live = view.foe_alive[None, :]
        allocated = live & (view.foe_group[None, :] == view.squad[:, None])
        mask = jnp.where(jnp.any(allocated, axis=1, keepdims=True), allocated, live)
        idx, found = _nearest(view, mask)
        foe = view.foe_pos[idx]
        chase = jnp.where(found[:, None], foe, view.target[None, :])

        eta = jnp.sqrt(jnp.sum((foe - view.pos) ** 2, axis=-1)) / jnp.maximum(view.max_speed, 1e-6)
        lead = 2.0 * jnp.clip(fgenes[:, 0], 0.0, 1.0)
        led = jnp.where(found[:, None], foe + view.foe_vel[idx] * (eta * lead)[:, None], view.target[None, :])

        rel = view.pos - view.target[None, :]
        dist = jnp.sqrt(jnp.sum(rel * rel, axis=-1))
        radial = rel / jnp.maximum(dist, 1e-6)[:, None]
        tangent = jnp.stack([-radial[:, 1], radial[:, 0]], axis=-1)
        radius = 0.1 + 0.5 * jnp.clip(fgenes[:, 0], 0.0, 1.0)
        orbit = (tangent + 4.0 * (radius - dist)[:, None] * radial) * view.max_speed

        turn = jax.random.uniform(key, (n,), jnp.float32, -1.0, 1.0)
        jitter = jnp.stack([turn, jnp.ones_like(turn)], axis=-1)

        kinds = jnp.array([SEEK, SEEK, MOVE, STEER], jnp.int32)
        vecs = jnp.stack([chase, led, orbit, jitter])  # (H, N, 2)
        h = jnp.clip(hid, 0, len(self.names) - 1)
        return Intent(kinds[h], vecs[h, jnp.arange(n)])


class FakeRedTable:
    """One attacker program: head for the target with a sinusoidal heading offset
    amp * sin(freq * t), amp ~ U[-0.2, 0.2] and freq ~ U[1, 4] drawn per agent from
    the episode key (so fixed for the episode), keeping the launch speed (MOVE)."""

    names = ("sinusoid",)
    n_int = 0
    n_float = 0
    hash = "fake-red-1"

    def act(self, key, ekey, view: TeamView, hid, igenes, fgenes) -> Intent:
        n = view.pos.shape[0]
        # One draw per agent and episode: the same ekey every step gives the same numbers.
        u = jax.random.uniform(ekey, (n, 2), jnp.float32)
        amp = -0.2 + 0.4 * u[:, 0]
        freq = 1.0 + 3.0 * u[:, 1]
        to_target = view.target[None, :] - view.pos
        d = jnp.sqrt(jnp.sum(to_target * to_target, axis=-1))
        u = to_target / jnp.maximum(d, 1e-9)[:, None]
        a = amp * jnp.sin(freq * view.t)
        c, s = jnp.cos(a), jnp.sin(a)
        v = jnp.stack([c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]], axis=-1) * view.speed[:, None]
        return Intent(jnp.full((n,), MOVE, jnp.int32), v)


class ConstantTable:
    """Every agent returns the same intent (for hand-made states)."""

    names = ("constant",)
    n_int = 0
    n_float = 0

    def __init__(self, kind=STEER, vec=(0.0, 0.0)):
        self.kind = kind
        self.vec = vec
        self.hash = f"constant-{kind}-{vec}"

    def act(self, key, ekey, view: TeamView, hid, igenes, fgenes) -> Intent:
        n = view.pos.shape[0]
        return Intent(jnp.full((n,), self.kind, jnp.int32),
                      jnp.broadcast_to(jnp.asarray(self.vec, jnp.float32), (n, 2)))


def fake_tables() -> Tables:
    return Tables(FakeBlueTable(), FakeRedTable())


def seek_team(n_blues: int, n_reds: int, warehouses=None):
    """A team of seek_nearest blues, one per warehouse in turn."""
    w = list(range(n_blues)) if warehouses is None else warehouses
    return make_chromosome(jnp.zeros(n_blues, jnp.int32), jnp.asarray(w, jnp.int32),
                           jnp.zeros((n_blues, 1), jnp.int32), jnp.full((n_blues, 1), 0.5), n_reds=n_reds)


@pytest.fixture(scope="session")
def tables() -> Tables:
    return fake_tables()


@pytest.fixture(scope="session")
def config() -> SimConfig:
    """The hand-made-state tests' constants (reach 0.03 blue-red, 0.095 red-target): the dense-ring scenario's."""
    return SimConfig(scenario="dense-ring")


@pytest.fixture()
def seek_2v3():
    """Three seek_nearest blues (warehouses 0, 1, 2) against two reds."""
    return seek_team(3, 2)


_CONSTANT_TABLES: dict = {}


@pytest.fixture(scope="session")
def constant_tables():
    """A factory: constant_tables(blue=(kind, vec), red=(kind, vec)) -> Tables whose
    programs always return that intent. The same arguments give the same object,
    so jitted functions taking the tables as a static argument compile once."""

    def make(blue=(STEER, (0.0, 0.0)), red=(STEER, (0.0, 0.0))) -> Tables:
        key = (blue[0], tuple(blue[1]), red[0], tuple(red[1]))
        if key not in _CONSTANT_TABLES:
            _CONSTANT_TABLES[key] = Tables(ConstantTable(*blue), ConstantTable(*red))
        return _CONSTANT_TABLES[key]

    return make


@pytest.fixture(scope="session")
def make_seek_team():
    """The `seek_team(n_blues, n_reds, warehouses=None)` builder."""
    return seek_team
