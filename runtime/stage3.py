"""Stage 3: full chromosomes assembled from the DP's allocations.

For each allocation (groups (r, b) of the scenario's reds and blues), every group takes a
sub-chromosome of its cell's library, drawn with probability proportional to its estimate w,
and the groups are concatenated into one team (squad = group index, group sizes = the
allocation's reds). Round 0 of a scenario is Stage 3; Stage 4's fresh samples are the same
draw from the refined w.

A chromosome travels as NumPy arrays (one team, `FIELDS`) with `used`, the library member each
group took ((r, b, j); j = -1 for a group that is no library member), wrapped in a `Member`
that also says how it was made. Imports: runtime/dp.py (the Allocation), runtime/chromosome.py.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from hdsl.runtime import dp
from hdsl.runtime.chromosome import FIELDS, Chromosome


class Member(NamedTuple):
    """One chromosome of a round: its arrays, the library members it used, and its kind
    ("fresh" from assembly, "elite" carried over, or what a Stage 4 proposal made of it)."""

    arrays: dict
    used: list
    kind: str = "fresh"


def assemble(rng: np.random.Generator, allocation: dp.Allocation, libs: dict, n_groups_max: int, mode: str,
             fixed: dict[int, int] | None = None):
    """One full chromosome (as NumPy arrays) and the library members it used.

    mode "sub": a whole sub-chromosome per group, chosen with probability
    proportional to w; mode "gene": every agent gene of a group drawn from its
    own independently chosen member (the paper's failing ablation). `fixed`
    maps a group index to the member it must use (mode "sub")."""
    hid, wh, ig, fg, squad, used = [], [], [], [], [], []
    for gi, (r, b) in enumerate(allocation.groups):
        lib = libs[(r, b)]
        prob = lib.w / lib.w.sum()
        if mode == "sub":
            j = fixed[gi] if fixed and gi in fixed else int(rng.choice(len(prob), p=prob))
            rows = [j] * b
            used.append((r, b, j))
        else:
            rows = [int(x) for x in rng.choice(len(prob), size=b, p=prob)]
            used.extend((r, b, j) for j in sorted(set(rows)))
        for slot, j in enumerate(rows):
            hid.append(lib.hid[j, slot])
            wh.append(lib.warehouse[j, slot])
            ig.append(lib.igenes[j, slot])
            fg.append(lib.fgenes[j, slot])
            squad.append(gi)
    sizes = [r for r, _ in allocation.groups] + [0] * (n_groups_max - len(allocation.groups))
    arrays = {"hid": np.array(hid, np.int32), "warehouse": np.array(wh, np.int32), "igenes": np.array(ig, np.int32),
              "fgenes": np.array(fg, np.float32), "squad": np.array(squad, np.int32), "group_sizes": np.array(sizes, np.int32)}
    return arrays, used


def assemble_population(rng: np.random.Generator, allocations: list[dp.Allocation], libs: dict, n: int,
                        n_groups_max: int, mode: str) -> list[Member]:
    """n fresh chromosomes, the i-th from allocation i mod M."""
    return [Member(*assemble(rng, allocations[i % len(allocations)], libs, n_groups_max, mode)) for i in range(n)]


def stack_arrays(items: list[dict], n_reds: int) -> Chromosome:
    """A population (JAX arrays) of same-shaped chromosomes given as NumPy arrays."""
    return Chromosome(*(jnp.asarray(np.stack([it[f] for it in items])) for f in FIELDS), n_reds=n_reds)


def signature(arrays: dict) -> bytes:
    """The bytes that tell two chromosomes apart (the pool's key)."""
    return b"".join(np.asarray(arrays[f]).tobytes() for f in FIELDS)
