"""A blue team's chromosome, and the rule that hands the reds to its sub-teams.

A chromosome C = (g_1 .. g_N) gives every blue agent i a gene
g_i = (heuristic H_i, warehouse W_i, parameters P_i) -- here `hid[i]`,
`warehouse[i]`, and the parameter genes `igenes[i]` / `fgenes[i]` (the table
maps each gene into the parameter's declared range: a float gene u in [0, 1]
linearly, an int gene g by g mod (hi - lo + 1)).

A full chromosome also carries its allocation (the team's hierarchy: sub-teams, each given a group of reds):
`squad[i]` is the sub-team of blue i, and `group_sizes[s]` is how many reds
sub-team s is given (they sum to the number of reds R). A Stage 1 chromosome is
one sub-team holding all the reds: squad = 0, group_sizes = [R].

The allocation rule (applied once, at launch)
----------------------------------------------
Sort the reds by their bearing from the target, measured counterclockwise from
the +x axis in [0, 2π) (ties broken by red index); cut the sorted list into
contiguous runs of lengths group_sizes[0], group_sizes[1], ... in sub-team order:
sub-team 0 gets the first run (the reds nearest bearing 0 going counterclockwise),
sub-team 1 the next, and so on. So every sub-team faces one angular sector of the
attack. Empty groups (size 0) get no red. A red's slot is its position within its
run. If the sizes sum to less than R, the simulator treats the reds beyond
the sum as absent (dead from launch): padding, so teams of several sizes share
one compiled shape; blues with squad -1 are absent likewise.

Shapes: one chromosome has arrays (N,), (N, n_int), (N, n_float), (G,); a batch
(population) of them has a leading axis (P, ...). `n_reds` is static metadata
(part of the pytree structure), so every chromosome of a batch has the same R.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

# Integer genes are drawn from [0, INT_GENE_SPAN): lcm(1..16), so g mod n is exactly
# uniform for every integer parameter range of up to 16 values (and nearly so beyond).
INT_GENE_SPAN = 720720


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Chromosome:
    """One blue team (or, with a leading axis, a population of them)."""

    hid: jax.Array  # (N,) int32: each blue's heuristic, an index into the blue table
    warehouse: jax.Array  # (N,) int32: spawn gene; the blue launches at warehouses[g mod W]
    igenes: jax.Array  # (N, n_int) int32: integer parameter genes, >= 0
    fgenes: jax.Array  # (N, n_float) float32: float parameter genes, in [0, 1]
    squad: jax.Array  # (N,) int32: each blue's sub-team, in [0, G)
    group_sizes: jax.Array  # (G,) int32: reds allocated to each sub-team; sums to n_reds
    n_reds: int = field(metadata=dict(static=True))  # R, static

    @property
    def n_blues(self) -> int:
        return self.hid.shape[-1]

    @property
    def n_groups(self) -> int:
        return self.group_sizes.shape[-1]

    @property
    def batch_shape(self) -> tuple[int, ...]:
        """() for one chromosome, (P,) for a population."""
        return self.hid.shape[:-1]


def make_chromosome(hid, warehouse, igenes, fgenes, *, n_reds: int, squad=None, group_sizes=None) -> Chromosome:
    """A chromosome from array-likes, with dtypes fixed (int32 / float32).

    squad defaults to one sub-team (all zeros) and group_sizes to [n_reds]."""
    hid = jnp.asarray(hid, jnp.int32)
    n = hid.shape[-1]
    squad = jnp.zeros(hid.shape, jnp.int32) if squad is None else jnp.asarray(squad, jnp.int32)
    if group_sizes is None:
        group_sizes = jnp.full(hid.shape[:-1] + (1,), n_reds, jnp.int32)
    igenes = jnp.asarray(igenes, jnp.int32).reshape(hid.shape[:-1] + (n, -1))
    fgenes = jnp.asarray(fgenes, jnp.float32).reshape(hid.shape[:-1] + (n, -1))
    return Chromosome(
        hid=hid, warehouse=jnp.asarray(warehouse, jnp.int32), igenes=igenes, fgenes=fgenes,
        squad=squad, group_sizes=jnp.asarray(group_sizes, jnp.int32), n_reds=int(n_reds),
    )


def random_population(key: jax.Array, size: int, n_blues: int, n_reds: int, n_heuristics: int,
                      n_int: int, n_float: int, n_warehouses: int, *, squad=None, group_sizes=None) -> Chromosome:
    """`size` uniformly random chromosomes on a leading (P,) axis.

    Every gene is independent: hid ~ U{0..n_heuristics-1}, warehouse ~
    U{0..n_warehouses-1}, igenes ~ U{0..INT_GENE_SPAN-1}, fgenes ~ U[0, 1). The
    allocation is not random: every member gets `squad` (default: all blues in
    sub-team 0) and `group_sizes` (default: [n_reds], one group of all reds)."""
    k_h, k_w, k_i, k_f = jax.random.split(key, 4)
    shape = (size, n_blues)
    hid = jax.random.randint(k_h, shape, 0, n_heuristics, jnp.int32)
    warehouse = jax.random.randint(k_w, shape, 0, n_warehouses, jnp.int32)
    igenes = jax.random.randint(k_i, shape + (n_int,), 0, INT_GENE_SPAN, jnp.int32)
    fgenes = jax.random.uniform(k_f, shape + (n_float,), jnp.float32)
    squad = jnp.zeros((n_blues,), jnp.int32) if squad is None else jnp.asarray(squad, jnp.int32)
    sizes = jnp.array([n_reds], jnp.int32) if group_sizes is None else jnp.asarray(group_sizes, jnp.int32)
    return Chromosome(hid, warehouse, igenes, fgenes, jnp.broadcast_to(squad, shape),
                      jnp.broadcast_to(sizes, (size,) + sizes.shape), int(n_reds))


def random_chromosome(key: jax.Array, n_blues: int, n_reds: int, n_heuristics: int, n_int: int, n_float: int,
                      n_warehouses: int, *, squad=None, group_sizes=None) -> Chromosome:
    """One uniformly random chromosome (member 0 of `random_population(key, 1, ...)`)."""
    pop = random_population(key, 1, n_blues, n_reds, n_heuristics, n_int, n_float, n_warehouses,
                            squad=squad, group_sizes=group_sizes)
    return take(pop, 0)


def default_genes(table, hid: int) -> tuple[np.ndarray, np.ndarray]:
    """(igenes (n_int,), fgenes (n_float,)) that make program `hid` of `table` run
    with its declared parameter defaults.

    Uses the table's `params[hid]` (a sequence of specs with type, lo, hi, default,
    in slot order: int params fill the int slots, float params the float slots),
    when the table has it; otherwise, and in unused slots, int genes 0 and float
    genes 0.5."""
    ig = np.zeros(table.n_int, np.int32)
    fg = np.full(table.n_float, 0.5, np.float32)
    specs = getattr(table, "params", None)
    if specs is None:
        return ig, fg
    ni = nf = 0
    for spec in specs[hid]:
        if spec.type == "int":
            ig[ni] = int(spec.default) - int(spec.lo)  # lo + g mod (hi - lo + 1) = default
            ni += 1
        else:
            span = float(spec.hi) - float(spec.lo)
            fg[nf] = (float(spec.default) - float(spec.lo)) / span if span > 0 else 0.0
            nf += 1
    return ig, fg


def homogeneous_team(table, hid: int, n_blues: int, n_reds: int, n_warehouses: int) -> Chromosome:
    """Every blue runs program `hid` with its default parameters; blue i launches at
    warehouse i mod n_warehouses; one sub-team holding all the reds."""
    ig, fg = default_genes(table, hid)
    return make_chromosome(np.full(n_blues, hid), np.arange(n_blues) % n_warehouses,
                           np.broadcast_to(ig, (n_blues, ig.size)), np.broadcast_to(fg, (n_blues, fg.size)),
                           n_reds=n_reds)


# ---------------------------------------------------------------- batches

# The array fields of a Chromosome, in constructor order (what checkpoints and the pipeline store).
FIELDS = ("hid", "warehouse", "igenes", "fgenes", "squad", "group_sizes")


def stack(chromosomes: Sequence[Chromosome]) -> Chromosome:
    """Chromosomes of one shape stacked into a population with a leading (P,) axis."""
    if not chromosomes:
        raise ValueError("stack: no chromosomes")
    reds = {c.n_reds for c in chromosomes}
    if len(reds) != 1:
        raise ValueError(f"stack: chromosomes face different numbers of reds: {sorted(reds)}")
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *chromosomes)


def take(population: Chromosome, index) -> Chromosome:
    """Member(s) `index` of a population (an int drops the axis; an array keeps it)."""
    return jax.tree_util.tree_map(lambda x: x[index], population)


def population_size(population: Chromosome) -> int:
    shape = population.batch_shape
    if len(shape) != 1:
        raise ValueError(f"expected a population with one leading axis, got batch shape {shape}")
    return shape[0]


def concat(parts: Sequence[Chromosome]) -> Chromosome:
    """Sub-team chromosomes joined into one full team (Stage 3 assembly).

    Blues are concatenated in order; part j's sub-teams are renumbered after those
    of parts 0..j-1, and the group sizes are concatenated, so part j's blues face
    the reds allocated to part j's groups."""
    if not parts:
        raise ValueError("concat: no chromosomes")
    reds = {p.batch_shape for p in parts}
    if len(reds) != 1:
        raise ValueError(f"concat: parts have different batch shapes: {sorted(reds)}")
    squads, offset = [], 0
    for p in parts:
        squads.append(p.squad + offset)
        offset += p.n_groups
    agents = lambda xs: jnp.concatenate(xs, axis=-1)  # noqa: E731  (..., N) arrays
    genes = lambda xs: jnp.concatenate(xs, axis=-2)  # noqa: E731  (..., N, n) arrays
    return Chromosome(
        hid=agents([p.hid for p in parts]),
        warehouse=agents([p.warehouse for p in parts]),
        igenes=genes([p.igenes for p in parts]),
        fgenes=genes([p.fgenes for p in parts]),
        squad=agents(squads),
        group_sizes=agents([p.group_sizes for p in parts]),
        n_reds=sum(p.n_reds for p in parts),
    )


