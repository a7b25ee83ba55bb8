"""hdslc run: the whole pipeline, Stage 1 to the report, resumable."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from hdsl.cli._common import EXIT_OK, EXIT_USAGE, add_output_flags
from hdsl.cli._run_common import add_config_flags, load_config, load_tables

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


def run(args, ui) -> int:
    cfg = load_config(args)
    blue, red = load_tables(cfg, args.heuristics)
    from hdsl.cli.evolve_cmd import _evolve
    from hdsl.runtime.storage import StorageError, open_run, write_json

    out = Path(args.out)
    t0 = time.perf_counter()
    try:
        open_run(out, {"table": blue.hash, "attacker": red.hash, "stage1_config": cfg.digest("seed", "sim", "ga", "stage1")})
        write_json(out / "config.json", cfg.to_dict())
        stage1 = _evolve(cfg, blue, red, out, ui)
        results = _pipeline(cfg, blue, red, out, ui)
        wall = time.perf_counter() - t0
        rows = summary_rows(results)
        report = _report(cfg, blue, red, out, results, rows, wall)
        write_json(out / "summary.json", {"wall_seconds": wall, "rows": rows, "stage1_seconds": stage1["summary"]["seconds"]})
    except StorageError as exc:
        ui.error(f"hdslc run: {exc}")
        return EXIT_USAGE
    if ui.json:
        ui.emit_json({"wall_seconds": wall, "rows": rows, "report": str(report)})
    else:
        _print(ui, rows)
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
                bar.update(task, status=f"{info['reds']}R×{info['blues']}B: baselines and held-out evaluation")

        return run_pipeline(cfg, blue, red, out, progress=progress)


def summary_rows(results):
    rows = []
    for (r, ratio), res in results.items():
        for key, label in (("random", "random"), ("flat_ga", "flat GA"), ("stage3", "Stage 3"), ("stage4", "Stage 4")):
            m = res["methods"][key]
            rows.append({"reds": r, "blues": res["blues"], "B/R": ratio, "method": label,
                         "top10": round(m["top10_mean"], 3), "top10_ci95": [round(x, 3) for x in m["top10_ci95"]],
                         "best": round(m["best"], 3), "best_ci95": [round(x, 3) for x in m["best_ci95"]],
                         "episodes": m["episodes"]})
    return rows


def _print(ui, rows):
    from rich.table import Table

    t = Table(title="Held-out win rates (95% Wilson intervals)", title_justify="left")
    for col in ("R", "B", "B/R", "method", "top-10% mean", "best"):
        t.add_column(col, justify="right" if col not in ("method",) else "left")
    for row in rows:
        t.add_row(str(row["reds"]), str(row["blues"]), str(row["B/R"]), row["method"],
                  f"{row['top10']:.3f} [{row['top10_ci95'][0]:.2f}, {row['top10_ci95'][1]:.2f}]",
                  f"{row['best']:.3f} [{row['best_ci95'][0]:.2f}, {row['best_ci95'][1]:.2f}]")
    ui.table(t)


def _report(cfg, blue, red, out, results, rows, wall):
    import jax

    from hdsl.runtime import render, report
    from hdsl.runtime.sim import Tables
    from hdsl.runtime.stage1 import chromosome_from
    from hdsl.runtime.storage import read_arrays

    rdir = out / "report"
    images = [report.pipeline_heatmaps(cfg, results, rdir), report.learning_curves(results, rdir)]
    images += report.cooccurrence(results, blue.names, rdir)
    images += [out / "stage1" / "heatmaps.png", out / "stage1" / "learning_curves.png"]
    # a rendered episode of the best large team
    (r, ratio), res = max(results.items(), key=lambda kv: (kv[0][0], kv[1]["methods"]["stage4"]["best"]))
    arrays, meta = read_arrays(out / "pipeline" / f"R{r}_B{res['blues']}" / "best.npz")
    best = jax.tree_util.tree_map(lambda x: x[0], chromosome_from(arrays, "", r))
    tr = render.record(jax.random.key(cfg.seed + 99), best, Tables(blue, red), cfg.sim)
    images += render.render_all(tr, rdir, stem=f"best_R{r}_B{res['blues']}")
    return report.index_html(cfg, results, blue.names, images, out, rows, wall)
