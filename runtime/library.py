"""Stage 1's products as Stages 2-4 read them: each cell's library (library.npz) and the held-out
P(r, b) table (ptable.json).

A `Library` holds one cell's sub-chromosomes with their Stage 1 estimates w1 and, once Stage 4
refines them, their current estimates w and the full-scenario evidence (n, s) behind w.
Imports: runtime/storage.py, runtime/dp.py (an unmeasured cell is left out), and runtime/stage1.py for the smoothing
that turns wins into w1.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hdsl.runtime import dp
from hdsl.runtime.stage1 import smoothed
from hdsl.runtime.storage import StorageError, read_arrays, read_json


@dataclass
class Library:
    """One cell's library: sub-chromosomes, their Stage 1 estimates and their full-scenario evidence."""

    reds: int
    blues: int
    hid: np.ndarray  # (L, b)
    warehouse: np.ndarray  # (L, b)
    igenes: np.ndarray  # (L, b, n_int)
    fgenes: np.ndarray  # (L, b, n_float)
    prior: np.ndarray  # (L,) Stage 1 estimate w1: smoothed win rate on Stage 1's re-evaluation set
    w: np.ndarray = field(default=None)  # (L,) current estimate (the sampling weight)
    n: np.ndarray = field(default=None)  # (L,) full-scenario evidence behind w (pipeline.count units)
    s: np.ndarray = field(default=None)  # (L,) credited wins in those units: w_obs = s / n

    def __post_init__(self):
        self.prior = np.asarray(self.prior, float)
        self.w = self.prior.copy() if self.w is None else np.asarray(self.w, float)
        self.n = np.zeros_like(self.prior) if self.n is None else np.asarray(self.n, float)
        self.s = np.zeros_like(self.prior) if self.s is None else np.asarray(self.s, float)

    def fresh(self) -> "Library":
        """A copy with no full-scenario evidence (each scenario refines its own copy)."""
        return Library(self.reds, self.blues, self.hid, self.warehouse, self.igenes, self.fgenes, self.prior.copy())


def load_libraries(stage1_dir: Path, table_hash: str) -> dict[tuple[int, int], Library]:
    libs = {}
    for cell in sorted(Path(stage1_dir).glob("cell_r*b*")):
        f = cell / "library.npz"
        if not f.exists():
            continue
        arrays, meta = read_arrays(f)
        if meta.get("table") != table_hash:
            raise StorageError(f"{f}: made with another heuristic table")
        r, b = int(meta["reds"]), int(meta["blues"])
        libs[(r, b)] = Library(r, b, arrays["lib_hid"], arrays["lib_warehouse"], arrays["lib_igenes"], arrays["lib_fgenes"],
                               smoothed(arrays["wins"], arrays["episodes"]))
    return libs


def load_ptable(stage1_dir: Path) -> np.ndarray:
    """Stage 1's held-out P(r, b) (rows reds 1.., columns blues 1..; a cell not evolved: NaN, left out of the DP)."""
    f = Path(stage1_dir) / "ptable.json"
    table = read_json(f)
    try:
        p = np.asarray(table["p"], float)
        n = np.asarray(table["episodes"], float)
    except (KeyError, TypeError, ValueError):
        raise StorageError(f"{f}: not a P(r, b) table") from None
    if p.ndim != 2 or p.shape != n.shape:
        raise StorageError(f"{f}: not a P(r, b) table")
    return dp.mask_unmeasured(p, n > 0)
