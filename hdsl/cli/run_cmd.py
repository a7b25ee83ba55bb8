"""hdslc run: the whole pipeline, Stage 1 to the report, resumable."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from hdsl.cli._common import EXIT_OK, EXIT_USAGE, add_output_flags
from hdsl.cli._run_common import add_config_flags, load_config, load_tables, multi_process, open_run_dir

EXAMPLES = """\
examples:
  hdslc run                                   the quick preset into runs/quick
  hdslc run --preset paper --out runs/paper   the paper's grid (hours; a GPU helps)
  hdslc run --set pipeline.reds=[10,20] --set pipeline.rounds=6
  (kill it and run the same command again: it resumes and ends with the same result)
"""


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="the whole GA-DP pipeline and its report",
                       description="Stage 1 (or reuse a finished one in the same --out), Stages 2-4 and the baselines over "
                                   "a grid of reds x blue/red ratios, then the report (index.html).",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_flags(p, "runs/quick")
    add_output_flags(p)
    p.set_defaults(func=run)


@multi_process
def run(args, ui) -> int:
    cfg = load_config(args, ui)
    blue, red = load_tables(cfg, args.heuristics)
    from hdsl.cli.evolve_cmd import _evolve
    from hdsl.runtime import distributed
    from hdsl.runtime.report import paper_rows
    from hdsl.runtime.storage import StorageError, write_json

    out = Path(args.out)
    t0 = time.perf_counter()
    try:
        open_run_dir(out, cfg, blue, red)
        stage1 = _evolve(cfg, blue, red, out, ui)
        distributed.barrier("hdsl-stage1")  # Stage 1's files are all written before any process reads them
        results = _pipeline(cfg, blue, red, out, ui)
        distributed.barrier("hdsl-pipeline")
        wall = time.perf_counter() - t0
        curve = _difficulty(cfg, blue, red, out, ui)
        rows = summary_rows(results)
        report = _report(cfg, blue, red, out, results, rows, wall, curve)
        write_json(out / "summary.json", {
            "wall_seconds": wall, "rows": rows, "stage1_seconds": stage1["summary"]["seconds"],
            "budgets": budgets(cfg, results),
            "comparisons": {f"R{r}_B{res['blues']}": res["comparisons"] for (r, _), res in results.items()},
            "ordering_holds": {f"R{r}_B{res['blues']}": res["ordering_holds"] for (r, _), res in results.items()},
            "paper": paper_rows(results)})
    except StorageError as exc:
        ui.error(f"hdslc run: {exc}")
        return EXIT_USAGE
    if ui.json:
        ui.emit_json({"wall_seconds": wall, "rows": rows, "report": str(report)})
    else:
        _print(ui, rows, results)
        ui.info(f"done in {wall:.0f} s; report: {report}")
    return EXIT_OK


def _pipeline(cfg, blue, red, out, ui):
    from hdsl.runtime.pipeline import run_pipeline

    if ui.quiet or ui.json:
        return run_pipeline(cfg, blue, red, out)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    total = len(cfg.pipeline.reds) * len(cfg.pipeline.ratios) * cfg.pipeline.rounds
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[status]}"),
                  TimeElapsedColumn(), console=ui.err_console) as bar:
        task = bar.add_task("Stages 2-4", total=total, status="")

        def progress(event, **info):
            if event == "round":
                bar.update(task, advance=1, status=f"{info['reds']}R×{info['blues']}B round {info['round'] + 1}/{info['rounds']} best {info['best']:.2f}")
            elif event == "scenario":
                bar.update(task, status=f"{info['reds']}R×{info['blues']}B: Stage 3")
            elif event == "baselines":
                bar.update(task, status=f"{info['reds']}R×{info['blues']}B: baselines, selection and held-out evaluation")

        return run_pipeline(cfg, blue, red, out, progress=progress)


def _difficulty(cfg, blue, red, out, ui):
    """The run config's difficulty curve (difficulty/curve.json and curve.png), or None when disabled."""
    from hdsl.runtime.difficulty import run_curve

    if not cfg.difficulty.enabled:
        return None
    ui.info(f"difficulty curve: R {', '.join(map(str, cfg.difficulty.reds))} x B/R "
            f"{', '.join(f'{q:g}' for q in cfg.difficulty.ratios)} (cached in {out / 'difficulty'})")
    return run_curve(cfg, blue, red, out / "difficulty")


def summary_rows(results):
    from hdsl.runtime.pipeline import METHODS
    from hdsl.runtime.report import METHOD_LABELS

    rows = []
    for (r, ratio), res in results.items():
        for key in METHODS:
            m = res["methods"][key]
            rows.append({"reds": r, "blues": res["blues"], "B/R": ratio, "method": METHOD_LABELS[key], "key": key,
                         "top10": round(float(m["top10_mean"]), 3), "top10_ci95": [round(float(x), 3) for x in m["top10_ci95"]],
                         "best": round(float(m["best"]), 3), "best_ci95": [round(float(x), 3) for x in m["best_ci95"]],
                         "episodes": int(m["episodes"]), "budget_episodes": int(m["budget_episodes"])})
    return rows


