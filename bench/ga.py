"""Stage 1 at the paper's budget, estimated honestly: whole GA generations timed, printed as JSON.

For a sample of cells across the 5 x 8 grid (large cells included), one whole
generation of the paper preset (population 1024, 128 episodes each: the
evaluation of every chromosome through Stage 1's own `Evaluator`, then
`ga.tell` and `ga.ask`) is timed after the simulator has been compiled for the
cell's shape, once per shape policy (`stage1.plan_shapes`): `padded` (every
cell padded to 5 reds x 8 blues, one compilation) and `auto` (Stage 1's
default: at the paper's budget every cell at its own shape), the same cells
side by side in one run. The wall-clock of the whole paper Stage 1 is then
extrapolated per policy: for each of the 40 cells, 128 generations plus its
library re-evaluations, each generation predicted from a least-squares line
through the timed cells' generation times against the modelled work of their
shapes (`stage1.shape_units`), at the shape the cell runs at. Compilation is
reported apart (`compile_s`: the shapes compiled here; `compile_s_all`: one
compilation per planned shape, at the mean measured here).

    python bench/ga.py [--cells 1x1,1x8,2x4,3x6,4x2,5x1,5x8] [--shapes padded,auto] [--fraction 1.0] [--slots N] [--json]

--fraction times that share of each generation's population (then scales the
time up; the default 1.0 times whole generations). --slots overrides the pool
size asked of the evaluator (default: Stage 1's own, min(stage1.chunk, P x E));
on a CPU, sim.evaluate_items caps it at sim.CPU_POOL_SLOTS (reported as
pool_slots). The top-level `paper_stage1_hours` is the last policy's (auto
by default); `policies` holds each one's.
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
    ap.add_argument("--cells", default="1x1,1x8,2x4,3x6,4x2,5x1,5x8", help="cells timed (RxB, comma-separated)")
    ap.add_argument("--shapes", default="padded,auto", help="shape policies timed (padded, exact, auto)")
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
    from hdsl.runtime.sim import episode_keys
    from hdsl.runtime.stage1 import Evaluator, cell_episodes, cells, ga_params, plan_shapes, shape_units

    cfg = load_run_config("paper")
    blue, red = load_tables(cfg)
    tables = Tables(blue, red)
    P, E = cfg.ga.population, cfg.ga.episodes
    n_pop = max(8, int(round(P * args.fraction)))
    items = args.items or min(cfg.stage1.chunk, n_pop * E)
    slots = args.slots or min(cfg.stage1.chunk, n_pop * E)
    load0 = os.getloadavg()
    grid = cells(cfg)
    s1 = cfg.stage1
    # per cell after its GA: the library re-evaluated (set A), the random and final top-10% (set A), the best on set B
    reeval_eps = (s1.library + 2 * max(1, -(-P // 10))) * s1.reeval_episodes + s1.table_episodes
    episode_keys(jax.random.key(0), E).block_until_ready()  # the keys of E episodes: one small compile
    compile_by_shape: dict[tuple[int, int], float] = {}

    def evaluator(shape):
        ev = Evaluator(tables, cfg.sim, pop=n_pop, items=items, slots=slots, team=shape)
        if shape not in compile_by_shape:  # compile this shape on a one-episode call
            before = sum(compile_events.values())
            params = ga_params(cfg, 1, 1, blue, len(cfg.sim.warehouses))
            ev.wins(jax.random.key(99), ga.init(jax.random.key(98), ga.GAParams(**{**params.__dict__, "population": n_pop})
                                                ).population, 1)
            compile_by_shape[shape] = sum(compile_events.values()) - before
        return ev

    names = args.shapes.split(",")
    plans = {policy: plan_shapes(grid, cell_episodes(cfg), policy) for policy in names}
    timed_rows: dict[str, list] = {policy: [] for policy in names}
    for shape in sorted({plan[(int(r), int(b))] for plan in plans.values()
                         for r, b in (c.split("x") for c in args.cells.split(","))}):
        evaluator(shape)  # every compilation first, so none falls inside a timing
    for cell in args.cells.split(","):  # policies interleaved cell by cell: load drift hits them alike
        r, b = (int(x) for x in cell.split("x"))
        for policy in names:
            shape = plans[policy][(r, b)]
            ev = evaluator(shape)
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
            timed_rows[policy].append({
                "cell": f"{r}x{b}", "shape": f"{shape[0]}x{shape[1]}", "population_timed": n_pop,
                "episodes": n_pop * E, "generation_s": round(t_gen / (n_pop / P), 2),
                "evaluation_s_timed": round(t_eval, 2), "ga_s_timed": round(t_gen - t_eval, 4),
                "episodes_per_s": round(n_pop * E / t_eval, 1), "win_rate": round(float(np.mean(wins)) / E, 4),
                "wins_sum": int(np.sum(wins)), "compile_s_during": round(sum(compile_events.values()) - before, 2),
                "load_1min": round(os.getloadavg()[0], 2)})
            print(f"  {policy}: {timed_rows[policy][-1]}", file=sys.stderr, flush=True)

    policies = {}
    for policy in names:
        plan, rows = plans[policy], timed_rows[policy]
        # a generation's seconds as a + c * shape_units(shape), fitted by least squares to the timed cells
        # (one shape only: the mean), then predicted for every cell of the grid at its planned shape
        units = np.array([shape_units(*plan[tuple(int(x) for x in row["cell"].split("x"))]) for row in rows], float)
        gen = np.array([row["generation_s"] for row in rows])
        if np.ptp(units) == 0:
            a, c = float(gen.mean()), 0.0
        else:
            c, a = (float(x) for x in np.polyfit(units, gen, 1))
        seconds = 0.0
        for cell in grid:
            g_s = max(a + c * shape_units(*plan[cell]), 0.0)
            seconds += (cfg.ga.generations + reeval_eps / (P * E)) * g_s  # re-evaluations at the generation's episode rate
        shapes = sorted(set(plan.values()))
        timed = [compile_by_shape[s] for s in compile_by_shape]
        policies[policy] = {
            "shapes": len(shapes), "cells": rows, "generation_s_mean": round(float(np.mean([row["generation_s"] for row in rows])), 2),
            "fit": {"a_s": round(a, 3), "s_per_unit": round(c, 4)}, "paper_stage1_hours": round(seconds / 3600, 2),
            "compile_s_all": round(len(shapes) * float(np.mean(timed)), 1),
            "paper_stage1_hours_with_compile": round((seconds + len(shapes) * float(np.mean(timed))) / 3600, 2)}
    last = policies[args.shapes.split(",")[-1]]
    out = {
        "device": str(jax.devices()[0]), "devices": len(jax.devices()), "preset": "paper",
        "population": P, "episodes": E, "generations": cfg.ga.generations, "cells_in_grid": len(grid),
        "evaluator": {"pop": n_pop, "items": items, "slots": slots, "pool_slots": pool_slots(slots)},
        "policies": policies, "paper_stage1_hours": last["paper_stage1_hours"],
        "compile_s": round(sum(compile_events.values()), 2),
        "compile_s_by_shape": {f"{r}x{b}": round(v, 2) for (r, b), v in compile_by_shape.items()},
        "load_average": [round(x, 2) for x in load0], "load_average_end": [round(x, 2) for x in os.getloadavg()],
        "note": ("paper_stage1_hours = sum over the 40 cells of 128 generations + the re-evaluation episodes, a "
                 "generation's time predicted by the line a + c * shape_units(shape) fitted to the timed cells, "
                 "compilation apart (compile_s_all: one per planned shape); wins_sum agrees between "
                 "policies when padding changes no outcome"),
    }
    print(json.dumps(out, indent=None if args.json else 1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
