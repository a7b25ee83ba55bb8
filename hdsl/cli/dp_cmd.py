"""``hdslc dp``: Stage 2 on its own -- split R attackers among B defenders from a win-rate table."""

from __future__ import annotations

import argparse
from typing import Any

DESCRIPTION = """\
Stage 2 of the GA-DP pipeline. Given a win-rate table P(r, b) (from Stage 1, or
any JSON file), split R attackers into groups of at most k, give each group its
own defenders, and maximise the joint win rate prod P(r_i, b_i) with an exact
dynamic program. Prints the best M allocations, distinct as multisets of groups.

TABLE is a JSON file {"p": [[...], ...]} where p[i][j] is the win rate of j+1
blues against i+1 reds (with "wins" and "episodes" arrays, the smoothed rates
(wins+1)/(episodes+2) are used), or a run directory: <dir>/stage1/ptable.json.
A cell measured over 0 episodes (or null in "p") is left out of the DP, and the
command says which cells were left out.
"""

EPILOG = """\
examples:
  hdslc dp --table runs/quick --reds 20 --blues 26           best split of 20 attackers among 26 defenders
  hdslc dp --table ptable.json --reds 10 --blues 13 --top 10 the 10 best distinct allocations
  hdslc dp --table ptable.json --reds 10 --blues 13 --curve 8-20
                                                             also: best win rate for every B from 8 to 20
  hdslc dp --table ptable.json --reds 10 --blues 15 --allow-idle --json
                                                             at most 15 defenders, machine-readable
"""


def _blues_range(text: str) -> tuple[int, int]:
    """Parse ``B0-B1`` (or a single ``B``) for --curve."""
    lo, sep, hi = text.partition("-")
    try:
        b0 = int(lo)
        b1 = int(hi) if sep else b0
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a range of defender counts like 8-20, got {text!r}") from None
    if b0 < 1 or b1 < b0:
        raise argparse.ArgumentTypeError(f"expected 1 <= B0 <= B1 in B0-B1, got {text!r}")
    return b0, b1


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "dp",
        help="Stage 2: best allocations of defenders to attacker groups (exact DP)",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--table", required=True, metavar="FILE", help="win-rate table JSON, or a run directory")
    p.add_argument("--reds", required=True, type=int, metavar="R", help="number of attackers")
    p.add_argument("--blues", required=True, type=int, metavar="B", help="number of defenders")
    p.add_argument("--k", type=int, metavar="K", help="largest attacker group (default: the table's rows)")
    p.add_argument("--b-max", type=int, metavar="N", help="largest defender sub-team (default: the table's columns)")
    p.add_argument("--top", type=int, default=5, metavar="M", help="how many allocations to list (default 5)")
    p.add_argument(
        "--allow-idle", action="store_true", help="use at most B defenders instead of exactly B"
    )
    p.add_argument(
        "--curve", type=_blues_range, metavar="B0-B1", help="also print the best value for every B in B0..B1"
    )
    from hdsl.cli._common import add_output_flags

    add_output_flags(p)
    p.set_defaults(func=run)


def _groups(a: Any) -> str:
    """Groups as ``3R×4B + 2R×3B``; long allocations write repeats as ``10×(5R×8B)``."""
    return a.describe(compact=len(a.groups) > 6)


def _left_out(cells: list[tuple[int, int]], p: Any) -> str:
    """Which unmeasured cells the DP leaves out: all of them when few, else a count and the measured ones."""
    import numpy as np

    def names(cs):
        return ", ".join(f"{r}R×{b}B" for r, b in cs)

    head = f"{len(cells)} cell{'s' * (len(cells) != 1)} never measured (0 episodes) left out of the DP"
    if len(cells) <= 12:
        return f"{head}: {names(cells)}"
    measured = [(int(i) + 1, int(j) + 1) for i, j in np.argwhere(~np.isnan(p))]
    return f"{head}: {names(cells[:12])}, ...; only these were measured: {names(measured[:24])}"