def _print(ui, rows, results):
    from rich.table import Table

    t = Table(title="Held-out win rates (95% Wilson intervals)", title_justify="left")
    for col in ("R", "B", "B/R", "method", "top-10% mean", "best"):
        t.add_column(col, justify="right" if col not in ("method",) else "left")
    for row in rows:
        # from the unrounded result, as docs/make_results.py does: the rows' 3-decimal values would round twice
        # (0.74547 -> 0.745 -> "0.74" against the page's "0.75")
        m = results[(row["reds"], row["B/R"])]["methods"][row["key"]]
        t.add_row(str(row["reds"]), str(row["blues"]), f"{row['B/R']:g}", row["method"],
                  f"{m['top10_mean']:.3f} [{m['top10_ci95'][0]:.2f}, {m['top10_ci95'][1]:.2f}]",
                  f"{m['best']:.3f} [{m['best_ci95'][0]:.2f}, {m['best_ci95'][1]:.2f}]")
    ui.table(t)
    held = sum(bool(res.get("ordering_holds")) for res in results.values())
    ui.info(f"Stage 4 >= Stage 3 > GA baseline >= random (paired 95% intervals, both statistics): {held} of {len(results)} scenarios")


def budgets(cfg, results) -> dict:
    from hdsl.runtime.baselines import stage1_episodes
    from hdsl.runtime.pipeline import METHODS
    from hdsl.runtime.report import METHOD_LABELS

    out = {"Stage 1 (every cell, once for the grid)": stage1_episodes(cfg)}
    for key in METHODS:
        out[f"{METHOD_LABELS[key]} (per scenario, each)"] = int(next(iter(results.values()))["budget_episodes"][key]) if results else 0
    return out


def _report(cfg, blue, red, out, results, rows, wall, curve=None):
    import jax

    from hdsl.runtime import render, report
    from hdsl.runtime.baselines import stage1_episodes
    from hdsl.runtime.sim import Tables
    from hdsl.runtime.stage1 import chromosome_from
    from hdsl.runtime.storage import read_arrays

    rdir = out / "report"
    sel = (f"shortlisted on training episodes, chosen in a race of {cfg.pipeline.validation_episodes} validation episodes "
           f"a pass, measured on {cfg.pipeline.heldout_episodes} held-out episodes")
    figures = [
        (report.pipeline_heatmaps(cfg, results, rdir),
         f"Figure 5. Held-out win rate over the grid of scenarios (rows: R reds; columns: B/R), for the GA baseline, "
         f"Stage 3 and Stage 4. Top row: the mean of each method's top 10% of chromosomes; bottom row: its best "
         f"chromosome ({sel})."),
        (report.figure6(out, results, blue.names, rdir),
         "Figure 6. Which heuristics the top 10% of chromosomes use (node size: how many agents run it; edge width: "
         "how many teams use both), heuristics numbered from 0 as in the list below: (a) the Stage 1 GA's final "
         "population in one small cell, (b) the GA baseline and (c) Stage 4 in one large scenario."),
        (report.learning_curve(results, stage1_episodes(cfg), rdir),
         "Learning curve in one large scenario: training win rate (best and top-10% of each round or generation) "
         "against simulated episodes. Stage 1 is spent once for every scenario of the grid: (a) counts every episode, "
         "so Stages 1-4 start at this scenario's share of Stage 1 (shaded), often many times the baselines' whole "
         "budget; (b) counts only the episodes spent in this scenario, so every curve can be read. The GA baseline "
         "starts from nothing."),
        (out / "stage1" / "heatmaps.png",
         "Figure 3. Stage 1 on the small cells (rows reds, columns blues): a random population against the GA's final "
         "population, top-10% mean and best; the GA's best is measured on held-out episodes (the P(r, b) that Stage 2 "
         "reads), the rest on a fresh re-evaluation set."),
        (out / "stage1" / "learning_curves.png",
         "Stage 1 learning curves: the GA's best and mean fitness per generation in every cell (training episodes)."),
    ]
    if curve is not None:
        figures.append((out / "difficulty" / "curve.png", difficulty_caption(cfg, curve)))
    # a rendered episode of the best large team
    (r, ratio), res = max(results.items(), key=lambda kv: (kv[0][0], kv[1]["methods"]["stage4"]["best"]))
    arrays, meta = read_arrays(out / "pipeline" / f"R{r}_B{res['blues']}" / "best.npz")
    best = jax.tree_util.tree_map(lambda x: x[0], chromosome_from(arrays, "", r))
    tr = render.record(jax.random.key(cfg.seed + 99), best, Tables(blue, red), cfg.sim)
    figures += report.engagement_figures(render.render_all(tr, rdir, stem=f"best_R{r}_B{res['blues']}"), tr, r, res["blues"])
    return report.index_html(cfg, results, blue.names, figures, out, rows, wall, budgets(cfg, results))


def difficulty_caption(cfg, curve) -> str:
    rows, rises = curve
    d = cfg.difficulty
    head = (f"Difficulty curve of this run's scenario ({cfg.sim.scenario}): win rate against R at each B/R, for a random "
            f"population ({d.population} chromosomes: the mean, thick) and every heuristic as a homogeneous team at its "
            f"defaults, {d.episodes} shared episodes a point, 95% intervals. A scenario that tests the method gets no "
            f"easier as R grows. ")
    if rises:
        return head + "Here it does, beyond the intervals: " + "; ".join(str(r) for r in rises[:6]) + (
            f" (and {len(rises) - 6} more)" if len(rises) > 6 else "") + "."
    return head + "No curve rises with R beyond its intervals from R = 10 on."
