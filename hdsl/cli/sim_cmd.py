"""hdslc sim: run one engagement and render it (PNG launch + later moment, animated GIF)."""

from __future__ import annotations

import argparse
from pathlib import Path

from hdsl.cli._common import EXIT_OK, UsageError, add_output_flags

EXAMPLES = """\
examples:
  hdslc sim --reds 3 --team "predictive_interception:0, threat_level_assessment:1, circle:2"
  hdslc sim --reds 10 --blues 15 --random --seed 4 --out runs/sim
  hdslc sim --reds 5 --team-file team.json --no-gif
  hdslc sim --reds 3 --team "proportional_navigation:0, pincer:1, backstop:2" --heuristics examples/heuristics
team.json: {"agents": [{"heuristic": "chase", "warehouse": 0, "params": {"pick": 1}}, ...],
            "groups": [5]}   (reds per squad; each agent may name its "squad")
"""


def add_parser(sub) -> None:
    p = sub.add_parser("sim", help="run and render one engagement", description="Run one engagement and render it.",
                       epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--reds", type=int, required=True, help="number of attackers")
    p.add_argument("--blues", type=int, help="number of defenders (with --random)")
    team = p.add_mutually_exclusive_group(required=True)
    team.add_argument("--team", metavar="H[:W],...", help="heuristic[:warehouse] per defender, default params")
    team.add_argument("--team-file", metavar="FILE", help="a JSON team")
    team.add_argument("--random", action="store_true", help="a random chromosome")
    p.add_argument("--seed", type=int, default=0, help="episode seed")
    p.add_argument("--out", default="runs/sim", metavar="DIR", help="where the pictures go (default runs/sim)")
    p.add_argument("--no-gif", action="store_true", help="skip the animation")
    p.add_argument("--config", metavar="FILE", help="a TOML run config ([sim] is used)")
    p.add_argument("--heuristics", action="append", default=[], metavar="DIR", help="extra .hdsl heuristics folder (repeatable)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help="e.g. --set sim.dt=0.05")
    add_output_flags(p)
    p.set_defaults(func=run)


def run(args, ui) -> int:
    if args.reds < 1 or args.reds > 1000:
        raise UsageError("--reds must be between 1 and 1000")
    if args.random and (args.blues is None or not 1 <= args.blues <= 1000):
        raise UsageError("--random needs --blues N (1..1000)")
    from hdsl.cli._files import collect
    from hdsl.cli._run_common import load_tables
    from hdsl.runtime.runconfig import load_run_config
    from hdsl.runtime.storage import check_folder

    if args.heuristics:
        collect(list(args.heuristics))  # UsageError: no such file or folder, or no .hdsl files in it
    check_folder(args.out)  # a file in the way of --out: refused before anything is compiled

    cfg = load_run_config(None, args.config, args.overrides)  # a ConfigError exits 2 (hdsl.cli.exit_status)
    blue, red = load_tables(cfg, args.heuristics)
    from hdsl.runtime.compile_cache import use_compile_cache

    use_compile_cache()  # before the first compilation; CompileCacheError exits 2
    import jax

    from hdsl.runtime import render, teams
    from hdsl.runtime.chromosome import random_chromosome
    from hdsl.runtime.sim import Tables

    n_wh = len(cfg.sim.warehouses)
    if args.team:  # a TeamError or StorageError below exits 2 (hdsl.cli.exit_status)
        chrom = teams.parse_team(args.team, blue, args.reds, n_wh)
    elif args.team_file:
        chrom = teams.load_team_file(args.team_file, blue, args.reds, n_wh)
    else:
        chrom = random_chromosome(jax.random.key(args.seed + 7919), args.blues, args.reds, len(blue.names), blue.n_int, blue.n_float, n_wh)
    tr = render.record(jax.random.key(args.seed), chrom, Tables(blue, red), cfg.sim)
    paths = render.render_all(tr, Path(args.out), gif=not args.no_gif)
    summary = {"win": tr.win, "cause": render.CAUSES.get(tr.cause, str(tr.cause)), "end_step": tr.end_step,
               "seconds": tr.end_step * tr.dt, "reds_destroyed": tr.reds_destroyed,
               "blues_lost": tr.blues_lost, "team": teams.describe(chrom, blue),
               "files": [str(p) for p in paths]}
    if ui.json:
        ui.emit_json(summary)
    else:
        ui.info(f"{'WIN' if tr.win else 'LOSS'}: {summary['cause']} after {summary['seconds']:.1f} s "
                f"({summary['reds_destroyed']}/{args.reds} attackers destroyed, {summary['blues_lost']} defenders lost)")
        for p in paths:
            ui.info(f"wrote {p}")
    return EXIT_OK