def validate(chromosome: Chromosome, *, n_heuristics: int | None = None, n_int: int | None = None,
             n_float: int | None = None) -> None:
    """Raise ValueError if a (concrete) chromosome or population is malformed.

    Checks shapes and dtypes, squads in [0, G), group sizes >= 0 summing to n_reds,
    heuristic indices in range, and gene widths matching the table's."""
    c = jax.tree_util.tree_map(np.asarray, chromosome)
    b = c.hid.shape[:-1]
    n = c.hid.shape[-1]
    g = c.group_sizes.shape[-1]
    expect = {"warehouse": b + (n,), "squad": b + (n,), "group_sizes": b + (g,)}
    for name, shape in expect.items():
        if getattr(c, name).shape != shape:
            raise ValueError(f"chromosome.{name}: shape {getattr(c, name).shape}, expected {shape}")
    for name in ("igenes", "fgenes"):
        arr = getattr(c, name)
        if arr.ndim != len(b) + 2 or arr.shape[:-1] != b + (n,):
            raise ValueError(f"chromosome.{name}: shape {arr.shape}, expected {b + (n, '*')}")
    for name, want in (("hid", np.int32), ("warehouse", np.int32), ("igenes", np.int32),
                       ("fgenes", np.float32), ("squad", np.int32), ("group_sizes", np.int32)):
        if getattr(c, name).dtype != want:
            raise ValueError(f"chromosome.{name}: dtype {getattr(c, name).dtype}, expected {np.dtype(want)}")
    if n_int is not None and c.igenes.shape[-1] != n_int:
        raise ValueError(f"chromosome.igenes: {c.igenes.shape[-1]} int genes per blue, the table needs {n_int}")
    if n_float is not None and c.fgenes.shape[-1] != n_float:
        raise ValueError(f"chromosome.fgenes: {c.fgenes.shape[-1]} float genes per blue, the table needs {n_float}")
    if n_heuristics is not None and ((c.hid < 0) | (c.hid >= n_heuristics)).any():
        raise ValueError(f"chromosome.hid: heuristic index outside 0..{n_heuristics - 1}")
    if ((c.squad < 0) | (c.squad >= g)).any():
        raise ValueError(f"chromosome.squad: sub-team outside 0..{g - 1}")
    if (c.group_sizes < 0).any():
        raise ValueError("chromosome.group_sizes: negative group size")
    if (c.group_sizes.sum(axis=-1) != c.n_reds).any():
        raise ValueError(f"chromosome.group_sizes: must sum to n_reds = {c.n_reds}")
    if (c.igenes < 0).any():
        raise ValueError("chromosome.igenes: negative integer gene")


