"""Stage 1 at the paper's budget, estimated honestly: whole GA generations timed, printed as JSON.

For a sample of cells across the 5 x 8 grid (large cells included), one whole
generation of the paper preset (population 1024, 128 episodes each: the
evaluation of every chromosome through Stage 1's own padded `Evaluator`, then
`ga.tell` and `ga.ask`) is timed after the simulator has been compiled, and the
wall-clock of the whole paper Stage 1 is extrapolated: 40 cells x 128
generations at the sampled cells' mean generation time, plus each cell's
library re-evaluations (at the measured episode rate). Compilation is
reported apart (`compile_s`, from JAX's compile events), since one compilation
serves every cell (each is padded to 5 reds x 8 blues).

    python bench/ga.py [--cells 1x1,2x4,3x6,4x2,5x8] [--fraction 1.0] [--slots N] [--json]

--fraction times that share of each generation's population (then scales the
time up; the default 1.0 times whole generations). --slots overrides the pool
size asked of the evaluator (default: Stage 1's own, min(stage1.chunk, P x E));
on a CPU, sim.evaluate_items caps it at sim.CPU_POOL_SLOTS (reported as
pool_slots).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cells", default="1x1,2x4,3x6,4x2,5x8", help="cells timed (RxB, comma-separated)")
    ap.add_argument("--fraction", type=float, default=1.0, help="share of a generation's population to time")
    ap.add_argument("--slots", type=int, default=None, help="evaluator pool size (default: Stage 1's)")
    ap.add_argument("--items", type=int, default=None, help="evaluator work-list length (default: Stage 1's)")
    ap.add_argument("--json", action="store_true", help="one line of JSON")
    args = ap.parse_args(argv)

    from hdsl.runtime.devices import use_cpu_cores

    use_cpu_cores()  # as hdslc evolve does, before JAX starts
    import jax
    import jax.monitoring
    import numpy as np

    compile_events: dict[str, float] = collections.defaultdict(float)

    def on_duration(event, duration, **_):
        if event in ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                     "/jax/core/compile/backend_compile_duration"):
            compile_events[event] += duration

    jax.monitoring.register_event_duration_secs_listener(on_duration)

    from hdsl.cli._run_common import load_tables
    from hdsl.runtime import ga
    from hdsl.runtime.runconfig import load_run_config
    from hdsl.runtime.sim import Tables, pool_slots
    from hdsl.runtime.stage1 import Evaluator, cells, ga_params

    cfg = load_run_config("paper")
    blue, red = load_tables(cfg)
    tables = Tables(blue, red)
    P, E = cfg.ga.population, cfg.ga.episodes
    n_pop = max(8, int(round(P * args.fraction)))
    items = args.items or min(cfg.stage1.chunk, n_pop * E)
    slots = args.slots or min(cfg.stage1.chunk, n_pop * E)
    ev = Evaluator(tables, cfg.sim, pop=n_pop, items=items, slots=slots,
                   team=(cfg.stage1.reds[1], cfg.stage1.blues[1]))
    load0 = os.getloadavg()

    # compile once (every cell shares the padded shape), on a one-episode call
    params = ga_params(cfg, 1, 1, blue, len(cfg.sim.warehouses))
    t0 = time.perf_counter()
    ev.wins(jax.random.key(99), ga.init(jax.random.key(98), ga.GAParams(**{**params.__dict__, "population": n_pop})
                                        ).population, 1)
    from hdsl.runtime.sim import episode_keys

    episode_keys(jax.random.key(0), E).block_until_ready()  # the keys of E episodes: one more small compile
    first_call_s = time.perf_counter() - t0
    compile_s = sum(compile_events.values())

    rows = []
    for cell in args.cells.split(","):
        r, b = (int(x) for x in cell.split("x"))
        params = ga_params(cfg, r, b, blue, len(cfg.sim.warehouses))
        params = ga.GAParams(**{**params.__dict__, "population": n_pop})
        state = ga.init(jax.random.key(r * 10 + b), params)
        before = sum(compile_events.values())
        t0 = time.perf_counter()
        wins = ev.wins(jax.random.key(2), state.population, E)  # the generation's evaluation
        t_eval = time.perf_counter() - t0
        state = ga.tell(state, state.population, wins / E, params)
        nxt = ga.ask(jax.random.key(3), state, params)
        t_gen = time.perf_counter() - t0
        assert nxt.hid.shape == (n_pop, b)
        rows.append({"cell": f"{r}x{b}", "population_timed": n_pop, "episodes": n_pop * E,
                     "generation_s": round(t_gen / (n_pop / P), 2), "evaluation_s_timed": round(t_eval, 2),
                     "ga_s_timed": round(t_gen - t_eval, 4), "episodes_per_s": round(n_pop * E / t_eval, 1),
                     "win_rate": round(float(np.mean(wins)) / E, 4),
                     "compile_s_during": round(sum(compile_events.values()) - before, 2)})
        print(f"  {rows[-1]}", file=sys.stderr, flush=True)

    gen_s = float(np.mean([row["generation_s"] for row in rows]))
    rate = float(np.mean([row["episodes_per_s"] for row in rows]))
    n_cells = len(cells(cfg))
    s1 = cfg.stage1
    # per cell after its GA: the library re-evaluated (set A), the random and final top-10% (set A), the best on set B
    reeval_eps = (s1.library + 2 * max(1, -(-P // 10))) * s1.reeval_episodes + s1.table_episodes
    seconds = n_cells * (cfg.ga.generations * gen_s + reeval_eps / rate)
    out = {
        "device": str(jax.devices()[0]), "devices": len(jax.devices()), "preset": "paper",
        "population": P, "episodes": E, "generations": cfg.ga.generations, "cells_in_grid": n_cells,
        "evaluator": {"pop": n_pop, "items": items, "slots": slots, "pool_slots": pool_slots(slots),
                      "padded_team": [s1.reds[1], s1.blues[1]]},
        "cells": rows, "generation_s_mean": round(gen_s, 2), "episodes_per_s_mean": round(rate, 1),
        "paper_stage1_hours": round(seconds / 3600, 2), "compile_s": round(compile_s, 2),
        "first_call_s": round(first_call_s, 2), "load_average": [round(x, 2) for x in load0],
        "load_average_end": [round(x, 2) for x in os.getloadavg()],
        "note": ("paper_stage1_hours = 40 cells x (128 x mean generation time of the cells timed + re-evaluation "
                 "episodes / mean episode rate), compilation apart (compile_s, once for the whole stage); every "
                 "cell runs padded to 5x8, as Stage 1 runs it"),
    }
    print(json.dumps(out, indent=None if args.json else 1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
