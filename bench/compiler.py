"""Compiler benchmarks, printed as JSON.

1. Front end: parse + check + lower of the whole shipped library, in ms.
2. Compiled vs hand-written: predictive interception and threat-level
   assessment, once compiled from .hdsl and once written by hand in JAX the way
   a JAX user would, both vmapped over the same 100,000 agents' observations,
   jitted, timed side by side in one run. The goal is a ratio <= 1.05.

    python bench/compiler.py [--agents 100000] [--reds 5] [--repeats 30] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np


def front_end_ms(repeats: int) -> dict:
    from hdsl.compiler.lower import lower_program
    from hdsl.dsl.checker import check
    from hdsl.dsl.parser import parse
    from hdsl.heuristics import library_paths

    sources = [(str(p), p.read_text()) for p in library_paths()]
    times = {"parse": [], "check": [], "lower": [], "total": []}
    for _ in range(repeats):
        t0 = time.perf_counter()
        modules = [parse(text, path)[0] for path, text in sources]
        t1 = time.perf_counter()
        checked = [check(m)[0] for m in modules]
        t2 = time.perf_counter()
        for c in checked:
            for cp in c.programs:
                lower_program(cp)
        t3 = time.perf_counter()
        for k, v in zip(times, (t1 - t0, t2 - t1, t3 - t2, t3 - t0)):
            times[k].append(v * 1e3)
    return {k: round(statistics.median(v), 3) for k, v in times.items()} | {"programs": len(sources)}


# ---------------------------------------------------------------- hand-written JAX


def pi_hand(obs, pick, lead):
    """Predictive interception as a JAX user would write it."""
    me = obs.me
    reds = obs.allocated
    d = jnp.linalg.norm(reds.pos - me.pos, axis=-1)
    d = jnp.where(reds.alive, d, jnp.inf)
    order = jnp.argsort(d)
    n = reds.alive.sum()
    idx = order[jnp.clip(pick, 0, jnp.maximum(n - 1, 0))]
    has = n > 0
    q = jnp.where(has, reds.pos[idx], obs.target)
    qv = jnp.where(has, reds.vel[idx], 0.0)
    eta = jnp.linalg.norm(q - me.pos) / jnp.maximum(me.max_speed, 1e-6)
    return q + qv * eta * lead


def tla_hand(obs, pick, horizon):
    """Threat-level assessment (rank by distance minus closing speed) + constant-velocity intercept."""
    me = obs.me
    reds = obs.allocated
    to_t = obs.target - reds.pos
    dist_t = jnp.linalg.norm(to_t, axis=-1)
    closing = jnp.sum(reds.vel * to_t, axis=-1) / jnp.where(dist_t > 0, dist_t, 1.0)
    key = jnp.where(reds.alive, dist_t - horizon * closing, jnp.inf)
    order = jnp.argsort(key)
    n = reds.alive.sum()
    idx = order[jnp.clip(pick, 0, jnp.maximum(n - 1, 0))]
    has = n > 0
    rp = jnp.where(has, reds.pos[idx], obs.target)
    rv = jnp.where(has, reds.vel[idx], 0.0)
    d = rp - me.pos
    s = me.max_speed
    a = rv @ rv - s * s
    b = 2.0 * (d @ rv)
    c = d @ d
    disc = b * b - 4 * a * c
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    a_safe = jnp.where(jnp.abs(a) < 1e-9, 1.0, a)
    t1 = (-b - sq) / (2 * a_safe)
    t2 = (-b + sq) / (2 * a_safe)
    t = jnp.where(t1 > 0, t1, jnp.where(t2 > 0, t2, jnp.inf))
    t = jnp.where(disc >= 0, t, jnp.inf)
    t = jnp.where(jnp.abs(a) < 1e-9, jnp.where(b != 0, -c / jnp.where(b != 0, b, 1.0), -1.0), t)
    t = jnp.where((t > 0) & jnp.isfinite(t), t, jnp.linalg.norm(d) / jnp.maximum(s, 1e-6))
    return rp + rv * t


def batched_obs(n_agents: int, n_reds: int, seed: int = 0):
    from hdsl.compiler.certify import example_view
    from hdsl.compiler.prelude import observe

    views = [example_view(8, n_reds, seed=s) for s in range(16)]
    obs = [observe(views[i % 16], i % 8) for i in range(64)]
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *obs)
    reps = -(-n_agents // 64)
    return jax.tree_util.tree_map(lambda x: jnp.concatenate([x] * reps)[:n_agents], stacked)


def time_fn(fn, args, repeats: int) -> float:
    out = fn(*args)
    jax.block_until_ready(out)
    best = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best.append(time.perf_counter() - t0)
    return statistics.median(best)


def compiled_vs_hand(n_agents: int, n_reds: int, repeats: int) -> list[dict]:
    from hdsl.compiler.table import build_table
    from hdsl.heuristics import library_paths

    table = build_table(paths=library_paths())
    obs = batched_obs(n_agents, n_reds)
    rng = np.random.default_rng(1)
    key = jax.random.key(0)
    rows = []
    for name, hand, int_p, float_p in (
        ("predictive_interception", pi_hand, (0, 4), (0.0, 2.0)),
        ("threat_level_assessment", tla_hand, (0, 4), (0.0, 3.0)),
    ):
        h = table.index(name)
        fn = table.functions[h]
        ig = jnp.asarray(rng.integers(0, 1000, (n_agents, max(table.n_int, 1))), jnp.int32)
        fg = jnp.asarray(rng.uniform(size=(n_agents, max(table.n_float, 1))), jnp.float32)
        compiled = jax.jit(jax.vmap(lambda o, i, f: fn(o, i, f, key, key)[1]))
        pick = jnp.int32(int_p[0]) + jnp.mod(ig[:, 0], int_p[1] - int_p[0] + 1)
        cont = float_p[0] + (float_p[1] - float_p[0]) * fg[:, 0]
        handed = jax.jit(jax.vmap(hand))
        # same answers first
        a = np.asarray(compiled(obs, ig, fg))
        b = np.asarray(handed(obs, pick, cont))
        agree = float(np.max(np.abs(a - np.clip(b, -1e6, 1e6))))
        # interleave the two to share machine noise
        tc, th = [], []
        for _ in range(3):
            tc.append(time_fn(compiled, (obs, ig, fg), repeats))
            th.append(time_fn(handed, (obs, pick, cont), repeats))
        t_c, t_h = min(tc), min(th)
        rows.append({
            "heuristic": name, "agents": n_agents, "reds": n_reds,
            "compiled_ms": round(t_c * 1e3, 3), "hand_ms": round(t_h * 1e3, 3),
            "ratio": round(t_c / t_h, 3), "max_abs_diff": agree,
        })
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--agents", type=int, default=100_000)
    ap.add_argument("--reds", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--json", action="store_true", help="JSON only (the default output is JSON too, indented)")
    args = ap.parse_args()
    out = {
        "device": str(jax.devices()[0]),
        "front_end_ms": front_end_ms(max(5, args.repeats)),
        "compiled_vs_hand": compiled_vs_hand(args.agents, args.reds, args.repeats),
    }
    print(json.dumps(out, indent=None if args.json else 2))


if __name__ == "__main__":
    main()