# ---------------------------------------------------------------- allocation


def squad_slots(squad: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(slot, size), both (N,) int32: each blue's index within its sub-team (in blue
    order) and the size of its sub-team."""
    n = squad.shape[-1]
    same = squad[:, None] == squad[None, :]  # (N, N)
    before = jnp.arange(n)[None, :] < jnp.arange(n)[:, None]  # [i, j]: j < i
    slot = jnp.sum(same & before, axis=1).astype(jnp.int32)
    size = jnp.sum(same, axis=1).astype(jnp.int32)
    return slot, size


def assign_red_groups(bearing: jax.Array, group_sizes: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """THE allocation rule: reds sorted by bearing, cut into runs of group_sizes.

    bearing: (R,) float, each red's bearing from the target in [0, 2π).
    group_sizes: (G,) int32. Returns (group, slot, size), each (R,) int32: the
    red's sub-team, its position within that sub-team's run, and the run's size.
    Ties in bearing go by red index (a stable sort). Branch-free and O(R^2 + R G)."""
    r = bearing.shape[-1]
    idx = jnp.arange(r)
    # Stable rank in ascending bearing, without a sort: count who comes first.
    first = (bearing[None, :] < bearing[:, None]) | ((bearing[None, :] == bearing[:, None]) & (idx[None, :] < idx[:, None]))
    rank = jnp.sum(first, axis=1).astype(jnp.int32)  # (R,)
    sizes = jnp.maximum(group_sizes.astype(jnp.int32), 0)
    ends = jnp.cumsum(sizes)  # (G,): run s covers ranks [ends[s] - sizes[s], ends[s])
    g = sizes.shape[-1]
    group = jnp.minimum(jnp.sum(rank[:, None] >= ends[None, :], axis=1), g - 1).astype(jnp.int32)
    start = (ends - sizes)[group]
    slot = (rank - start).astype(jnp.int32)
    size = jnp.sum(group[:, None] == group[None, :], axis=1).astype(jnp.int32)
    return group, slot, size
