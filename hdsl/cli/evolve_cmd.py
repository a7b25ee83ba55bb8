"""hdslc evolve: Stage 1, the GA over every small cell, resumable."""

from __future__ import annotations

import argparse
from pathlib import Path

from hdsl.cli._common import EXIT_OK, UsageError, add_output_flags
from hdsl.cli._run_common import add_config_flags, load_config, load_tables, multi_process, open_run_dir, parse_cells

EXAMPLES = """\
examples:
  hdslc evolve --preset quick --out runs/s1              every cell 1-5 reds x 1-8 blues
  hdslc evolve --cells 1-3x1-4 --set ga.generations=4 --set ga.population=64
  hdslc evolve --preset paper --out runs/paper           the paper's settings (a GPU helps)
  (kill it and run the same command again: it resumes where it stopped)
"""


def add_parser(sub) -> None:
    p = sub.add_parser("evolve", help="Stage 1: evolve small teams, build P(r,b) and the library",
                       description="Run the Stage 1 GA on every cell (r reds x b blues), checkpointing each generation.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_flags(p, "runs/stage1")
    p.add_argument("--cells", metavar="R0-R1xB0-B1", help="only these cells, e.g. 1-3x1-4 (default: the config's stage1.reds x stage1.blues)")
    add_output_flags(p)
    p.set_defaults(func=run)


@multi_process
def run(args, ui) -> int:
    cfg = load_config(args, ui)
    only = None
    if args.cells:
        (r0, r1), (b0, b1) = parse_cells(args.cells)
        (R0, R1), (B0, B1) = cfg.stage1.reds, cfg.stage1.blues
        if not (R0 <= r0 and r1 <= R1 and B0 <= b0 and b1 <= B1):
            raise UsageError(f"--cells {args.cells}: outside the configured grid {R0}-{R1}x{B0}-{B1} (set stage1.reds / stage1.blues)")
        only = [(r, b) for r in range(r0, r1 + 1) for b in range(b0, b1 + 1)]
    blue, red = load_tables(cfg, args.heuristics)
    out = Path(args.out)  # a StorageError exits 2 (hdsl.cli.exit_status)
    open_run_dir(out, cfg, blue, red)
    result = _evolve(cfg, blue, red, out, ui, only)
    summary = _summary(cfg, result)
    if ui.json:
        ui.emit_json(summary)
    else:
        _print_table(ui, cfg, result)
        ui.info(f"Stage 1 done in {result['summary']['seconds']:.1f} s; P(r,b) in {out / 'stage1' / 'ptable.json'}")
    return EXIT_OK


def _evolve(cfg, blue, red, out, ui, only=None):
    from hdsl.runtime.report import stage1_plots
    from hdsl.runtime.stage1 import cells, run_stage1

    todo = only or cells(cfg)
    total_gens = len(todo) * cfg.ga.generations
    if ui.quiet or ui.json:
        def warn_only(event, **info):
            if event == "warning":
                ui.error(f"warning: {info['message']}")

        result = run_stage1(cfg, blue, red, out, progress=warn_only, only_cells=only)
    else:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[status]}"),
                      TimeElapsedColumn(), TimeRemainingColumn(), console=ui.err_console, transient=False) as bar:
            task = bar.add_task("Stage 1", total=total_gens, status="")
            done_cells = {"n": 0}

            def progress(event, **info):
                if event == "generation":
                    bar.update(task, advance=1, status=f"{info['reds']}R×{info['blues']}B gen {info['generation'] + 1}/{info['generations']} best {info['best']:.2f} mean {info['mean']:.2f}")
                elif event == "cell_done":
                    done_cells["n"] += 1
                    bar.update(task, completed=done_cells["n"] * cfg.ga.generations)
                elif event == "warning":
                    bar.console.print(f"warning: {info['message']}", markup=False, highlight=False)

            result = run_stage1(cfg, blue, red, out, progress=progress, only_cells=only)
    try:
        stage1_plots(cfg, result, out / "stage1")
    except Exception as exc:  # a plot failing must not lose the results  # noqa: BLE001
        ui.error(f"warning: plots not written: {exc}")
    return result


def _summary(cfg, result):
    return {
        "seconds": result["summary"]["seconds"],
        "cells": [{"reds": r, "blues": b, "best": res["best"]["rate"], "ci95": res["best"]["ci95"],
                   "random_top10": res["random"]["top10_mean"], "final_top10": res["final"]["top10_mean"],
                   "heuristics": res["best"]["heuristics"]} for (r, b), res in result["results"].items()],
        "ptable": result["ptable"]["p"],
    }


def _print_table(ui, cfg, result):
    from rich.table import Table

    r0, r1 = cfg.stage1.reds
    b0, b1 = cfg.stage1.blues
    t = Table(title="Stage 1: P(r, b), best chromosome on held-out episodes (random top-10% → GA top-10% below)", title_justify="left")
    t.add_column("reds \\ blues", justify="right")
    for b in range(b0, b1 + 1):
        t.add_column(str(b), justify="right")
    for r in range(r0, r1 + 1):
        row = []
        for b in range(b0, b1 + 1):
            res = result["results"].get((r, b))
            if res is None:
                row.append("-")
                continue
            row.append(f"{res['best']['rate']:.2f}\n[dim]{res['random']['top10_mean']:.2f}→{res['final']['top10_mean']:.2f}[/dim]")
        t.add_row(str(r), *row)
    ui.table(t)
