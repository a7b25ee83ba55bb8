"""Random teams for the benchmarks, drawn in NumPy so that nothing compiles: bench/sim.py,
bench/paper_oo.py, bench/ab_sim.py and bench/device_agreement.py all time the same chromosomes.
Imports hdsl.runtime.chromosome only (inside the functions, so a benchmark that sets up JAX's
devices first still can)."""

from __future__ import annotations

import numpy as np


def random_chromosomes(table, n_reds: int, n_blues: int, n: int, seed: int, n_warehouses: int):
    """n random chromosomes over the whole table (every gene uniform, as
    chromosome.random_population draws them, from NumPy so nothing compiles)."""
    from hdsl.runtime import chromosome as C

    rng = np.random.default_rng(seed)
    return C.Chromosome(
        hid=rng.integers(0, len(table.names), (n, n_blues)).astype(np.int32),
        warehouse=rng.integers(0, n_warehouses, (n, n_blues)).astype(np.int32),
        igenes=rng.integers(0, C.INT_GENE_SPAN, (n, n_blues, table.n_int)).astype(np.int32),
        fgenes=rng.random((n, n_blues, table.n_float), dtype=np.float32),
        squad=np.zeros((n, n_blues), np.int32), group_sizes=np.full((n, 1), n_reds, np.int32), n_reds=n_reds)


def per_episode(pop, n_episodes: int):
    """Chromosome of each of n_episodes episodes: episode e runs member e mod P."""
    from hdsl.runtime import chromosome as C

    p = pop.hid.shape[0]
    idx = np.arange(n_episodes) % p
    return C.Chromosome(*(np.asarray(getattr(pop, f))[idx] for f in
                          ("hid", "warehouse", "igenes", "fgenes", "squad", "group_sizes")), n_reds=pop.n_reds)


def take(pop, i):
    from hdsl.runtime import chromosome as C

    return C.Chromosome(*(np.asarray(getattr(pop, f))[i] for f in
                          ("hid", "warehouse", "igenes", "fgenes", "squad", "group_sizes")), n_reds=pop.n_reds)
