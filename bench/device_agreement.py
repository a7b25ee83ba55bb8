"""Do the outcomes of a large batch agree between one device and all of them?

Evaluates random chromosomes of the full shipped table on one JAX CPU device and
on every device (one per core), the same episodes, and prints JSON: how many
episodes differ, in which outcome fields, and a few of them. Small runs agree
bit for bit (tests/runtime, tests/cli); a large one shows what floating point
leaves: XLA's CPU compiler turns a multiply and an add into one fused
multiply-add (one rounding instead of two) where it fuses them, and the programs
for one device and for several are fused differently, so an episode can move by
a rounding step and, rarely, end differently. Run it with
`XLA_FLAGS=--xla_cpu_max_isa=AVX` (no FMA instructions) to see that the
difference goes away.

    python bench/device_agreement.py [--scenario 10x15] [--episodes 8192] [--chromosomes 64]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="10x15", help="RxB (reds x blues)")
    ap.add_argument("--episodes", type=int, default=8192, help="episodes in all (a multiple of --chromosomes)")
    ap.add_argument("--chromosomes", type=int, default=64)
    ap.add_argument("--seed", type=int, default=2)
    args = ap.parse_args(argv)
    try:
        n_reds, n_blues = (int(x) for x in args.scenario.lower().split("x"))
    except ValueError:
        ap.error(f"--scenario {args.scenario!r}: expected RxB, e.g. 10x15")
    if args.chromosomes < 1 or args.episodes < args.chromosomes or args.episodes % args.chromosomes:
        ap.error("--episodes must be a positive multiple of --chromosomes")

    from hdsl.runtime.devices import use_cpu_cores

    use_cpu_cores()
    import jax
    import jax.numpy as jnp
    import numpy as np

    from hdsl.compiler.table import build_table
    from hdsl.heuristics import library_paths
    from hdsl.runtime import sim
    from hdsl.runtime.config import SimConfig
    from random_teams import random_chromosomes

    config = SimConfig()
    blue = build_table(paths=library_paths())
    tables = sim.Tables(blue, sim.default_red_table())
    pop = random_chromosomes(blue, n_reds, n_blues, args.chromosomes, 1000 * n_reds + n_blues, config.n_warehouses)
    pop = jax.tree_util.tree_map(jnp.asarray, pop)
    key = jax.random.key(args.seed)
    per = args.episodes // args.chromosomes
    devices = jax.devices()
    t0 = time.perf_counter()
    runs = {}
    for n in sorted({1, len(devices)}):
        ev = sim.evaluate_population(key, pop, per, tables, config, devices=devices[:n])
        runs[n] = {f.name: np.asarray(getattr(ev.outcomes, f.name)) for f in dataclasses.fields(ev.outcomes)}
    one, many = runs[1], runs[len(devices)]
    differ = np.zeros(one["win"].shape, bool)
    fields = {}
    for name in one:
        d = one[name] != many[name]
        if d.ndim > 2:
            d = d.reshape(d.shape[:2] + (-1,)).any(axis=-1)
        if d.any():
            fields[name] = int(d.sum())
        differ |= d
    where = np.argwhere(differ)[:10]
    print(json.dumps({
        "scenario": args.scenario, "episodes": int(differ.size), "devices": [1, len(devices)],
        "xla_flags": os.environ.get("XLA_FLAGS", ""), "episodes_differing": int(differ.sum()),
        "fields_differing": fields,
        "examples": [{"chromosome": int(c), "episode": int(e),
                      **{f: [one[f][c, e].tolist(), many[f][c, e].tolist()] for f in fields}} for c, e in where],
        "wins": [int(one["win"].sum()), int(many["win"].sum())], "seconds": round(time.perf_counter() - t0, 1),
    }, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
