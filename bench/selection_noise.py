"""How well a finished run's selection chose: each method's shortlist measured again on fresh episodes.

    python bench/selection_noise.py --run runs/quick-extras --scenario 10x1.3 [--heuristics DIR] [--episodes 1024]

For Stage 3 and Stage 4 of one scenario (their candidates from the scenario's
rounds.npz), the selection of `runtime/selection.py` is run again exactly as
the run ran it (the same keys, so the same choice), and every shortlisted
chromosome is then played on `--episodes` fresh episodes (a key no stage
uses). Printed as JSON: per method, the shortlist (indices into the method's
candidates, training wins / episodes, fresh rate) and the chosen indices, best
first. Two near-equal teams whose order the validation race got wrong show here
as a chosen best whose fresh rate is below another survivor's. Nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True, help="a finished `hdslc run` folder")
    ap.add_argument("--scenario", required=True, help="RxRATIO, e.g. 10x1.3")
    ap.add_argument("--heuristics", help="the extra heuristics folder the run was made with (its --heuristics)")
    ap.add_argument("--episodes", type=int, default=1024, help="fresh episodes per shortlisted chromosome (default 1024)")
    args = ap.parse_args(argv)

    from hdsl.runtime.devices import use_cpu_cores

    use_cpu_cores()
    import jax
    import jax.numpy as jnp
    import numpy as np

    from hdsl.cli._run_common import load_tables
    from hdsl.runtime import ga, selection
    from hdsl.runtime.chromosome import take
    from hdsl.runtime.library import load_libraries
    from hdsl.runtime.pipeline import pipeline_evaluator, scenario_blues, scenario_keys
    from hdsl.runtime.rounds import load_rounds
    from hdsl.runtime.runconfig import RunConfig
    from hdsl.runtime.sim import Tables
    from hdsl.runtime.stage4 import Stage4State, populations

    run = Path(args.run)
    try:
        cfg = RunConfig.model_validate(json.loads((run / "config.json").read_text()))
        r, _, x = args.scenario.partition("x")
        reds, ratio = int(r), float(x)
    except (OSError, ValueError) as exc:
        print(f"selection_noise: {exc}", file=sys.stderr)
        return 2
    blues = scenario_blues(reds, ratio)
    blue, red = load_tables(cfg, [args.heuristics] if args.heuristics else None)
    pc = cfg.pipeline
    libs = {c: lib.fresh() for c, lib in load_libraries(run / "stage1", blue.hash).items()}
    domains = ga.GAParams(mutation=cfg.ga.mutation, n_heuristics=len(blue.names), n_warehouses=len(cfg.sim.warehouses))
    state = load_rounds(run / "pipeline" / f"R{reds}_B{blues}" / "rounds.npz", cfg.scenario_digest(),
                        Stage4State(libs, reds=reds, sampling=pc.sampling, ga=domains))
    ev = pipeline_evaluator(cfg, Tables(blue, red))  # the run's own batch sizes
    keys = scenario_keys(cfg.seed, reds, blues)
    fresh_key = jax.random.fold_in(keys["heldout"], 999_999)  # no stage plays these
    out = {"run": str(run), "reds": reds, "blues": blues, "episodes": args.episodes, "methods": {}}
    for name, (cands, wins, eps) in populations(state).items():
        top = selection.n_top(pc.population)
        short = np.argsort(-selection.shrunk_rates(wins, eps), kind="stable")[: selection.shortlist_size(top)]
        chosen, _ = selection.select(ev, keys["validation"], cands, wins, eps, top, pc.validation_episodes)
        fresh = ev.wins(fresh_key, take(cands, jnp.asarray(short)), args.episodes) / args.episodes
        out["methods"][name] = {
            "chosen": [int(i) for i in chosen],
            "shortlist": [{"index": int(i), "training": [int(wins[i]), int(eps[i])], "fresh": round(float(f), 4)}
                          for i, f in zip(short, fresh)]}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