def _fmt(value: float) -> str:
    return f"{value:.4f}" if value >= 1e-4 or value == 0 else f"{value:.3e}"


def run(args: argparse.Namespace, ui: Any) -> int:
    from hdsl.cli._common import EXIT_OK, EXIT_USAGE
    from hdsl.dsl.errors import UserError
    from hdsl.runtime import dp

    def fail(message: str) -> int:
        ui.error(f"hdslc dp: error: {message}")
        return EXIT_USAGE

    if args.reds < 1:
        return fail(f"--reds must be at least 1, got {args.reds}")
    if args.blues < 1:
        return fail(f"--blues must be at least 1, got {args.blues}")
    if args.top < 1:
        return fail(f"--top must be at least 1, got {args.top}")
    for flag, value in (("--k", args.k), ("--b-max", args.b_max)):
        if value is not None and value < 1:
            return fail(f"{flag} must be at least 1, got {value}")

    use_all = not args.allow_idle
    try:
        p, meta = dp.load_table(args.table)
        left_out = dp.unmeasured(p, args.k, args.b_max)
        if left_out and not ui.quiet:
            ui.error(f"hdslc dp: note: {_left_out(left_out, p)}")
        best = dp.solve(p, args.reds, args.blues, k=args.k, b_max=args.b_max, top=args.top, use_all=use_all)
        curve = None
        if args.curve is not None:
            b0, b1 = args.curve
            curve = dp.value_curve(p, args.reds, range(b0, b1 + 1), k=args.k, b_max=args.b_max, use_all=use_all)
    except dp.InfeasibleError as exc:
        too_many = use_all and args.blues > args.reds * (args.b_max or p.shape[1])
        hint = "; --allow-idle leaves the extra defenders idle" if too_many else ""
        return fail(f"no allocation: {exc}{hint}")
    except UserError as exc:  # TableError, ArgumentError (--k / --b-max beyond the table, a --top too big); a bug exits 3
        return fail(str(exc))

    if ui.json:
        out: dict[str, Any] = {
            "value": best[0].value,
            "groups": best[0].to_json()["groups"],
            "top": [a.to_json() for a in best],
            "unmeasured": [list(c) for c in left_out],
        }
        if curve is not None:
            out["curve"] = [
                {"blues": b, "value": a.value if a else None, "groups": a.to_json()["groups"] if a else None}
                for b, a in curve
            ]
        ui.emit_json(out)
        return EXIT_OK

    from rich.table import Table

    k = args.k or p.shape[0]
    b_max = args.b_max or p.shape[1]
    used = "exactly" if use_all else "at most"
    table = Table(
        title=f"{args.reds} attackers, {used} {args.blues} defenders (groups of ≤{k} reds, ≤{b_max} blues)",
        caption=f"table: {meta['path']}" + (" (smoothed counts)" if meta["smoothed"] else ""),
    )
    table.add_column("rank", justify="right")
    table.add_column("value", justify="right")
    table.add_column("groups")
    for rank, a in enumerate(best, start=1):
        table.add_row(str(rank), _fmt(a.value), _groups(a))
    ui.table(table)
    if len(best) < args.top:
        ui.info(f"only {len(best)} distinct allocation{'s exist' if len(best) != 1 else ' exists'}")
    ui.info(f"best value: {_fmt(best[0].value)}  ({_groups(best[0])}, {best[0].blues} defenders)")

    if curve is not None:
        ct = Table(title=f"best value vs defenders, {args.reds} attackers")
        ct.add_column("blues", justify="right")
        ct.add_column("value", justify="right")
        ct.add_column("gain", justify="right")
        ct.add_column("groups")
        prev = None
        for b, a in curve:
            if a is None:
                ct.add_row(str(b), "-", "", "infeasible")
                prev = None
                continue
            gain = f"{a.value - prev:+.4f}" if prev is not None else ""
            ct.add_row(str(b), _fmt(a.value), gain, _groups(a))
            prev = a.value
        ui.table(ct)
    return EXIT_OK
