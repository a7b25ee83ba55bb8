"""05 — Stage 2: split a large attack among defender sub-teams with the exact DP.

Given a win-rate table P(r, b) (rows: 1..5 attackers, columns: 1..8
defenders; here a made-up but plausible one, written to OUT_DIR/ptable.json
the way Stage 1 writes it), ``hdsl.allocate`` (what ``hdslc dp`` runs) finds
the splits of R attackers into groups of at most k, each with its own
defenders, that maximise the product of the groups' win rates. Prints the best
allocations of 10 attackers to 13 defenders, and the best value for every
defender count from 8 to 20. NumPy only: no simulation.

    python examples/05_dp_allocation.py [OUT_DIR]
"""

from __future__ import annotations

import json
import math

import hdsl
from _common import out_dir


def made_up_table() -> list[list[float]]:
    """P(r, b) rising with b, falling with r: 1 - exp(-1.1 b / r) with a ceiling."""
    return [[round(min(0.97, 1 - math.exp(-1.1 * b / r)), 4) for b in range(1, 9)] for r in range(1, 6)]


def main() -> None:
    out = out_dir("05")
    path = out / "ptable.json"
    path.write_text(json.dumps({"p": made_up_table()}), encoding="utf-8")
    p = hdsl.load_ptable(path)
    print(f"P(r, b) from {path}: {p.shape[0]} attacker rows x {p.shape[1]} defender columns")
    for rank, a in enumerate(hdsl.allocate(p, reds=10, blues=13, k=5, top=4), start=1):
        print(f"  {rank}. {a.value:.4f}  {a.describe()}")
    print("best value for B defenders against 10 attackers:")
    for blues in range(8, 21, 2):
        try:
            best = hdsl.allocate(p, reds=10, blues=blues, k=5)[0]
        except hdsl.UserError as exc:  # InfeasibleError: too few defenders for the groups
            print(f"  B={blues:2d}: infeasible ({exc})")
            continue
        print(f"  B={blues:2d}: {best.value:.4f}  {best.describe()}")


if __name__ == "__main__":
    main()
