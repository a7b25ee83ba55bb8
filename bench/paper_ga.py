"""The paper's flat GA at the paper's budget, on a finished run's scenarios, beside that run's Stages 3-4.

    python bench/paper_ga.py --run runs/grid --scenarios 10x1.5,20x1.5 --estimate [--json]
    python bench/paper_ga.py --run runs/grid --scenarios 10x1.5,20x1.5 [--json]

The paper's baseline is its Stage 1 GA run directly on the large scenario with the
paper's settings: population 1024, 128 generations, 128 episodes per evaluation
(16.8 M episodes a scenario). The grid preset's GA baseline spends 48 x 10 x 24.
This runs the paper's budget (`--population/--generations/--episodes` override it)
on R reds and B = round(R x ratio) blues of the run, with the run's simulator,
library and seed:

- the GA is `stage1.evolve` (the grid baseline's own loop) from the scenario's "ga"
  key, checkpointed after every generation in RUN/paper_ga/R{R}_B{B}/ga.npz: kill
  it and run the same command again, and it resumes where it stopped, to the same
  result as an uninterrupted run;
- its final population is then chosen and measured like every method of the run
  (`selection.measure`): shortlisted on its training wins, raced on the scenario's
  validation episodes, reported on the scenario's held-out episodes. The run's
  Stage 3 and Stage 4 candidates (its rounds.npz) are chosen and measured again in
  the same call, which gives exactly the run's numbers (the keys depend only on the
  seed and the scenario), and each is compared with the paper-budget GA on those
  same held-out episodes (paired bootstrap, 95%).

`--stop-after G` runs (or resumes) the GA to generation G of its budget and measures the
population there the same way, into RUN/paper_ga/R{R}_B{B}/partial_g{G}.json: the first G
generations of the full run exactly (a generation's keys do not depend on the budget), so
a later run without it resumes from the same checkpoint to the full budget. A partial
result's held-out win rate is what the flat GA reached with G of its generations.

`--estimate` times two whole generations (after the simulator is compiled) and
extrapolates the full run, without touching RUN/paper_ga. Results go to
RUN/paper_ga/R{R}_B{B}/result.json and are reused when present. Its `ga_seconds` is the
wall-clock of the invocation that finished the GA, over `ga_generations_timed` of its
generations (all of them unless it resumed), paused time included.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def _scenarios(text: str) -> list[tuple[int, float]]:
    out = []
    for part in text.split(","):
        r, _, ratio = part.strip().partition("x")
        if not (r.isdigit() and ratio):
            raise ValueError(f"--scenarios: expected RxRATIO like 10x1.5, got {part!r}")
        out.append((int(r), float(ratio)))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True, help="a finished `hdslc run` folder whose scenarios include these")
    ap.add_argument("--scenarios", default="10x1.5,20x1.5", help="RxRATIO,... (default: 10x1.5,20x1.5)")
    ap.add_argument("--population", type=int, default=1024)
    ap.add_argument("--generations", type=int, default=128)
    ap.add_argument("--episodes", type=int, default=128)
    ap.add_argument("--stop-after", type=int, metavar="G", help="stop the GA after generation G and measure it there (partial_gG.json)")
    ap.add_argument("--estimate", action="store_true", help="time two generations per scenario and extrapolate; run nothing else")
    ap.add_argument("--json", action="store_true", help="print only the JSON")
    args = ap.parse_args(argv)

    from hdsl.runtime.devices import use_cpu_cores

    use_cpu_cores()
    from hdsl.cli._run_common import load_tables
    from hdsl.runtime.runconfig import RunConfig

    run = Path(args.run)
    try:
        cfg = RunConfig.model_validate(json.loads((run / "config.json").read_text()))
        scenarios = _scenarios(args.scenarios)
        if min(args.population, args.generations, args.episodes) < 1:
            raise ValueError("--population, --generations and --episodes must be at least 1")
        if args.stop_after is not None and not 1 <= args.stop_after <= args.generations:
            raise ValueError(f"--stop-after: expected a generation from 1 to {args.generations}, got {args.stop_after}")
    except (OSError, ValueError) as exc:
        print(f"paper_ga: {exc}", file=sys.stderr)
        return 2
    gcfg = cfg.ga.model_copy(update={"population": args.population, "generations": args.generations, "episodes": args.episodes})
    blue, red = load_tables(cfg)
    out = {"run": str(run), "ga": gcfg.model_dump(), "scenarios": {}}
    from hdsl.runtime.storage import StorageError

    for reds, ratio in scenarios:
        try:
            if args.estimate:
                row = _estimate(cfg, gcfg, blue, red, run, reds, ratio, args.json)
            else:
                row = _run(cfg, gcfg, blue, red, run, reds, ratio, args.json, args.stop_after)
        except StorageError as exc:  # a checkpoint of another run, a corrupt file: what a finished scenario wrote stays
            print(f"paper_ga: {exc}", file=sys.stderr)
            return 2
        out["scenarios"][f"R{reds}_B{row['blues']}"] = row
    print(json.dumps(out, indent=1))
    return 0


def _setup(cfg, gcfg, blue, red, reds, ratio):
    from hdsl.runtime import ga
    from hdsl.runtime.pipeline import scenario_blues, scenario_keys
    from hdsl.runtime.sim import Tables
    from hdsl.runtime.stage1 import Evaluator

    blues = scenario_blues(reds, ratio)
    items = min(cfg.stage1.chunk, gcfg.population * gcfg.episodes)
    ev = Evaluator(Tables(blue, red), cfg.sim, pop=gcfg.population, items=items, slots=items)
    params = ga.GAParams(population=gcfg.population, elitism=gcfg.elitism, tournament=gcfg.tournament, crossover=gcfg.crossover,
                         mutation=gcfg.mutation, n_blues=blues, n_reds=reds, n_heuristics=len(blue.names), n_int=blue.n_int,
                         n_float=blue.n_float, n_warehouses=len(cfg.sim.warehouses))
    return blues, ev, params, scenario_keys(cfg.seed, reds, blues)


def _estimate(cfg, gcfg, blue, red, run, reds, ratio, quiet) -> dict:
    import tempfile

    from hdsl.runtime.stage1 import evolve

    blues, ev, params, keys = _setup(cfg, gcfg, blue, red, reds, ratio)
    marks = []
    meta = {"reds": reds, "blues": blues}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        evolve(gcfg.model_copy(update={"generations": 3}), params, keys["ga"], ev, Path(tmp) / "ga.npz", meta, 1,
               on_generation=lambda g, *_: marks.append(time.perf_counter()))
    first = marks[0] - t0  # compilation + generation 0 (+ the one-episode re-evaluation of its top)
    per_gen = (marks[2] - marks[0]) / 2
    row = {"reds": reds, "blues": blues, "first_generation_s": round(first, 1), "generation_s": round(per_gen, 2),
           "episodes_per_s": round(gcfg.population * gcfg.episodes / per_gen), "estimated_hours":
           round((first + per_gen * (gcfg.generations - 1)) / 3600, 2)}
    if not quiet:
        print(f"R{reds}_B{blues}: {per_gen:.1f} s a generation ({row['episodes_per_s']} episodes/s) -> "
              f"{row['estimated_hours']:.2f} h for {gcfg.generations} generations", file=sys.stderr, flush=True)
    return row


def _run(cfg, gcfg, blue, red, run, reds, ratio, quiet, stop_after=None) -> dict:
    import numpy as np

    from hdsl.runtime import ga, selection
    from hdsl.runtime.library import load_libraries
    from hdsl.runtime.pipeline import pipeline_evaluator
    from hdsl.runtime.rounds import load_rounds
    from hdsl.runtime.sim import Tables
    from hdsl.runtime.stage1 import evolve
    from hdsl.runtime.stage4 import Stage4State, populations
    from hdsl.runtime.storage import StorageError, read_json, write_json

    blues, ev, params, keys = _setup(cfg, gcfg, blue, red, reds, ratio)
    scen = run / "pipeline" / f"R{reds}_B{blues}"
    folder = run / "paper_ga" / f"R{reds}_B{blues}"
    partial = stop_after is not None and stop_after < gcfg.generations
    done = folder / (f"partial_g{stop_after}.json" if partial else "result.json")
    if done.exists():
        return read_json(done)
    if not (scen / "result.json").exists():
        raise SystemExit(f"paper_ga: {scen}: not a finished scenario of the run")
    pc = cfg.pipeline
    digest = cfg.scenario_digest()
    libs = {c: lib.fresh() for c, lib in load_libraries(run / "stage1", blue.hash).items()}
    domains = ga.GAParams(mutation=cfg.ga.mutation, n_heuristics=len(blue.names), n_warehouses=len(cfg.sim.warehouses))
    state = load_rounds(scen / "rounds.npz", digest, Stage4State(libs, reds=reds, sampling=pc.sampling, ga=domains))
    folder.mkdir(parents=True, exist_ok=True)
    meta = {"reds": reds, "blues": blues, "table": blue.hash, "config": digest, "ga": gcfg.model_dump()}
    t0 = time.perf_counter()
    timed = []  # the generations this invocation ran (after a resume, the last ones only)

    def on_gen(g, best, mean):
        timed.append(g)
        if not quiet:
            print(f"R{reds}_B{blues} generation {g + 1}/{gcfg.generations} best {best:.3f} mean {mean:.3f} "
                  f"({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)

    upto = gcfg.model_copy(update={"generations": stop_after}) if partial else gcfg  # the checkpoint's meta keeps the budget
    ckpt = folder / "ga.npz"
    gstate, curve, _ = evolve(upto, params, keys["ga"], ev, ckpt, meta, cfg.stage1.reeval_episodes, on_gen)
    if len(curve) > upto.generations:  # a checkpoint already past G resumes to itself, running nothing
        raise StorageError(f"{ckpt} is at generation {len(curve)}, past --stop-after {stop_after}: "
                           "its population there is gone (stop at a generation it has not reached yet)")
    ga_seconds = time.perf_counter() - t0
    fit = np.asarray(gstate.fitness, float)
    trained = {"ga_paper": (gstate.population, np.rint(fit * gcfg.episodes), np.full(len(fit), gcfg.episodes)),
               **populations(state)}
    sizes = {"ga_paper": gcfg.population, "stage3": pc.population, "stage4": pc.population}
    measure_ev = pipeline_evaluator(cfg, Tables(blue, red))  # the run's batch sizes: a 1024-wide batch would pad small shortlists
    results, outcomes, _ = selection.measure(measure_ev, keys, trained, sizes, pc.validation_episodes, pc.heldout_episodes)
    ref = read_json(scen / "result.json")["methods"]
    comparisons = {}
    for i, name in enumerate(("stage3", "stage4")):
        same = all(results[name][k] == ref[name][k] for k in ("best", "top10_mean"))
        if not same:  # the keys and the candidates are the run's: anything else is a bug
            raise SystemExit(f"paper_ga: {name} at R{reds}_B{blues} measured {results[name]['best']} here, {ref[name]['best']} in the run")
        comparisons[f"{name}-ga_paper"] = {
            "best": selection.paired_interval(outcomes[name][0], outcomes["ga_paper"][0], pc.bootstrap, cfg.seed * 1000 + 2 * i),
            "top10": selection.paired_interval(outcomes[name].mean(axis=0), outcomes["ga_paper"].mean(axis=0), pc.bootstrap,
                                               cfg.seed * 1000 + 2 * i + 1)}
    row = {"reds": reds, "blues": blues, "budget_episodes": gcfg.population * gcfg.generations * gcfg.episodes,
           "generations_done": len(curve), "episodes_spent": gcfg.population * len(curve) * gcfg.episodes,
           "ga_seconds": round(ga_seconds, 1), "ga_generations_timed": len(timed), "curve": curve, "methods": results, "comparisons": comparisons}
    write_json(done, row)
    if not quiet:
        g, s3, s4 = (results[m] for m in ("ga_paper", "stage3", "stage4"))
        print(f"R{reds}_B{blues}: paper GA{f' after {len(curve)} generations' if partial else ''} {g['top10_mean']:.3f}/{g['best']:.3f}, Stage 3 {s3['top10_mean']:.3f}/{s3['best']:.3f}, "
              f"Stage 4 {s4['top10_mean']:.3f}/{s4['best']:.3f} (top-10% / best, held-out)", file=sys.stderr, flush=True)
    return row


if __name__ == "__main__":
    sys.exit(main())
