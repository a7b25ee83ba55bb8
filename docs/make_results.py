"""Write docs/results.md (and docs/results/*.png) from finished runs, so the committed numbers are a real run's.

    python docs/make_results.py RUN [--ablation ABLATION.json] [--scale SCALE_RUN] [--command "..."] [--out docs]

RUN is a finished `hdslc run` directory (e.g. the grid preset's); ABLATION.json
is the output of `python bench/stage4_ablation.py --run RUN --json`; SCALE_RUN a
run at R beyond the paper's grid. Nothing is simulated here.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent

LABELS = {"random": "random", "ga": "GA baseline", "ga_matched": "GA, matched budget", "stage3": "Stage 3", "stage4": "Stage 4"}


def _load(run: Path) -> tuple[dict, dict, list[dict]]:
    cfg = json.loads((run / "config.json").read_text())
    summary = json.loads((run / "summary.json").read_text())
    results = []
    for r in cfg["pipeline"]["reds"]:
        for x in cfg["pipeline"]["ratios"]:
            b = int(round(r * x))
            f = run / "pipeline" / f"R{r}_B{b}" / "result.json"
            if f.exists():
                res = json.loads(f.read_text())
                res["ratio"] = x
                results.append(res)
    return cfg, summary, results


def _ci(m: dict, stat: str) -> str:
    v = m[stat]
    lo, hi = m["best_ci95"] if stat == "best" else m["top10_ci95"]
    return f"{v:.3f} [{lo:.2f}, {hi:.2f}]"


def _diff(c: dict) -> str:
    return f"{c['diff']:+.3f} [{c['ci95'][0]:+.3f}, {c['ci95'][1]:+.3f}] {c['verdict']}"


def grid_section(results: list[dict]) -> list[str]:
    out = ["| R | B | B/R | GA baseline top-10% | GA baseline best | Stage 3 top-10% | Stage 3 best | Stage 4 top-10% | Stage 4 best |",
           "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for res in results:
        m = res["methods"]
        out.append(f"| {res['reds']} | {res['blues']} | {res['ratio']:g} | " + " | ".join(
            _ci(m[k], s) for k in ("ga", "stage3", "stage4") for s in ("top10_mean", "best")) + " |")
    return out


def comparison_section(results: list[dict]) -> tuple[list[str], dict]:
    out = ["| R | B/R | S4 − S3, top-10% | S4 − S3, best | S3 − GA, top-10% | S3 − GA, best | GA − random, top-10% | ordering |",
           "|---:|---:|---:|---:|---:|---:|---:|:---:|"]
    holds = strict_top = strict_best = eligible = 0
    for res in results:
        c = res["comparisons"]
        out.append(f"| {res['reds']} | {res['ratio']:g} | {_diff(c['stage4-stage3']['top10'])} | {_diff(c['stage4-stage3']['best'])} | "
                   f"{_diff(c['stage3-ga']['top10'])} | {_diff(c['stage3-ga']['best'])} | {_diff(c['ga-random']['top10'])} | "
                   f"{'holds' if res['ordering_holds'] else 'no'} |")
        holds += bool(res["ordering_holds"])
        if 0.1 < res["methods"]["stage3"]["top10_mean"] < 0.9:
            eligible += 1
            strict_top += c["stage4-stage3"]["top10"]["verdict"] == ">"
            strict_best += c["stage4-stage3"]["best"]["verdict"] == ">"
    return out, {"holds": holds, "n": len(results), "eligible": eligible, "strict_top10": strict_top, "strict_best": strict_best}


def paper_section(summary: dict) -> list[str]:
    out = ["| number | paper's scenario | paper | hdsl [95% CI] | hdsl's scenario |", "|---|---|---:|---:|---|"]
    for p in summary["paper"]:
        ours = f"{p['hdsl']['value']:.3f} [{p['hdsl']['ci95'][0]:.2f}, {p['hdsl']['ci95'][1]:.2f}]" if p["hdsl"] else "not run"
        out.append(f"| {p['what']} | {p['scenario']} | {p['paper']} | {ours} | {p['hdsl_scenario']} |")
    return out


def ablation_section(abl: dict) -> list[str]:
    out = ["| scenario | variant | Stage 3 top-10% / best | Stage 4 top-10% / best | S4 − S3, top-10% [95% CI] | S4 − S3, best [95% CI] | s |",
           "|---|---|---:|---:|---:|---:|---:|"]
    for scen, row in abl["scenarios"].items():
        for name, v in row.items():
            out.append(f"| {scen} | {name} | {v['stage3_top10']:.3f} / {v['stage3_best']:.3f} | {v['stage4_top10']:.3f} / "
                       f"{v['stage4_best']:.3f} | {v['diff_top10']:+.3f} [{v['diff_top10_ci95'][0]:+.3f}, {v['diff_top10_ci95'][1]:+.3f}] | "
                       f"{v['diff_best']:+.3f} [{v['diff_best_ci95'][0]:+.3f}, {v['diff_best_ci95'][1]:+.3f}] | {v['seconds']:.0f} |")
    return out


def scale_section(run: Path) -> list[str]:
    """Every finished scenario of a run beyond the grid: the full pipeline ones (RUN/pipeline/*) and those run
    without baselines by bench/stage4_ablation.py (RUN/ablation/VARIANT/*, the variant named in the table)."""
    cfg = json.loads((run / "config.json").read_text())
    out = ["| R | B | B/R | how | random best | GA baseline best | Stage 3 top-10% / best | Stage 4 top-10% / best | S4 − S3, top-10% | seconds |",
           "|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|"]
    files = sorted(run.glob("pipeline/*/result.json")) + sorted(run.glob("ablation/*/*/result.json"))
    for f in files:
        res = json.loads(f.read_text())
        m = res["methods"]
        how = "hdslc run" if f.parent.parent.name == "pipeline" else f"ablation, {f.parent.parent.name}"
        base = {k: f"{m[k]['best']:.3f}" if k in m else "not run" for k in ("random", "ga")}
        out.append(f"| {res['reds']} | {res['blues']} | {res['blues'] / res['reds']:g} | {how} | {base['random']} | {base['ga']} | "
                   f"{m['stage3']['top10_mean']:.3f} / {m['stage3']['best']:.3f} | {m['stage4']['top10_mean']:.3f} / {m['stage4']['best']:.3f} | "
                   f"{_diff(res['comparisons']['stage4-stage3']['top10'])} | {res['seconds']:.0f} |")
    pc = cfg["pipeline"]
    out += ["", f"Settings: the grid preset's, with `pipeline.rounds = {pc['rounds']}`, `pipeline.heldout_episodes = "
                f"{pc['heldout_episodes']}` and `pipeline.validation_episodes = {pc['validation_episodes']}`; Stage 1 reused "
                "from the grid run."]
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--ablation", type=Path)
    ap.add_argument("--scale", type=Path)
    ap.add_argument("--command", default="hdslc run --preset grid --out runs/grid")
    ap.add_argument("--notes", type=Path, help="a Markdown file of notes (how it was run, commit, load) placed under the title")
    ap.add_argument("--out", type=Path, default=ROOT)
    args = ap.parse_args(argv)
    try:
        cfg, summary, results = _load(args.run)
        abl = json.loads(args.ablation.read_text()) if args.ablation else None
    except (OSError, ValueError, KeyError) as exc:
        print(f"make_results: {exc}", file=sys.stderr)
        return 2
    figs = args.out / "results"
    figs.mkdir(parents=True, exist_ok=True)
    for src in ("report/fig5_heatmaps.png", "report/fig6_cooccurrence.png", "report/learning_curve.png", "stage1/heatmaps.png"):
        if (args.run / src).exists():
            shutil.copyfile(args.run / src, figs / Path(src).name.replace("heatmaps.png", "stage1_heatmaps.png")
                            if src.startswith("stage1") else figs / Path(src).name)
    comp, counts = comparison_section(results)
    pc = cfg["pipeline"]
    lines = ["# Results: the paper's grid, reproduced", ""]
    if args.notes:
        lines += [args.notes.read_text().strip(), ""]
    lines += [
        f"Made by `{args.command}` ({summary['wall_seconds'] / 60:.1f} min wall-clock, Stage 1 "
        f"{summary['stage1_seconds'] / 60:.1f} min of it), then `python docs/make_results.py` over its run directory. "
        f"Every win rate is measured on {pc['heldout_episodes']} held-out episodes per scenario, the same for every method, "
        f"after each method shortlisted on its training episodes and chose its best and top 10% in a three-pass race of "
        f"{pc['validation_episodes']} validation episodes a pass (docs/pipeline.md); brackets are 95% Wilson intervals, "
        "and differences carry 95% paired bootstrap intervals.",
        "",
        "## The paper's numbers beside ours", "",
        *paper_section(summary), "",
        "Absolute values can differ: the paper publishes no simulator constants (speeds, radii, turn rates, time step, "
        "spawn geometry), so ours are calibrated (docs/simulator.md) so that the small cells are neither trivial nor hopeless "
        "and a random population wins sometimes; the budgets here are also far below the paper's (next section). "
        "What should carry over is the shape: Stage 3 far above the GA baseline, Stage 4 above Stage 3, and the gap "
        "growing with R.", "",
        "## Budgets", "",
        "| what | simulated episodes |", "|---|---:|",
        *[f"| {k} | {v:,} |" for k, v in summary["budgets"].items()], "",
        "## Figure 5: the grid", "",
        *grid_section(results), "",
        "![Figure 5](results/fig5_heatmaps.png)", "",
        "## Paired comparisons", "",
        f"The ordering Stage 4 ≥ Stage 3 > GA baseline ≥ random (≥: the interval on the difference does not lie below 0; "
        f">: it lies above 0), on both the best and the top-10% mean, holds in **{counts['holds']} of {counts['n']}** scenarios. "
        f"Of the {counts['eligible']} scenarios where Stage 3's top-10% lies between 0.1 and 0.9, Stage 4 is strictly better "
        f"than Stage 3 (interval above 0) in **{counts['strict_top10']}** on the top-10% mean and in "
        f"**{counts['strict_best']}** on the best.", "",
        *comp, "",
        "## Figure 6 and the learning curve", "",
        "![Figure 6](results/fig6_cooccurrence.png)", "",
        "![Learning curve](results/learning_curve.png)", "",
        "Stage 1 (Figure 3):", "",
        "![Stage 1](results/stage1_heatmaps.png)", "",
    ]
    if abl:
        lines += ["## Stage 4 ablation", "",
                  "`python bench/stage4_ablation.py --run RUN --json` on the same Stage 1. Every variant plays the same "
                  "round and held-out episodes, so Stage 3 (round 0) is the same in all of them; `paper` is the paper's rule "
                  "(proposal=sample), `model` the default (proposal=model: swaps and Thompson samples from the member model), "
                  "`swap` swaps and fresh samples, `no_refinement` a control whose weights never leave Stage 1's, `legacy` "
                  "the rule before the paper's refinement was implemented.", "",
                  *ablation_section(abl), ""]
    if args.scale:
        lines += ["## Beyond the paper: R = 50 and R = 100", "", *scale_section(args.scale), ""]
    (args.out / "results.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {args.out / 'results.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
