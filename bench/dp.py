"""Benchmark Stage 2: the exact DP at R=100 attackers, B=150 defenders, k=5, b_max=8.

    python bench/dp.py          # a short summary, then the JSON line
    python bench/dp.py --json   # the JSON line only

Times ``solve`` (best of several runs) for the single best allocation and for
the 10 best, on a seeded random table that is monotone like a real Stage 1
table (more defenders help, more attackers hurt), and sets the DP's
inner-loop transition count against the paper's O(R^3 B^3) bound.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

try:
    from hdsl.runtime import dp
except ImportError:  # not installed: load runtime/dp.py straight from the checkout
    import importlib.util

    _spec = importlib.util.spec_from_file_location("hdsl_dp", Path(__file__).resolve().parents[1] / "runtime" / "dp.py")
    dp = importlib.util.module_from_spec(_spec)
    sys.modules["hdsl_dp"] = dp
    _spec.loader.exec_module(dp)

REDS, BLUES, K, B_MAX = 100, 150, 5, 8


def monotone_table(k: int, b_max: int, seed: int = 0) -> np.ndarray:
    """A random win-rate table, non-decreasing in blues and non-increasing in reds, in (0, 1)."""
    rng = np.random.default_rng(seed)
    r = np.arange(1, k + 1)[:, None]
    b = np.arange(1, b_max + 1)[None, :]
    logits = 1.2 * (b - 1.3 * r) + rng.normal(0.0, 0.5, (k, b_max))
    p = 1.0 / (1.0 + np.exp(-logits))
    p = np.maximum.accumulate(p, axis=1)  # more blues never hurt
    p = np.minimum.accumulate(p, axis=0)  # more reds never help
    return np.clip(p, 0.01, 0.99)


def best_time(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    ap.add_argument("--repeats", type=int, default=5, help="runs per timing; the best is kept (default 5)")
    args = ap.parse_args(argv)

    p = monotone_table(K, B_MAX)
    top1 = dp.solve(p, REDS, BLUES, k=K, b_max=B_MAX, top=1)
    top10 = dp.solve(p, REDS, BLUES, k=K, b_max=B_MAX, top=10)
    assert top10[0].value == top1[0].value and len(top10) == 10
    assert abs(dp.validate(p, top1[0]) - top1[0].value) <= 1e-12 * max(top1[0].value, 1e-300)

    seconds = best_time(lambda: dp.solve(p, REDS, BLUES, k=K, b_max=B_MAX, top=1), args.repeats)
    seconds_top10 = best_time(lambda: dp.solve(p, REDS, BLUES, k=K, b_max=B_MAX, top=10), args.repeats)
    ops = dp.operation_count(REDS, BLUES, K, B_MAX)
    bound = dp.paper_bound(REDS, BLUES)
    result = {
        "reds": REDS,
        "blues": BLUES,
        "k": K,
        "b_max": B_MAX,
        "seconds": round(seconds, 6),
        "seconds_top10": round(seconds_top10, 6),
        "operations": ops,
        "paper_bound_ops": bound,
        "ratio": bound / ops,
    }
    if not args.json:
        print(f"best allocation of {REDS} attackers to {BLUES} defenders: value {top1[0].value:.3e}")
        print(f"  {top1[0].describe(compact=True)}")
        print(f"top-1 {seconds * 1e3:.1f} ms, top-10 {seconds_top10 * 1e3:.1f} ms (best of {args.repeats})")
        print(f"{ops:,} transitions vs the paper's R^3 B^3 = {bound:,} ({bound / ops:,.0f}x fewer)")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
