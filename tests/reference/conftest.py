"""Fixtures of the differential tests: the bench simulators (loaded by path, since
bench/ is not a package) and the shipped tables, compiled once per session."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


def load_bench(name: str):
    """bench/<name>.py as module `name` (the bench scripts import each other by plain name)."""
    if name in sys.modules and getattr(sys.modules[name], "__file__", None) == str(BENCH / f"{name}.py"):
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def oo_sim():
    return load_bench("oo_sim")


@pytest.fixture(scope="session")
def numpy_sim():
    return load_bench("numpy_sim")


@pytest.fixture(scope="session")
def library():
    """(blue table of the 11 shipped heuristics, red table of the shipped attacker)."""
    from hdsl.compiler.table import build_table
    from hdsl.heuristics import library_paths
    from hdsl.runtime import sim

    return build_table(paths=library_paths()), sim.default_red_table()


# ---------------------------------------------------------------- random contact trials


def _contacts(b_from, b_to, r_from, r_to, ba, ra, reach, swept):
    """Float64, written apart from the simulators: (blue hit (E, N), red hit (E, R), the
    squared distance of each pair (E, N, R) at its test point): the closest approach
    over the step (both flying straight) when swept, else the end of the step."""
    d = b_to[:, :, None] - r_to[:, None]
    if swept:
        d0 = b_from[:, :, None] - r_from[:, None]
        dd = d - d0
        u = np.clip(-np.sum(d0 * dd, axis=-1) / np.maximum(np.sum(dd * dd, axis=-1), 1e-300), 0, 1)
        d = d0 + u[..., None] * dd
    d2 = np.sum(d * d, axis=-1)
    hit = (d2 <= reach * reach) & ba[:, :, None] & ra[:, None, :]
    return hit.any(axis=2), hit.any(axis=1), d2


def contact_trials(config, n_blues: int, n_reds: int, n: int, seed: int):
    """n random collision checks: every agent's float32 position after a step's move
    (b_to (n, N, 2), r_to (n, R, 2)) in a box a few reaches wide, far from the target,
    and before it (b_from, r_from: at most a step's travel at full speed away), alive
    masks ba, ra; with what the model says (config.collision_test): blue_hit, red_hit,
    rel (n,) the smallest |d^2 - reach^2| / reach^2 over living pairs (inf if none), and
    clear (n,): no pair so near the threshold that float32 rounding may decide it.

    Checks that the draw exercises the test: many contacts and, when swept, many
    that the end-of-step test misses and a margin that differs from the end-of-step one."""
    rng = np.random.default_rng(seed)
    swept = config.collision_test == "swept"
    reach = float(np.float32(config.blue_radius + config.red_radius))

    def positions(k, vmax):
        to = np.asarray([0.5, -0.3]) + rng.uniform(-3 * reach, 3 * reach, (n, k, 2))
        angle = rng.uniform(0, 2 * np.pi, (n, k))
        step = rng.uniform(0, vmax * config.dt, (n, k))[..., None] * np.stack([np.cos(angle), np.sin(angle)], -1)
        return (to - step).astype(np.float32), to.astype(np.float32)

    b_from, b_to = positions(n_blues, config.blue_max_speed)
    r_from, r_to = positions(n_reds, config.red_max_speed)
    ba, ra = rng.random((n, n_blues)) < 0.85, rng.random((n, n_reds)) < 0.85
    xs = [x.astype(np.float64) for x in (b_from, b_to, r_from, r_to)]
    live = ba[:, :, None] & ra[:, None, :]

    def rel_of(d2):
        return np.where(live, np.abs(d2 - reach * reach) / (reach * reach), np.inf).min(axis=(1, 2))

    blue_hit, red_hit, d2 = _contacts(*xs, ba, ra, reach, swept)
    end_hit, _, end_d2 = _contacts(*xs, ba, ra, reach, False)
    rel = rel_of(d2)
    clear = rel > 1e-4
    assert clear.mean() > 0.95
    assert blue_hit.sum() > n // 4
    if swept:
        assert (blue_hit & ~end_hit).sum() > n // 20
        some = np.isfinite(rel)
        assert np.mean(np.abs(rel[some] - rel_of(end_d2)[some]) > 1e-2) > 0.2
    return SimpleNamespace(b_from=b_from, b_to=b_to, r_from=r_from, r_to=r_to, ba=ba, ra=ra, blue_hit=blue_hit,
                           red_hit=red_hit, rel=rel, clear=clear)


def jax_contacts(library, config, chrom, trials):
    """runtime/sim.py's resolve_collisions on each trial (the state before the move as
    `before`): (blue alive (n, N), red alive (n, R), reds destroyed (n,)) after it."""
    import jax

    from hdsl.runtime import sim

    blue, red = library
    template = sim.reset(jax.random.key(73), chrom, sim.Tables(blue, red), config)

    def at(pb, pr, alive_b, alive_r):
        return dataclasses.replace(template, blue=dataclasses.replace(template.blue, pos=pb, alive=alive_b),
                                   red=dataclasses.replace(template.red, pos=pr, alive=alive_r))

    def resolve(bf, bt, rf, rt, a_b, a_r):
        out = sim.resolve_collisions(at(bt, rt, a_b, a_r), config, at(bf, rf, a_b, a_r))
        return out.blue.alive, out.red.alive, out.reds_destroyed

    t = trials
    return tuple(np.asarray(x) for x in jax.jit(jax.vmap(resolve))(t.b_from, t.b_to, t.r_from, t.r_to, t.ba, t.ra))
