"""The branch-free certificate: inspect the jaxpr of every compiled program and
of the table dispatch, and reject data-dependent control flow and host callbacks.

A `scan` is allowed: its trip count is fixed when the program is traced, so it
is a counted loop, not a branch (the prelude's `rank` counts, member by member,
the members before each one; a loop rather than a K x K broadcast, because
XLA's CPU fusion would recompute the key expression for every pair)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from hdsl.compiler.prelude import TeamView, observe

FORBIDDEN = frozenset({
    "cond", "while", "switch",
    "pure_callback", "io_callback", "debug_callback", "callback", "host_callback", "outside_call",
})


def example_view(n: int = 4, m: int = 5, seed: int = 0) -> TeamView:
    """A random but well-formed TeamView, for tracing and for tests."""
    rng = np.random.default_rng(seed)
    f32 = np.float32
    return TeamView(
        pos=jnp.asarray(rng.uniform(-1, 1, (n, 2)), f32),
        vel=jnp.asarray(rng.uniform(-0.1, 0.1, (n, 2)), f32),
        heading=jnp.asarray(rng.uniform(-np.pi, np.pi, n), f32),
        speed=jnp.asarray(rng.uniform(0.05, 0.2, n), f32),
        alive=jnp.asarray(rng.uniform(size=n) < 0.8),
        spawn_pos=jnp.asarray(rng.uniform(-0.3, 0.3, (n, 2)), f32),
        spawn_heading=jnp.asarray(rng.uniform(-np.pi, np.pi, n), f32),
        squad=jnp.asarray(rng.integers(0, 2, n), jnp.int32),
        slot=jnp.asarray(np.arange(n) % 3, jnp.int32),
        squad_size=jnp.asarray(np.full(n, 3), jnp.int32),
        min_speed=jnp.float32(0.05),
        max_speed=jnp.float32(0.2),
        turn_rate=jnp.float32(3.0),
        foe_pos=jnp.asarray(rng.uniform(-1, 1, (m, 2)), f32),
        foe_vel=jnp.asarray(rng.uniform(-0.1, 0.1, (m, 2)), f32),
        foe_heading=jnp.asarray(rng.uniform(-np.pi, np.pi, m), f32),
        foe_speed=jnp.asarray(rng.uniform(0.05, 0.2, m), f32),
        foe_alive=jnp.asarray(rng.uniform(size=m) < 0.8),
        foe_group=jnp.asarray(rng.integers(0, 2, m), jnp.int32),
        foe_max_speed=jnp.float32(0.15),
        target=jnp.zeros(2, f32),
        t=jnp.float32(1.5),
        dt=jnp.float32(0.05),
    )


def _walk(jaxpr, counts: Counter) -> None:
    for eqn in jaxpr.eqns:
        counts[eqn.primitive.name] += 1
        for v in eqn.params.values():
            for sub in _sub_jaxprs(v):
                _walk(sub, counts)


def _sub_jaxprs(v):
    if isinstance(v, jax.extend.core.ClosedJaxpr) if hasattr(jax, "extend") else False:
        yield v.jaxpr
    elif hasattr(v, "eqns"):
        yield v
    elif hasattr(v, "jaxpr") and hasattr(v.jaxpr, "eqns"):
        yield v.jaxpr
    elif isinstance(v, (tuple, list)):
        for x in v:
            yield from _sub_jaxprs(x)


@dataclass
class Certificate:
    """What one program (or the dispatch) lowers to: ``counts`` of each JAX primitive
    in its jaxpr; ``ok`` when none of them branches (``forbidden`` lists any that do)."""

    name: str
    counts: Counter = field(default_factory=Counter)

    @property
    def forbidden(self) -> dict[str, int]:
        """The branching primitives found, with their counts (empty when ``ok``)."""
        return {k: v for k, v in self.counts.items() if k in FORBIDDEN}

    @property
    def ok(self) -> bool:
        """True when the program is branch-free."""
        return not self.forbidden

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def primitive_counts(fn, *args) -> Counter:
    counts: Counter = Counter()
    closed = jax.make_jaxpr(fn)(*args)
    _walk(closed.jaxpr, counts)
    return counts


def certify(table, n: int = 4, m: int = 5) -> list[Certificate]:
    """A certificate for each program of the table and one for the dispatch."""
    view = example_view(n, m)
    key = jax.random.key(0)
    ig = jnp.zeros((max(table.n_int, 0),), jnp.int32)
    fg = jnp.zeros((max(table.n_float, 0),), jnp.float32)
    obs = observe(view, 0)
    out = []
    for name, fn in zip(table.names, table.functions):
        out.append(Certificate(name, primitive_counts(fn, obs, ig, fg, key, key)))
    hid = jnp.zeros((n,), jnp.int32)
    igs = jnp.zeros((n, table.n_int), jnp.int32)
    fgs = jnp.zeros((n, table.n_float), jnp.float32)
    out.append(Certificate("<table dispatch>", primitive_counts(table.act, key, key, view, hid, igs, fgs)))
    return out
