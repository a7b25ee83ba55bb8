"""hdslc difficulty: the scenario's difficulty curve as the swarm grows, at fixed B/R."""

from __future__ import annotations

import argparse
import math

from hdsl.cli._common import EXIT_DIAGNOSTICS, EXIT_OK, UsageError, add_output_flags, positive_int
from hdsl.cli._run_common import SET_HELP

EXAMPLES = """\
examples:
  hdslc difficulty                                   the default scenario, R 5..100 x B/R 1.0, 1.3, 1.5
  hdslc difficulty --set sim.blue_radius=0.01 --png curve.png
  hdslc difficulty --reds 10,30,60 --ratios 1.5 --json
  hdslc difficulty --set sim.scenario=dense-ring --strict   exit 1: the old constants get easier as R grows
"""


def add_parser(sub) -> None:
    p = sub.add_parser("difficulty", help="win rates of random and single-heuristic teams as R grows (does the scenario scale?)",
                       description="For each R reds x B/R ratio (B = round(R x B/R) blues), the win rate of a random "
                                   "population (mean; top 10% and best chosen on half the episodes, reported on the "
                                   "other half) and of every heuristic as a homogeneous team at its defaults, on the "
                                   "same episodes, with 95% intervals, reds killed per blue lost and the mean episode "
                                   "length. A scenario that tests the paper's claim gets no easier as R grows.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", choices=("quick", "grid", "paper"), default="quick",
                   help="the run settings whose [sim] table is measured (default: quick; they share one [sim])")
    p.add_argument("--config", metavar="FILE", help="a TOML run config merged over the preset (its [sim] table)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    p.add_argument("--heuristics", action="append", default=[], metavar="DIR", help="extra .hdsl heuristics folder (repeatable)")
    p.add_argument("--reds", default="5,10,20,30,50,100", metavar="LIST", help="red counts R (default: 5,10,20,30,50,100)")
    p.add_argument("--ratios", default="1.0,1.3,1.5", metavar="LIST", help="B/R ratios (default: 1.0,1.3,1.5)")
    p.add_argument("--population", type=positive_int, default=None, metavar="N",
                   help="random chromosomes per cell (default: 48, or 24 from R = 50)")
    p.add_argument("--episodes", type=positive_int, default=None, metavar="N",
                   help="episodes per team, shared by every team of a cell (default: 64, or 32 from R = 50)")
    p.add_argument("--seed", type=int, default=0, help="the seed (default: 0)")
    p.add_argument("--from-reds", type=int, default=10, metavar="R",
                   help="check that no curve rises beyond its intervals from this R on (default: 10)")
    p.add_argument("--strict", action="store_true", help="exit 1 if some curve rises with R beyond its intervals")
    p.add_argument("--png", metavar="FILE", help="also write the curve as a PNG")
    add_output_flags(p)
    p.set_defaults(func=run)


def _numbers(flag: str, text: str, kind):
    out = []
    for part in text.split(","):
        part = part.strip()
        try:
            value = kind(part)
        except ValueError:
            raise UsageError(f"{flag} {text!r}: {part!r} is not a number") from None
        if not (math.isfinite(value) and value > 0):
            raise UsageError(f"{flag} {text!r}: every value must be positive, got {part}")
        out.append(value)
    if len(set(out)) != len(out):
        raise UsageError(f"{flag} {text!r}: a value is repeated")
    return out


def parse_axes(reds_text: str, ratios_text: str) -> tuple[list[int], list[float]]:
    reds = sorted(_numbers("--reds", reds_text, int))
    ratios = sorted(_numbers("--ratios", ratios_text, float))
    return reds, ratios


def run(args, ui) -> int:
    from pathlib import Path

    reds, ratios = parse_axes(args.reds, args.ratios)
    for path in args.heuristics:
        if not Path(path).exists():
            raise UsageError(f"--heuristics {path}: no such file or folder")
    if args.png and Path(args.png).is_dir():
        raise UsageError(f"--png {args.png}: is a folder; give a file name")
    from hdsl.cli._run_common import load_tables, red_paths
    from hdsl.runtime.compile_cache import use_compile_cache
    from hdsl.runtime.devices import use_cpu_cores
    from hdsl.runtime.runconfig import load_run_config

    cfg = load_run_config(args.preset, args.config, args.overrides, None)
    red_paths(cfg)
    use_cpu_cores()
    use_compile_cache()
    blue, red = load_tables(cfg, args.heuristics)
    rows = _measure(args, ui, cfg, blue, red, reds, ratios)

    from hdsl.runtime.difficulty import check_monotone, plot_curve

    rises = check_monotone(rows, from_reds=args.from_reds)
    if args.png:
        try:
            plot_curve(rows, args.png, title=_title(cfg))
        except OSError as exc:
            raise UsageError(f"--png {args.png}: cannot write: {exc.strerror or exc}") from None
    if ui.json:
        ui.emit_json([r.as_dict() for r in rows])
    else:
        _print(ui, rows)
        if rises:
            ui.info(f"[!] the scenario gets easier as it grows (R >= {args.from_reds}), beyond the intervals:")
            for rise in rises:
                ui.info(f"    {rise}")
        else:
            ui.info(f"No curve rises with R beyond its intervals from R = {args.from_reds} on.")
        if args.png:
            ui.info(f"curve: {args.png}")
    return EXIT_DIAGNOSTICS if (args.strict and rises) else EXIT_OK


def _title(cfg) -> str:
    return f"difficulty curve, scenario {cfg.sim.scenario}" if cfg.sim.scenario else "difficulty curve"


def _measure(args, ui, cfg, blue, red, reds, ratios):
    """The curve in two passes when no size is given: up to R = 30 at the larger
    default, from R = 50 at the smaller (the large cells cost most per episode)."""
    from hdsl.runtime.difficulty import difficulty_curve

    def sizes(r):
        big = r >= 50
        return (args.population or (24 if big else 48)), (args.episodes or (32 if big else 64))

    groups: dict[tuple[int, int], list[int]] = {}
    for r in reds:
        groups.setdefault(sizes(r), []).append(r)
    rows = []
    if ui.quiet or ui.json:
        for (pop, eps), rs in groups.items():
            rows += difficulty_curve(blue, red, cfg.sim, reds=rs, ratios=ratios, population=pop, episodes=eps, seed=args.seed)
    else:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(TextColumn("[bold]difficulty"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[status]}"),
                      TimeElapsedColumn(), console=ui.err_console) as bar:
            task = bar.add_task("difficulty", total=len(reds), status="")
            for (pop, eps), rs in groups.items():
                rows += difficulty_curve(blue, red, cfg.sim, reds=rs, ratios=ratios, population=pop, episodes=eps,
                                         seed=args.seed,
                                         progress=lambda reds, **_: bar.update(task, advance=1, status=f"R = {reds} done"))
    order = {r: i for i, r in enumerate(reds)}
    rows.sort(key=lambda row: order[row.reds])  # stable: ratio and policy order kept within an R
    return rows


def _print(ui, rows) -> None:
    from rich.table import Table

    reds = sorted({r.reds for r in rows})
    for q in sorted({r.ratio for r in rows}):
        t = Table(title=f"B/R = {q:g}: win rate [95% interval]; reds killed per blue lost, mean steps", title_justify="left")
        t.add_column("policy")
        for r in reds:
            b = next(row.blues for row in rows if row.reds == r and row.ratio == q)
            t.add_column(f"{r}R x {b}B", justify="right")
        for policy in dict.fromkeys(row.policy for row in rows):
            cells = []
            for r in reds:
                row = next((x for x in rows if x.reds == r and x.ratio == q and x.policy == policy), None)
                if row is None:
                    cells.append("-")
                    continue
                kpl = "inf" if math.isinf(row.kills_per_loss) else f"{row.kills_per_loss:.2f}"
                cells.append(f"{row.win:.3f} [{row.lo:.2f}, {row.hi:.2f}]\n[dim]{kpl} k/l, {row.steps:.0f} st[/dim]")
            t.add_row(policy, *cells)
        ui.table(t)
