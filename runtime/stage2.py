"""Stage 2 as each large scenario runs it: the table the exact DP (runtime/dp.py) reads, and the
best M allocations of the scenario's reds and blues into groups of Stage 1 cells.

Round 0 (Stage 3) and, with `pipeline.dp_input = "heldout"` (the paper), every Stage 4 round
allocate on Stage 1's held-out P(r, b), restricted to the cells that have a library. With
`"refined"`, Stage 4's rounds allocate on each cell's best refined estimate instead (a cell none
of whose members has full-scenario evidence keeps its held-out value).
Imports: runtime/dp.py and NumPy.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from hdsl.runtime import dp


def cell_table(libs: dict, k: int, b_max: int, base: np.ndarray | None = None) -> np.ndarray:
    """P(r, b) from the libraries' current estimates: each cell's best w. With
    `base`, a cell none of whose members has full-scenario evidence keeps base's value.
    A cell with no library is NaN: the DP leaves it out."""
    p = np.full((k, b_max), np.nan)
    for (r, b), lib in libs.items():
        if r <= k and b <= b_max:
            tried = lib.n > 0
            if base is not None and not tried.any():
                p[r - 1, b - 1] = base[r - 1, b - 1]
            else:
                p[r - 1, b - 1] = float(lib.w.max())
    return p


@dataclass(frozen=True)
class Allocator:
    """One scenario's Stage 2: `p` is the held-out table cut to the groups the DP may use
    (at most k reds, cells with a library), `refined` whether later rounds read the refined table."""

    p: np.ndarray  # (k_max, b_max)
    reds: int
    blues: int
    top: int
    refined: bool

    @classmethod
    def for_scenario(cls, p_heldout: np.ndarray, libs: dict, k: int, reds: int, blues: int, top: int,
                     dp_input: str) -> "Allocator":
        k_max = min(k, max(r for r, _ in libs))
        b_max = max(b for _, b in libs)
        p = np.full((k_max, b_max), np.nan)  # a cell with no library (not measured): left out of the DP
        rows, cols = min(k_max, p_heldout.shape[0]), min(b_max, p_heldout.shape[1])
        p[:rows, :cols] = p_heldout[:rows, :cols]
        p = dp.mask_unmeasured(p, [[(r, b) in libs for b in range(1, b_max + 1)] for r in range(1, k_max + 1)])
        return cls(p, reds, blues, top, dp_input == "refined")

    def solve(self, p: np.ndarray) -> list[dp.Allocation]:
        k_max, b_max = self.p.shape
        return dp.solve(p, self.reds, self.blues, k=k_max, b_max=b_max, top=self.top)

    @cached_property
    def heldout(self) -> list[dp.Allocation]:
        """The best allocations on the held-out table (solved once)."""
        return self.solve(self.p)

    def allocations(self, rnd: int, libs: dict) -> list[dp.Allocation]:
        """Round `rnd`'s allocations: the held-out ones, unless the refined table is asked for and Stage 4 has begun."""
        if rnd > 0 and self.refined:
            return self.solve(cell_table(libs, *self.p.shape, base=self.p))
        return self.heldout
