"""Stage 1 GA throughput, printed as JSON.

Times one generation of the paper preset (population 1024 x 128 episodes) at
3 reds x 4 blues, through the same padded evaluator Stage 1 uses (every cell is
padded to 5 reds x 8 blues so one compilation serves all 40 cells), and
extrapolates the wall-clock of the whole paper-preset Stage 1 (40 cells x 128
generations, plus the library re-evaluations) on this machine.

    python bench/ga.py [--fraction 0.125] [--cells 1x1,3x4,5x8] [--json]

--fraction times that share of the generation's episodes (the rate does not
depend on the share once the pool is full) to keep the run short on a CPU.
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fraction", type=float, default=0.125, help="share of one paper generation to time")
    ap.add_argument("--cells", default="1x1,3x4,5x8", help="cells whose rates are averaged for the extrapolation")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    from hdsl.cli._run_common import load_tables
    from hdsl.runtime import ga
    from hdsl.runtime.runconfig import load_run_config
    from hdsl.runtime.sim import Tables
    from hdsl.runtime.stage1 import Evaluator, cells, ga_params

    cfg = load_run_config("paper")
    blue, red = load_tables(cfg)
    tables = Tables(blue, red)
    P, E = cfg.ga.population, cfg.ga.episodes
    n_pop = max(8, int(P * args.fraction))
    ev = Evaluator(tables, cfg.sim, pop=n_pop, items=min(cfg.stage1.chunk, n_pop * E), slots=min(cfg.stage1.chunk, n_pop * E),
                   team=(cfg.stage1.reds[1], cfg.stage1.blues[1]))
    rows = []
    compile_s = None
    for cell in args.cells.split(","):
        r, b = (int(x) for x in cell.split("x"))
        params = ga_params(cfg, r, b, blue, len(cfg.sim.warehouses))
        state = ga.init(jax.random.key(0), params)
        pop = jax.tree_util.tree_map(lambda x: x[:n_pop], state.population)
        t0 = time.perf_counter()
        ev.wins(jax.random.key(1), pop, E)
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        wins = ev.wins(jax.random.key(2), pop, E)
        dt = time.perf_counter() - t0
        if compile_s is None:
            compile_s = max(0.0, first - dt)
        rate = n_pop * E / dt
        rows.append({"cell": f"{r}x{b}", "episodes": n_pop * E, "seconds": round(dt, 3), "episodes_per_s": round(rate, 1),
                     "win_rate": round(float(np.mean(wins)) / E, 3)})
    rate = float(np.mean([row["episodes_per_s"] for row in rows]))
    gen_eps = P * E
    n_cells = len(cells(cfg))
    reeval = (cfg.stage1.library + 2 * max(1, P // 10)) * cfg.stage1.reeval_episodes + cfg.stage1.table_episodes
    total_eps = n_cells * (cfg.ga.generations * gen_eps + reeval)
    at = next((row for row in rows if row["cell"] == "3x4"), rows[0])
    out = {
        "device": str(jax.devices()[0]),
        "preset": "paper",
        "generation_episodes": gen_eps,
        "timed_fraction": n_pop / P,
        "cells": rows,
        "one_generation_3x4_s": round(gen_eps / at["episodes_per_s"], 1),
        "episodes_per_s_3x4": at["episodes_per_s"],
        "stage1_total_episodes": total_eps,
        "stage1_extrapolated_hours": round(total_eps / rate / 3600, 2),
        "compile_s": round(compile_s or 0.0, 1),
        "note": "every cell runs padded to 5x8, so the per-episode cost is that of the padded shape; the extrapolation averages the cells given",
    }
    print(json.dumps(out, indent=None if args.json else 2))


if __name__ == "__main__":
    main()
