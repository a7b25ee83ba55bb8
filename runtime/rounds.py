"""pipeline/R*_B*/rounds.npz: the checkpoint of a scenario's Stage 3-4 rounds, written after every
round, so a killed run resumes at the next round with the same pool, estimates and log.
Imports: runtime/stage4.py (the state it stores), runtime/stage3.py's signature, runtime/storage.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hdsl.runtime.chromosome import FIELDS
from hdsl.runtime.stage3 import signature
from hdsl.runtime.stage4 import Candidate, Stage4State
from hdsl.runtime.storage import StorageError, read_arrays, write_arrays

COUNTS = ("wins", "episodes", "first_round", "wins0", "episodes0")  # a Candidate's evidence, one array each


def load_rounds(path: Path, digest: str, state: Stage4State) -> Stage4State:
    """`state` (a scenario's fresh libraries, no round played) advanced to the rounds `path` holds, if it exists."""
    if not path.exists():
        return state
    arrays, meta = read_arrays(path)
    if meta.get("config") != digest:
        raise StorageError(f"{path}: made with another config; delete it or use another --out")
    try:
        for key, vals in meta["estimates"].items():
            r, b = (int(x) for x in key.split("x"))
            for f in ("w", "n", "s"):
                getattr(state.libs[(r, b)], f)[:] = np.asarray(vals[f], float)
        for i in range(arrays["hid"].shape[0] if "hid" in arrays else 0):
            a = {f: arrays[f][i] for f in FIELDS}
            state.pool[signature(a)] = Candidate(a, [tuple(u) for u in meta["used"][i]], *(int(arrays[f][i]) for f in COUNTS))
        state.log[:] = list(meta["log"])
        state.rounds_done = int(meta["rounds_done"])
        return state
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise StorageError(f"{path}: corrupt round checkpoint ({exc}); delete it to redo the rounds") from None


def save_rounds(path: Path, state: Stage4State, digest: str) -> None:
    cands = list(state.pool.values())
    arrays = {f: np.stack([c.arrays[f] for c in cands]) for f in FIELDS}
    for f in COUNTS:
        arrays[f] = np.array([getattr(c, f) for c in cands], np.int64)
    meta = {"config": digest, "rounds_done": state.rounds_done, "log": state.log,
            "used": [[list(u) for u in c.used] for c in cands],
            "estimates": {f"{r}x{b}": {"w": lib.w.tolist(), "n": lib.n.tolist(), "s": lib.s.tolist()}
                          for (r, b), lib in state.libs.items()}}
    write_arrays(path, arrays, meta)
