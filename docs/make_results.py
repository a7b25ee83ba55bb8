"""Write docs/results.md (and docs/results/*.png) from finished runs, so the committed numbers are a real run's; --name writes another page (NAME.md, NAME/*.png).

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

from hdsl.runtime.pipeline import scenario_blues
from hdsl.runtime.report import PAPER_NUMBERS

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


# The paper's flat GA (its GA baseline, at its own budget), by (R, B): bench/paper_ga.py's scenarios
PAPER_FLAT_GA = {(r, scenario_blues(r, x)): (f"R={r}, B/R={x:g}", f"{value:g}")
                 for what, key, stat, r, x, value, _ in PAPER_NUMBERS if (key, stat) == ("ga", "best")}


def paper_section(summary: dict, paper_ga: dict | None = None) -> list[str]:
    """The paper's numbers beside the run's; with bench/paper_ga.py's finished scenarios, its GA baseline's
    numbers beside the flat GA at the paper's budget too (the grid's GA baseline spends far less)."""
    out = ["| number | paper's scenario | paper | hdsl [95% CI] | hdsl's scenario |", "|---|---|---:|---:|---|"]
    for p in summary["paper"]:
        ours = f"{p['hdsl']['value']:.3f} [{p['hdsl']['ci95'][0]:.2f}, {p['hdsl']['ci95'][1]:.2f}]" if p["hdsl"] else "not run"
        out.append(f"| {p['what']} | {p['scenario']} | {p['paper']} | {ours} | {p['hdsl_scenario']} |")
    for (reds, blues), (scenario, paper) in PAPER_FLAT_GA.items():
        row = (paper_ga or {}).get(f"R{reds}_B{blues}")
        if row:
            m = row["methods"]["ga_paper"]
            out.append(f"| GA baseline at the paper's budget, best | {scenario} | {paper} | {m['best']:.3f} "
                       f"[{m['best_ci95'][0]:.2f}, {m['best_ci95'][1]:.2f}] | {scenario} |")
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
    out = ["| R | B | B/R | how | random top-10% / best | GA baseline top-10% / best | Stage 3 top-10% / best | Stage 4 top-10% / best | s, last invocation |",
           "|---:|---:|---:|---|---:|---:|---:|---:|---:|"]
    diffs = ["| R | B/R | statistic | S3 − GA | S4 − GA | S3 − random | S4 − random | S4 − S3 |", "|---:|---:|---|---:|---:|---:|---:|---:|"]
    found = [(f, json.loads(f.read_text())) for f in [*run.glob("pipeline/*/result.json"), *run.glob("ablation/*/*/result.json")]]
    if not found:  # an empty table would read as a finished section
        raise ValueError(f"{run}: no finished scenario (pipeline/*/result.json) to report")
    found.sort(key=lambda fr: (fr[0].parent.parent.name != "pipeline", fr[0].parent.parent.name, fr[1]["reds"], fr[1]["blues"]))
    for f, res in found:
        m, c = res["methods"], res["comparisons"]
        how = "hdslc run" if f.parent.parent.name == "pipeline" else f"ablation, {f.parent.parent.name}"
        pair = {k: f"{m[k]['top10_mean']:.3f} / {m[k]['best']:.3f}" if k in m else "not run" for k in ("random", "ga", "stage3", "stage4")}
        ratio = res["blues"] / res["reds"]
        out.append(f"| {res['reds']} | {res['blues']} | {ratio:g} | {how} | {pair['random']} | {pair['ga']} | {pair['stage3']} | "
                   f"{pair['stage4']} | {res['seconds']:.0f} |")
        for stat, label in (("best", "best"), ("top10", "top-10%")):
            cells = [_diff(c[k][stat]) if k in c else "not measured" for k in
                     ("stage3-ga", "stage4-ga", "stage3-random", "stage4-random", "stage4-stage3")]
            diffs.append(f"| {res['reds']} | {ratio:g} | {label} | " + " | ".join(cells) + " |")
    pc = cfg["pipeline"]
    return out + ["", "Paired differences on the same held-out episodes (95% paired bootstrap; > / < : the interval lies above / "
                  "below 0, ≈ : it contains 0):", "", *diffs, "",
                  "The last column is the scenario's own time in the invocation that finished it (a resumed or re-measured "
                  "scenario counts only that invocation's work).", "",
                  f"Settings: the grid preset's (`pipeline.rounds = {pc['rounds']}`, `pipeline.heldout_episodes = "
                  f"{pc['heldout_episodes']}`, `pipeline.validation_episodes = {pc['validation_episodes']}`), Stage 1 reused "
                  "from the grid run (the same seed and Stage 1 settings give the same Stage 1)."]


def _ga_hours(row: dict) -> str:
    """The wall-clock of the invocation that finished the GA; a resumed one ran only its last generations
    (results before `ga_generations_timed` was recorded do not say how many)."""
    hours = f"{row['ga_seconds'] / 3600:.2f}"
    n = row.get("ga_generations_timed")
    total = row["curve"][-1]["generation"] + 1 if row.get("curve") else None
    return hours if n is None or n == total else f"{hours} ({n} of {total} generations)"


def paper_ga_section(rows: dict, estimate: dict | None) -> list[str]:
    """bench/paper_ga.py's output: the paper-budget flat GA beside the run's Stages 3-4 (and its time estimate)."""
    out = []
    if estimate:
        out += ["| scenario | seconds a generation | episodes / s | estimated hours (all generations) |", "|---|---:|---:|---:|"]
        out += [f"| {k} | {v['generation_s']:.1f} | {v['episodes_per_s']:,} | {v['estimated_hours']:.2f} |"
                for k, v in estimate["scenarios"].items()]
        out.append("")
    if rows:
        out += ["| scenario | paper GA top-10% / best | Stage 3 top-10% / best | Stage 4 top-10% / best | S3 − paper GA, best | "
                "S4 − paper GA, best | GA hours, last invocation |", "|---|---:|---:|---:|---:|---:|---:|"]
        for k, v in rows.items():
            m, c = v["methods"], v["comparisons"]
            pair = {n: f"{m[n]['top10_mean']:.3f} / {m[n]['best']:.3f}" for n in ("ga_paper", "stage3", "stage4")}
            out.append(f"| {k} | {pair['ga_paper']} | {pair['stage3']} | {pair['stage4']} | {_diff(c['stage3-ga_paper']['best'])} | "
                       f"{_diff(c['stage4-ga_paper']['best'])} | {_ga_hours(v)} |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", type=Path)
    ap.add_argument("--ablation", type=Path)
    ap.add_argument("--scale", type=Path)
    ap.add_argument("--paper-ga", type=Path, help="RUN/paper_ga: bench/paper_ga.py's finished scenarios")
    ap.add_argument("--paper-ga-estimate", type=Path, help="the JSON of `bench/paper_ga.py --estimate --json`")
    ap.add_argument("--command", default="hdslc run --preset grid --out runs/grid")
    ap.add_argument("--notes", type=Path, help="a Markdown file of notes (how it was run, commit, load) placed under the title")
    ap.add_argument("--out", type=Path, default=ROOT)
    ap.add_argument("--name", default="results", help="the page NAME.md, its figures under NAME/ (default results)")
    ap.add_argument("--title", default="Results: the paper's grid, reproduced")
    args = ap.parse_args(argv)
    try:  # every input is read and every section built before anything is written
        page = _write(args)
    except (OSError, ValueError, KeyError) as exc:
        print(f"make_results: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {page}")
    return 0


def _write(args) -> Path:
    cfg, summary, results = _load(args.run)
    abl = json.loads(args.ablation.read_text()) if args.ablation else None
    est = json.loads(args.paper_ga_estimate.read_text()) if args.paper_ga_estimate else None
    paper_ga = ({f.parent.name: json.loads(f.read_text()) for f in sorted(args.paper_ga.glob("*/result.json"))}
                if args.paper_ga else {})
    scale = scale_section(args.scale) if args.scale else None
    figs = args.out / args.name
    figs.mkdir(parents=True, exist_ok=True)
    for src in ("report/fig5_heatmaps.png", "report/fig6_cooccurrence.png", "report/learning_curve.png", "stage1/heatmaps.png"):
        if (args.run / src).exists():
            shutil.copyfile(args.run / src, figs / Path(src).name.replace("heatmaps.png", "stage1_heatmaps.png")
                            if src.startswith("stage1") else figs / Path(src).name)
    comp, counts = comparison_section(results)
    pc = cfg["pipeline"]
    lines = [f"# {args.title}", ""]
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
        *paper_section(summary, paper_ga), "",
        "Absolute values can differ: the paper publishes no simulator constants (speeds, radii, turn rates, time step, "
        "spawn geometry), so ours are calibrated (docs/simulator.md) so that the small cells are neither trivial nor hopeless "
        "and a random population wins sometimes; "
        + ("the grid's budgets are also far below the paper's (next section), except in the rows \"at the paper's budget\" "
           "(bench/paper_ga.py, below). " if paper_ga else "the budgets here are also far below the paper's (next section). ") +
        "What should carry over is the shape: Stage 3 far above the GA baseline, Stage 4 above Stage 3, and the gap "
        "growing with R.", "",
        "## Budgets", "",
        "| what | simulated episodes |", "|---|---:|",
        *[f"| {k} | {v:,} |" for k, v in summary["budgets"].items()], "",
        "## Figure 5: the grid", "",
        *grid_section(results), "",
        f"![Figure 5]({args.name}/fig5_heatmaps.png)", "",
        "## Paired comparisons", "",
        f"The ordering Stage 4 ≥ Stage 3 > GA baseline ≥ random (≥: the interval on the difference does not lie below 0; "
        f">: it lies above 0), on both the best and the top-10% mean, holds in **{counts['holds']} of {counts['n']}** scenarios. "
        f"Of the {counts['eligible']} scenarios where Stage 3's top-10% lies between 0.1 and 0.9, Stage 4 is strictly better "
        f"than Stage 3 (interval above 0) in **{counts['strict_top10']}** on the top-10% mean and in "
        f"**{counts['strict_best']}** on the best.", "",
        *comp, "",
        "## Figure 6 and the learning curve", "",
        f"![Figure 6]({args.name}/fig6_cooccurrence.png)", "",
        f"![Learning curve]({args.name}/learning_curve.png)", "",
        "Stage 1 (Figure 3):", "",
        f"![Stage 1]({args.name}/stage1_heatmaps.png)", "",
    ]
    if abl:
        lines += ["## Stage 4 ablation", "",
                  "`python bench/stage4_ablation.py --run RUN --json` on the same Stage 1. Every variant plays the same "
                  "round and held-out episodes, so Stage 3 (round 0) is the same in all of them; `paper` is the paper's rule "
                  "(proposal=sample), `model` the default (proposal=model: swaps and Thompson samples from the member model), "
                  "`swap` swaps and fresh samples, `no_refinement` a control whose weights never leave Stage 1's, `legacy` "
                  "the rule before the paper's refinement was implemented.", "",
                  *ablation_section(abl), ""]
    if scale:
        lines += ["## Beyond the paper: R = 50 and R = 100", "", *scale, ""]
    if est or paper_ga:
        g = (est or next(iter(paper_ga.values()), {})).get("ga") or {}
        lines += ["## The paper's flat GA at the paper's budget", "",
                  "`python bench/paper_ga.py --run RUN --scenarios 10x1.5,20x1.5` runs the Stage 1 GA directly on the large "
                  f"scenario with population {g.get('population', 1024)}, {g.get('generations', 128)} generations and "
                  f"{g.get('episodes', 128)} episodes an evaluation, resumable per generation, then chooses and measures it like "
                  "every method of the run, on the run's validation and held-out episodes, beside the run's own Stage 3 and "
                  "Stage 4 (measured again in the same call, to the run's numbers).", "",
                  *paper_ga_section(paper_ga, est), ""]
    page = args.out / f"{args.name}.md"
    page.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return page


if __name__ == "__main__":
    sys.exit(main())
