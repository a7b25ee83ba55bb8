"""Stage 4 ablation: the paper's refinement against its variants, on one finished run's Stage 1.

    python bench/stage4_ablation.py --run runs/grid --scenarios 10x1.3,20x1.3 [--variants paper,share,...] [--json]

For each scenario, every variant starts from the same Stage 1 libraries and the
same held-out P(r, b), plays the same round episodes and is measured on the
same held-out episodes (the keys depend only on the seed and the scenario), so
Stage 3 (round 0) is identical in all of them and the variants differ only in
what Stage 4 does. Printed per variant and scenario: Stage 4's held-out best and
top-10% mean, and Stage 4 - Stage 3 with its 95% paired bootstrap interval.
Results are written under RUN/ablation/VARIANT/ and reused when present (resumable).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

# the refinement's settings, each with the paper's proposal (fresh samples)
REFINEMENTS = {
    # the paper: n and w_obs over every round, the Stage 1 prior once, full-rate credit, fresh samples, DP on held-out P
    "paper": {"proposal": "sample"},
    # before this change: this round's evidence shrunk toward the last estimate, per-group credit, DP on refined cells
    "legacy": {"refinement": "per_round", "attribution": "share", "dp_input": "refined", "proposal": "sample"},
    "share": {"attribution": "share", "proposal": "sample"},
    "refined_dp": {"dp_input": "refined", "attribution": "share", "proposal": "sample"},
    "evaluations": {"count": "evaluations", "prior_k": 4.0, "proposal": "sample"},
    # a control: the same rounds and elites, but the weights never move from Stage 1's
    "no_refinement": {"prior_k": 1e12, "proposal": "sample"},
}


def variants() -> dict[str, dict]:
    """The refinement variants, then every registered Stage 4 proposal with the paper's refinement
    (runtime/stage4.py: PROPOSALS; "sample" is the paper itself, so it is not run twice)."""
    from hdsl.runtime.stage4 import PROPOSALS

    return {**REFINEMENTS, **{name: {"proposal": name} for name in PROPOSALS if name != "sample"}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True, help="a run directory with a finished Stage 1 (hdslc run or hdslc evolve)")
    ap.add_argument("--scenarios", default="10x1.3,10x1.5", help="RxRATIO,... (default: 10x1.3,10x1.5)")
    ap.add_argument("--variants", default=None, help="comma-separated (default: all): the refinement variants "
                    f"{', '.join(REFINEMENTS)} and the registered Stage 4 proposals")
    ap.add_argument("--json", action="store_true", help="print only the JSON")
    args = ap.parse_args(argv)

    from hdsl.runtime.devices import use_cpu_cores

    use_cpu_cores()
    from hdsl.cli._run_common import load_tables
    from hdsl.runtime.library import load_libraries, load_ptable
    from hdsl.runtime.pipeline import run_scenario, scenario_blues
    from hdsl.runtime.runconfig import RunConfig
    from hdsl.runtime.sim import Tables
    from hdsl.runtime.stage1 import Evaluator

    run = Path(args.run)
    try:
        base = RunConfig.model_validate(json.loads((run / "config.json").read_text()))
        scenarios = [(int(a), float(b)) for a, b in (s.split("x") for s in args.scenarios.split(","))]
        known = variants()
        chosen = args.variants.split(",") if args.variants else list(known)
        unknown = [v for v in chosen if v not in known]
        if unknown:
            raise ValueError(f"unknown variant(s) {', '.join(unknown)}; choose from {', '.join(known)}")
    except (OSError, ValueError) as exc:
        print(f"stage4_ablation: {exc}", file=sys.stderr)
        return 2
    blue, red = load_tables(base)
    libs = load_libraries(run / "stage1", blue.hash)
    p_heldout = load_ptable(run / "stage1")
    out = {"run": str(run), "scenarios": {}}
    for reds, ratio in scenarios:
        blues = scenario_blues(reds, ratio)
        row = out["scenarios"][f"R{reds}_B{blues}"] = {}
        for name in chosen:
            pc = base.pipeline.model_copy(update=dict(known[name], reds=(reds,), ratios=(ratio,)))
            cfg = base.model_copy(update={"pipeline": pc})
            pop = max(pc.population, pc.baseline_population)
            items = min(cfg.stage1.chunk, pop * pc.episodes)
            ev = Evaluator(Tables(blue, red), cfg.sim, pop=pop, items=items, slots=items)
            t0 = time.perf_counter()
            res = run_scenario(cfg, blue, ev, libs, p_heldout, reds, blues, run / "ablation" / name / f"R{reds}_B{blues}",
                               baselines=False)
            m3, m4, c = res["methods"]["stage3"], res["methods"]["stage4"], res["comparisons"]["stage4-stage3"]
            row[name] = {"stage3_top10": m3["top10_mean"], "stage3_best": m3["best"],
                         "stage4_top10": m4["top10_mean"], "stage4_best": m4["best"],
                         "diff_top10": c["top10"]["diff"], "diff_top10_ci95": c["top10"]["ci95"],
                         "diff_best": c["best"]["diff"], "diff_best_ci95": c["best"]["ci95"],
                         "heldout_episodes": m4["episodes"], "seconds": round(time.perf_counter() - t0, 1)}
            if not args.json:
                print(f"R{reds}_B{blues} {name:14s} S3 {m3['top10_mean']:.3f}/{m3['best']:.3f}  S4 {m4['top10_mean']:.3f}/"
                      f"{m4['best']:.3f}  d_top10 {c['top10']['diff']:+.3f} [{c['top10']['ci95'][0]:+.3f}, "
                      f"{c['top10']['ci95'][1]:+.3f}]  d_best {c['best']['diff']:+.3f} [{c['best']['ci95'][0]:+.3f}, "
                      f"{c['best']['ci95'][1]:+.3f}]", file=sys.stderr, flush=True)
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
