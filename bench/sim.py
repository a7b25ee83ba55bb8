"""Simulator benchmark: useful agent-steps per second of four simulators of the same
engagement model, side by side in one run.

    python bench/sim.py                              # the matrix 5x8, 10x15, 30x45 at 1,024 and 8,192 episodes
    python bench/sim.py --scenario 10x15 --episodes 8192 [--json]
    python bench/sim.py --quick                      # a small matrix (2x3 and 5x8 at 256 episodes)
    python bench/sim.py --breakdown --scenario 10x15 # + XLA cost of each heuristic alone

A scenario RxB is R reds (the sinusoid attacker) against B blues (random
chromosomes over the heuristic table, one sub-team). The simulators:

  oo           bench/paper_oo.py: the paper-style baseline, hand-written object-
               oriented Python, one episode at a time, a class per heuristic
               (BlueHeuristicAbstract subclasses) whose get_action(agent, obs)
               runs per agent per step. Its rate does not depend on the batch, so
               it is timed on a few episodes (a time budget per scenario,
               --oo-seconds) and the same measurement serves every batch size.
  oo_interpreted  bench/oo_sim.py: the same object-oriented loop with each
               heuristic run by the reference interpreter (the differential
               tests' oracle), timed the same way.
  numpy        bench/numpy_sim.py: vectorised NumPy over (episodes, agents), the
               11 heuristics written by hand, agents grouped by heuristic, in a
               process pinned to one core (os.sched_setaffinity).
  numpy_all_cores  the same on every core: one process per core
               (multiprocessing, spawned and warmed up before the clock starts),
               the episodes split evenly between them; rate = all their
               agent-steps / the wall-clock of the whole batch.
  hdsl         runtime.sim.evaluate_population with the compiled table of all 11
               shipped heuristics, random chromosomes: the pool's batch-last step
               with the grouped dispatch (each program run only on the agents
               whose hid names it; prelude._dispatch_grouped); compiled ahead of
               time (lower().compile(), reported as compile_s), run once
               untimed (the first run's allocations), then timed. It
               runs on every local device: one JAX CPU device per core
               (runtime/devices.py; --cpu-devices N to choose), the work list
               cut into one part per device, as the product runs it.
  hdsl_1dev    the same on ONE core, for comparison with numpy: in the same kind
               of pinned process, with one JAX CPU device. (Unpinned, a
               one-device process is not one core: XLA's thunk executor runs
               independent parts of the program on a second thread, and the
               two contend; measured at 10x15, 8,192 episodes: 4.8-6.0 M
               agent-steps/s using ~1.5 cores, against 7.5 M pinned.)
  hdsl_single  the same as hdsl with a table of ONE heuristic
               (predictive_interception): what the full table costs against a
               single-heuristic run.
  hdsl_floor   the same with a table of the cheapest heuristic alone (straight:
               one move along the launch heading, no set, no reduction): what
               a step costs apart from the blue heuristics (the reds' program,
               controller, dynamics, collisions, the pool). No table runs
               faster than this, so floor_vs_oo = hdsl_floor / oo bounds what
               ratio_vs_oo could reach by making the heuristics cheaper.

Definition (printed with the results): agent_steps = (reds + blues) x steps of
each episode until it ends, summed over the episodes timed (finished episodes
no longer count; agents that died inside a running episode still do); the rate
is agent_steps / wall-clock seconds. Every simulator runs its own episodes;
their mean lengths and win rates are printed and agree within sampling noise
(hdsl's 64 teams share their episodes, common random numbers, so its numbers
rest on fewer distinct launches than numpy's independent episodes).

Ratios: ratio_vs_oo = hdsl / oo, ratio_vs_numpy = hdsl / numpy_all_cores (all
cores on both sides), ratio_vs_numpy_per_core = hdsl_1dev / numpy (one core on
both sides). NumPy fairly: where OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE are set
on this machine (see the environment notes), unset both in the benchmark's
command only (`env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python bench/sim.py
...`); the JSON records them.

--sweep: team sizes R = 5, 10, 20, 30, 50, 100 with B = 1.5 R (--sweep-episodes
each), hdsl on all devices with the full table and with `straight` alone (a
program that reads no set), and numpy on one core; writes the JSON and a PNG of
the cost per agent-step against team size (--out, default bench/sweep.*).

--chunk is evaluate_population's pool size over all devices (default 512, the
product's default; each device gets chunk / devices slots). The pool's tail
(slots idle but still stepped once the work list is empty, and up to block - 1
steps after each end) costs about a seventh of the slot-steps at 10x15 with
8,192 episodes on 512 slots.

Also printed: XLA's cost analysis of one vmapped simulator step (flops and
transcendentals per episode-step), the fraction of this machine's peak that
the measured hdsl rate implies (peak measured in the same run on one device: a
dense float32 matmul, and a fused elementwise multiply-add; the fraction is of
that peak times the number of devices), and the peak RSS of the process.
XLA counts a while loop's body once, so with the grouped dispatch the flops are a
lower bound and so is the implied fraction of peak.

In the default matrix, a measurement whose projected time (from the same
scenario's 1,024-episode rate) exceeds its budget is timed on fewer episodes
(--hdsl-seconds, --numpy-seconds; the rows say how many were timed, and reuse
a measurement rather than repeat it). A single --scenario/--episodes run times
every simulator except oo on the full batch unless the budgets are given.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from random_teams import per_episode, random_chromosomes, take  # noqa: E402

DEFINITION = ("agent_steps = (reds + blues) x steps of each episode until it ends, summed over the episodes "
              "timed (finished episodes no longer count; agents that died in a running episode still do); "
              "rate = agent_steps / wall-clock seconds")
SINGLE = "predictive_interception"
FLOOR = "straight"  # the cheapest shipped heuristic: hdsl_floor


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# ---------------------------------------------------------------- peak


def measure_peak() -> dict:
    """This machine's float32 peak, two ways: a dense matmul (XLA dot) and a fused
    elementwise multiply-add over arrays that fit in cache."""
    n = 1024
    a = jnp.asarray(np.random.default_rng(0).random((n, n), dtype=np.float32))
    mm = jax.jit(lambda x: x @ x)
    mm(a).block_until_ready()
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        mm(a).block_until_ready()
        best = min(best, time.perf_counter() - t0)
    matmul = 2 * n ** 3 / best / 1e9

    m, iters = 1 << 16, 2000  # 256 KB per array: in cache, so it measures arithmetic, not memory

    @jax.jit
    def fma(x):
        return jax.lax.fori_loop(0, iters, lambda i, y: y * np.float32(0.999) + np.float32(0.001), x)

    x = jnp.ones((m,), jnp.float32)
    fma(x).block_until_ready()
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        fma(x).block_until_ready()
        best = min(best, time.perf_counter() - t0)
    return {"matmul_gflops": round(matmul, 2), "fma_gflops": round(2 * m * iters / best / 1e9, 2)}


# ---------------------------------------------------------------- the simulators


def time_paper_oo(names, config, n_reds, n_blues, pop, seconds: float, seed: int) -> dict:
    import paper_oo

    chroms = [take(pop, i % pop.hid.shape[0]) for i in range(64)] * 1000
    outcomes, agent_steps, wall = paper_oo.run_episodes(chroms, config, names, seed=seed, max_seconds=seconds)
    return {"agent_steps": agent_steps, "seconds": wall, "episodes": len(outcomes),
            "partial_episode": agent_steps > sum(o["steps"] for o in outcomes) * (n_reds + n_blues),
            "rate": agent_steps / wall,
            "mean_steps": float(np.mean([o["steps"] for o in outcomes])) if outcomes else None}


def _numpy_worker_init(bench_dir):
    sys.path.insert(0, bench_dir)


def _numpy_worker(job):
    """One process's share of numpy_all_cores: (chromosomes, episodes, seed) -> (agent-step count, steps)."""
    import numpy_sim

    config, chroms, n_episodes, seed, n_agents = job
    out = numpy_sim.NumpySim(config).run(chroms, n_episodes, seed=seed)
    return int(out.steps.sum()) * n_agents, out.steps, out.win


class NumpyPool:
    """One worker process per core, spawned (JAX runs in this process: no fork) and
    warmed up before any clock starts."""

    def __init__(self, processes: int):
        import multiprocessing as mp

        self.processes = processes
        self.pool = mp.get_context("spawn").Pool(processes, initializer=_numpy_worker_init,
                                                 initargs=(str(Path(__file__).resolve().parent),))

    def run(self, config, n_reds, n_blues, pop, n_episodes: int, seed: int) -> dict:
        chroms = per_episode(pop, n_episodes)
        parts = np.array_split(np.arange(n_episodes), self.processes)
        jobs = [(config, take(chroms, idx), len(idx), seed + 7919 * w, n_reds + n_blues)
                for w, idx in enumerate(parts) if len(idx)]
        t0 = time.perf_counter()
        res = self.pool.map(_numpy_worker, jobs, chunksize=1)
        wall = time.perf_counter() - t0
        steps = np.concatenate([r[1] for r in res])
        return {"agent_steps": sum(r[0] for r in res), "seconds": wall, "episodes": n_episodes,
                "rate": sum(r[0] for r in res) / wall, "win_rate": float(np.concatenate([r[2] for r in res]).mean()),
                "mean_steps": float(steps.mean()), "processes": len(jobs)}

    def close(self):
        self.pool.terminate()


def _one_core_init(bench_dir, core):
    """A process on ONE core: pinned to it before JAX starts, one JAX CPU device."""
    os.sched_setaffinity(0, {core})
    for var in ("JAX_NUM_CPU_DEVICES", "XLA_FLAGS"):  # either would keep use_cpu_cores from choosing
        os.environ.pop(var, None)
    sys.path.insert(0, bench_dir)
    from hdsl.runtime.devices import use_cpu_cores

    use_cpu_cores(1)


_ONE_CORE_TABLES: list = []  # the full table and the default attacker, built on first use


def _one_core_worker(job):
    """One measurement of the one-core side: ("numpy", args) or ("hdsl", args)."""
    kind, (config, n_reds, n_blues, pop, n_episodes, seed, chunk) = job
    if kind == "numpy":
        return time_numpy(config, n_reds, n_blues, pop, n_episodes, seed)
    from hdsl.compiler.table import build_table
    from hdsl.heuristics import library_paths
    from hdsl.runtime import sim

    if not _ONE_CORE_TABLES:
        _ONE_CORE_TABLES.append(sim.Tables(build_table(paths=library_paths()), sim.default_red_table()))
    return time_hdsl(_ONE_CORE_TABLES[0], config, n_reds, n_blues, pop, n_episodes, seed, chunk)


class OneCore:
    """numpy and hdsl_1dev each on one core: a spawned process pinned to one core
    (os.sched_setaffinity) before JAX starts, with one JAX CPU device. Unpinned, a
    one-device JAX process still runs independent parts of a program on a second
    thread (XLA's thunk executor), so "one device" would not mean one core."""

    def __init__(self):
        import multiprocessing as mp

        self.core = min(os.sched_getaffinity(0))
        self.pool = mp.get_context("spawn").Pool(1, initializer=_one_core_init,
                                                 initargs=(str(Path(__file__).resolve().parent), self.core))

    def numpy(self, config, n_reds, n_blues, pop, n_episodes: int, seed: int) -> dict:
        return self.pool.apply(_one_core_worker, (("numpy", (config, n_reds, n_blues, pop, n_episodes, seed, 0)),))

    def hdsl(self, config, n_reds, n_blues, pop, n_episodes: int, seed: int, chunk: int) -> dict:
        return self.pool.apply(_one_core_worker, (("hdsl", (config, n_reds, n_blues, pop, n_episodes, seed, chunk)),))

    def close(self):
        self.pool.terminate()


def time_oo(library, config, n_reds, n_blues, pop, seconds: float, seed: int) -> dict:
    import oo_sim

    from hdsl.runtime import sim

    blue, red = library
    keys = list(sim.episode_keys(jax.random.key(seed), 64))
    chroms = [take(pop, i % pop.hid.shape[0]) for i in range(64)]
    # warm-up (untimed): the eager jax.random calls of the launch and the draws compile on first use
    oo_sim.run_episodes(keys[:1], chroms[:1], blue, red, config, max_seconds=0.0)
    outcomes, agent_steps, wall = oo_sim.run_episodes(keys, chroms, blue, red, config, max_seconds=seconds)
    return {"agent_steps": agent_steps, "seconds": wall, "episodes": len(outcomes),
            "partial_episode": agent_steps > sum(o.steps for o in outcomes) * (n_reds + n_blues),
            "rate": agent_steps / wall,
            "mean_steps": float(np.mean([o.steps for o in outcomes])) if outcomes else None}


def time_numpy(config, n_reds, n_blues, pop, n_episodes: int, seed: int) -> dict:
    import numpy_sim

    chroms = per_episode(pop, n_episodes)
    ns = numpy_sim.NumpySim(config)
    t0 = time.perf_counter()
    out = ns.run(chroms, n_episodes, seed=seed)
    wall = time.perf_counter() - t0
    agent_steps = int(out.steps.sum()) * (n_reds + n_blues)
    return {"agent_steps": agent_steps, "seconds": wall, "episodes": n_episodes, "rate": agent_steps / wall,
            "win_rate": float(out.win.mean()), "mean_steps": float(out.steps.mean())}


def time_hdsl(tables, config, n_reds, n_blues, pop, n_episodes: int, seed: int, chunk: int,
              devices=None) -> dict:
    from hdsl.runtime import sim

    p = math.gcd(n_episodes, pop.hid.shape[0])
    pop = take(pop, np.arange(p))
    per = n_episodes // p
    pop = jax.tree_util.tree_map(jnp.asarray, pop)
    key = jax.random.key(seed)
    sim.check_inputs(pop, tables)
    fn = jax.jit(lambda k, c: sim.evaluate_population(k, c, per, tables, config, chunk=chunk, devices=devices))
    t0 = time.perf_counter()
    compiled = fn.lower(key, pop).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(key, pop))  # untimed: the first run's allocations and thread start-up
    t0 = time.perf_counter()
    ev = compiled(key, pop)
    steps = np.asarray(jax.block_until_ready(ev.outcomes.steps))
    wall = time.perf_counter() - t0
    agent_steps = int(steps.sum()) * (n_reds + n_blues)
    return {"agent_steps": agent_steps, "seconds": wall, "episodes": n_episodes, "rate": agent_steps / wall,
            "compile_s": compile_s, "win_rate": float(np.asarray(ev.win_rate).mean()),
            "mean_steps": float(steps.mean()), "chromosomes": p}


def step_cost(tables, config, n_reds, n_blues, pop, batch: int = 256) -> dict:
    """XLA's cost analysis of one simulator step of a batch-last pool of `batch`
    episode slots (the pool's per-step work), per episode-step.

    XLA counts the body of a while loop once, whatever its trip count: the
    grouped dispatch (a loop over calls of each program) and the rank loop are
    therefore under-counted, so the flops are a lower bound on the work done."""
    from hdsl.runtime import sim

    pop = jax.tree_util.tree_map(jnp.asarray, take(pop, np.arange(batch) % pop.hid.shape[0]))
    keys = sim.episode_keys(jax.random.key(0), batch)
    states = jax.vmap(lambda k, c: sim.reset(k, c, tables, config))(keys, pop)
    ekeys = jax.vmap(sim.split_episode_key)(keys)
    ekeys, states, pop = sim._slots_last((ekeys, states, pop))
    fn = lambda k, s, c: sim._step(k, s, c, tables, config)  # noqa: E731
    t0 = time.perf_counter()
    cost = jax.jit(fn).lower(ekeys, states, pop).compile().cost_analysis()
    took = time.perf_counter() - t0
    if isinstance(cost, (list, tuple)):
        cost = cost[0]
    cost = cost or {}
    return {"flops_per_episode_step": cost.get("flops", float("nan")) / batch,
            "transcendentals_per_episode_step": cost.get("transcendentals", float("nan")) / batch,
            "bytes_per_episode_step": cost.get("bytes accessed", float("nan")) / batch,
            "analysis_compile_s": round(took, 2)}


# ---------------------------------------------------------------- one row


def xla_fraction(cost: dict, rate_agent_steps: float, n_agents: int, peak: dict, devices: int = 1) -> dict:
    """The achieved GFLOP/s and its fraction of the peak (one device's) times `devices`."""
    eps = rate_agent_steps / n_agents  # episode-steps per second
    gflops = cost["flops_per_episode_step"] * eps / 1e9
    return dict(cost, achieved_gflops=round(gflops, 3),
                fraction_of_matmul_peak=round(gflops / (devices * peak["matmul_gflops"]), 4),
                fraction_of_fma_peak=round(gflops / (devices * peak["fma_gflops"]), 4))


def project(rate: float | None, n_agents: int, mean_steps: float | None, budget: float, episodes: int,
            floor: int) -> int:
    """The most episodes (halving from `episodes`, not below floor) expected to fit the budget."""
    if rate is None or mean_steps is None or not math.isfinite(budget):
        return episodes
    e = episodes
    while e > floor and e * mean_steps * n_agents / rate > budget:
        e //= 2
    return max(e, min(floor, episodes))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", action="append", help="RxB (reds x blues); repeatable")
    ap.add_argument("--episodes", type=int, action="append", help="batch size; repeatable")
    ap.add_argument("--quick", action="store_true", help="a small matrix: 2x3 and 5x8 at 256 episodes")
    ap.add_argument("--json", action="store_true", help="print a JSON array, one object per scenario and size")
    ap.add_argument("--oo-seconds", type=float, default=None, help="OO time budget per scenario (default 5; quick 3)")
    ap.add_argument("--numpy-seconds", type=float, default=None,
                    help="numpy budget per measurement (default: 15 in the matrix, none for one row)")
    ap.add_argument("--hdsl-seconds", type=float, default=None,
                    help="hdsl budget per measurement (default: 30 in the matrix, none for one row)")
    ap.add_argument("--chunk", type=int, default=512,
                    help="evaluate_population's pool size over all devices (default 512)")
    ap.add_argument("--cpu-devices", type=int, default=None, metavar="N",
                    help="JAX CPU devices to run hdsl on (default: one per core; 1: a single device)")
    ap.add_argument("--chromosomes", type=int, default=64, help="random chromosomes per row (default 64)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--breakdown", action="store_true",
                    help="also XLA's cost of the single-heuristic table and of each heuristic alone")
    ap.add_argument("--numpy-processes", type=int, default=os.cpu_count() or 1,
                    help="processes of numpy_all_cores (default: one per core)")
    ap.add_argument("--sweep", action="store_true", help="agent-steps/s against team size (see above)")
    ap.add_argument("--sweep-episodes", type=int, default=512)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "sweep"),
                    help="--sweep: path stem of the JSON and PNG written (default bench/sweep)")
    args = ap.parse_args(argv)
    if args.cpu_devices is not None and args.cpu_devices < 1:
        ap.error("--cpu-devices must be >= 1")
    if args.chunk < 1 or args.chromosomes < 1:
        ap.error("--chunk and --chromosomes must be >= 1")
    from hdsl.runtime.devices import use_cpu_cores

    use_cpu_cores(args.cpu_devices)  # before any JAX operation
    devices = jax.local_devices()
    n_dev = len(devices)

    from hdsl.compiler.table import build_table
    from hdsl.heuristics import library_paths
    from hdsl.runtime import sim
    from hdsl.runtime.config import SimConfig

    matrix = not (args.scenario and args.episodes)
    scenarios = args.scenario or (["2x3", "5x8"] if args.quick else ["5x8", "10x15", "30x45"])
    sizes = sorted(args.episodes or ([256] if args.quick else [1024, 8192]))
    oo_seconds = args.oo_seconds if args.oo_seconds is not None else (3.0 if args.quick else 5.0)
    np_budget = args.numpy_seconds if args.numpy_seconds is not None else (15.0 if matrix else math.inf)
    hdsl_budget = args.hdsl_seconds if args.hdsl_seconds is not None else (30.0 if matrix else math.inf)

    config = SimConfig()
    t_start = time.perf_counter()
    load0 = os.getloadavg()
    log(f"bench/sim.py: scenarios {scenarios}, episodes {sizes}; hdsl on {n_dev} device(s) {devices}; "
        f"{DEFINITION}")
    blue = build_table(paths=library_paths())
    red = sim.default_red_table()
    single, floor_table = blue.subset([SINGLE]), blue.subset([FLOOR])
    tables, tables_single = sim.Tables(blue, red), sim.Tables(single, red)
    tables_floor = sim.Tables(floor_table, red)
    log("measuring this machine's peak ...")
    peak = measure_peak()
    log(f"  peak: {peak}")

    if args.sweep:
        return sweep(args, tables, blue, red, config, n_dev, load0, t_start)
    numpy_pool = NumpyPool(args.numpy_processes)
    one_core = OneCore()
    one_core.numpy(config, 2, 3, random_chromosomes(blue, 2, 3, 4, 0, config.n_warehouses), 8, 0)  # warm-up
    numpy_pool.run(config, 2, 3, random_chromosomes(blue, 2, 3, 4, 0, config.n_warehouses), 8 * args.numpy_processes,
                   0)  # warm-up: imports and first calls in every worker
    rows = []
    for scen in scenarios:
        n_reds, n_blues = (int(x) for x in scen.lower().split("x"))
        n_agents = n_reds + n_blues
        pop = random_chromosomes(blue, n_reds, n_blues, args.chromosomes, args.seed + n_reds * 1000 + n_blues,
                                 config.n_warehouses)
        pop_single = random_chromosomes(single, n_reds, n_blues, args.chromosomes, args.seed + 7, config.n_warehouses)
        pop_floor = random_chromosomes(floor_table, n_reds, n_blues, args.chromosomes, args.seed + 8,
                                       config.n_warehouses)
        log(f"[{scen}] oo (paper-style, hand-written): {oo_seconds:g} s budget ...")
        oo = time_paper_oo(blue.names, config, n_reds, n_blues, pop, oo_seconds, args.seed)
        log(f"  oo: {oo['rate']:.0f} agent-steps/s ({oo['episodes']} episodes"
            f"{' + part of one' if oo['partial_episode'] else ''} in {oo['seconds']:.1f} s)")
        log(f"[{scen}] oo_interpreted: {oo_seconds:g} s budget ...")
        ooi = time_oo((blue, red), config, n_reds, n_blues, pop, oo_seconds, args.seed)
        log(f"  oo_interpreted: {ooi['rate']:.0f} agent-steps/s ({ooi['episodes']} episodes"
            f"{' + part of one' if ooi['partial_episode'] else ''} in {ooi['seconds']:.1f} s)")
        log(f"[{scen}] XLA cost analysis ...")
        cost = step_cost(tables, config, n_reds, n_blues, pop)
        cost_single = step_cost(tables_single, config, n_reds, n_blues, pop_single) if args.breakdown else None
        done: dict[str, dict[int, dict]] = {"numpy": {}, "numpy_all_cores": {}, "hdsl": {}, "hdsl_1dev": {},
                                            "hdsl_single": {}, "hdsl_floor": {}}

        def measure(name, episodes, budget, floor, run, first_cap=None):
            prev = max(done[name].values(), key=lambda r: r["episodes"], default=None)
            if prev is None and first_cap is not None and math.isfinite(budget):
                episodes_ = min(episodes, first_cap)
            else:
                episodes_ = episodes
            e = project(prev["rate"] if prev else None, n_agents, prev["mean_steps"] if prev else None, budget,
                        episodes_, floor)
            if e in done[name]:
                return done[name][e]
            log(f"[{scen}] {name}: {e} episodes ...")
            r = run(e)
            done[name][e] = r
            log(f"  {name}: {r['rate']:.0f} agent-steps/s ({e} episodes, {r['seconds']:.1f} s"
                + (f", compiled in {r['compile_s']:.1f} s" if "compile_s" in r else "") + ")")
            return r

        for episodes in sizes:
            # numpy: the first measurement of a scenario on at most ~300k (episode, blue, red) cells
            first = max(64, 1 << int(math.log2(max(1, 300_000 // (n_reds * n_blues)))))
            nm = measure("numpy", episodes, np_budget, min(64, episodes),
                         lambda e: one_core.numpy(config, n_reds, n_blues, pop, e, args.seed + 1), first_cap=first)
            na = measure("numpy_all_cores", episodes, np_budget, min(64, episodes),
                         lambda e: numpy_pool.run(config, n_reds, n_blues, pop, e, args.seed + 1), first_cap=first)
            hd = measure("hdsl", episodes, hdsl_budget, min(1024, episodes),
                         lambda e: time_hdsl(tables, config, n_reds, n_blues, pop, e, args.seed + 2, args.chunk))
            h1 = measure("hdsl_1dev", episodes, hdsl_budget, min(1024, episodes),
                         lambda e: one_core.hdsl(config, n_reds, n_blues, pop, e, args.seed + 2, args.chunk))
            hs = measure("hdsl_single", episodes, hdsl_budget, min(1024, episodes),
                         lambda e: time_hdsl(tables_single, config, n_reds, n_blues, pop_single, e, args.seed + 2,
                                             args.chunk))
            hf = measure("hdsl_floor", episodes, hdsl_budget, min(1024, episodes),
                         lambda e: time_hdsl(tables_floor, config, n_reds, n_blues, pop_floor, e, args.seed + 2,
                                             args.chunk))
            runs = {"oo": oo, "oo_interpreted": ooi, "numpy": nm, "numpy_all_cores": na, "hdsl": hd,
                    "hdsl_1dev": h1, "hdsl_single": hs, "hdsl_floor": hf}
            batched = [k for k in runs if not k.startswith("oo")]  # timed on a batch of `episodes`
            sampled = [k for k in batched if k != "hdsl_1dev"]  # whose win rate and mean steps are reported
            row = {
                "scenario": scen, "reds": n_reds, "blues": n_blues, "episodes": episodes,
                "devices": n_dev,
                "agent_steps_per_s": {k: round(r["rate"], 1) for k, r in runs.items()},
                "ratio_vs_oo": round(hd["rate"] / oo["rate"], 2),
                "floor_vs_oo": round(hf["rate"] / oo["rate"], 2),
                "ratio_vs_oo_interpreted": round(hd["rate"] / ooi["rate"], 2),
                "ratio_vs_numpy": round(hd["rate"] / na["rate"], 3),
                "ratio_vs_numpy_per_core": round(h1["rate"] / nm["rate"], 3),
                "numpy_processes": na.get("processes"),
                "openblas_env": {k: os.environ.get(k) for k in ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")},
                "single_over_full": round(hs["rate"] / hd["rate"], 3),
                "compile_s": round(hd["compile_s"], 2), "compile_s_single": round(hs["compile_s"], 2),
                "timed_episodes": {k: r["episodes"] for k, r in runs.items()},
                "seconds": {k: round(r["seconds"], 2) for k, r in runs.items()},
                "mean_steps": {"oo": oo["mean_steps"], "oo_interpreted": ooi["mean_steps"],
                               **{k: round(runs[k]["mean_steps"], 2) for k in sampled}},
                "win_rate": {k: round(runs[k]["win_rate"], 4) for k in sampled},
                "xla": xla_fraction(cost, hd["rate"], n_agents, peak, n_dev),
                "xla_single": xla_fraction(cost_single, hs["rate"], n_agents, peak, n_dev) if cost_single else None,
                "peak": peak,
                "peak_rss_mb": round(rss_mb(), 1),
                "definition": DEFINITION,
                "notes": (f"oo timed on {oo['episodes']} episode(s) within {oo_seconds:g} s, the same measurement "
                          f"for every batch size (its rate does not depend on the batch); hdsl = full "
                          f"{len(blue.names)}-heuristic table on {n_dev} device(s), hdsl_1dev = the same in a process "
                          f"pinned to core {one_core.core} with one device, like numpy, hdsl_single = {SINGLE} alone "
                          f"on {n_dev} device(s), hdsl_floor = {FLOOR} alone, all via "
                          f"evaluate_population (pool of {args.chunk} slots in all), {args.chromosomes} random "
                          f"chromosomes x "
                          f"episodes / {args.chromosomes} shared episodes each (common random numbers: hdsl's win "
                          f"rate and mean steps come from fewer distinct launches than numpy's independent episodes)"),
            }
            for k in batched:
                if runs[k]["episodes"] != episodes:
                    row["notes"] += f"; {k} timed on {runs[k]['episodes']} episodes (budget)"
            rows.append(row)
        if args.breakdown:
            rows[-1]["breakdown"] = {}
            for name in blue.names:
                t = blue.subset([name])
                c = step_cost(sim.Tables(t, red), config, n_reds, n_blues,
                              random_chromosomes(t, n_reds, n_blues, 8, 1, config.n_warehouses))
                rows[-1]["breakdown"][name] = {k: round(v, 1) for k, v in c.items()}
                log(f"  {name}: {c['flops_per_episode_step']:.0f} flops, "
                    f"{c['transcendentals_per_episode_step']:.0f} transcendentals per episode-step")

    numpy_pool.close()
    one_core.close()
    total = time.perf_counter() - t_start
    log(f"done in {total:.0f} s; load average {load0} at the start, {os.getloadavg()} at the end "
        f"(the CPU is shared: rates are noisy)")
    for r in rows:
        r["bench_total_s"] = round(total, 1)
        r["load_average"] = [round(x, 2) for x in load0]
    if args.json:
        print(json.dumps(rows, indent=1))
    else:
        print(DEFINITION)
        print(f"peak: dense f32 matmul {peak['matmul_gflops']} GFLOP/s, fused f32 multiply-add "
              f"{peak['fma_gflops']} GFLOP/s")
        print(f"hdsl and single on {n_dev} device(s); 1dev: hdsl on one device (one core, as numpy); np_all: numpy "
              f"on {args.numpy_processes} processes; hdsl/np = hdsl / np_all, 1dev/np = 1dev / numpy")
        hdr = (f"{'scenario':>8} {'episodes':>8} | {'oo':>8} {'oo_int':>7} {'numpy':>9} {'np_all':>9} {'hdsl':>9} "
               f"{'1dev':>9} {'single':>9} {'floor':>9} | "
               f"{'hdsl/oo':>7} {'hdsl/np':>7} {'1dev/np':>7} {'sgl/full':>8} | {'compile':>7} | {'flop/es':>8} "
               f"{'trans/es':>8} {'%matmul':>7} {'%fma':>6} | {'rss MB':>7}")
        print(hdr)
        for r in rows:
            a, x = r["agent_steps_per_s"], r["xla"]
            print(f"{r['scenario']:>8} {r['episodes']:>8} | {a['oo']:>8.0f} {a['oo_interpreted']:>7.0f} "
                  f"{a['numpy']:>9.0f} {a['numpy_all_cores']:>9.0f} {a['hdsl']:>9.0f} "
                  f"{a['hdsl_1dev']:>9.0f} {a['hdsl_single']:>9.0f} {a['hdsl_floor']:>9.0f} | {r['ratio_vs_oo']:>7.1f} "
                  f"{r['ratio_vs_numpy']:>7.2f} {r['ratio_vs_numpy_per_core']:>7.2f} "
                  f"{r['single_over_full']:>8.2f} | {r['compile_s']:>7.1f} | {x['flops_per_episode_step']:>8.0f} "
                  f"{x['transcendentals_per_episode_step']:>8.0f} {100 * x['fraction_of_matmul_peak']:>6.2f}% "
                  f"{100 * x['fraction_of_fma_peak']:>5.1f}% | {r['peak_rss_mb']:>7.0f}")
            print(f"{'':>18}  timed episodes {r['timed_episodes']}; mean steps {r['mean_steps']}; "
                  f"win rate {r['win_rate']}")
        print("notes: " + rows[0]["notes"] if rows else "")
        print(f"total {total:.0f} s")
    return 0


SWEEP_R = (5, 10, 20, 30, 50, 100)


def plot_sweep(rows, n_dev: int, path: Path) -> None:
    """The PNG of ns per agent-step against team size, one tick per team (R x B)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    agents = [row["agents"] for row in rows]
    for k, label in (("hdsl", f"hdsl, full table ({n_dev} devices)"), ("hdsl_straight", "hdsl, `straight` only"),
                     ("numpy", "NumPy, one core")):
        ax.plot(agents, [row["ns_per_agent_step"][k] for row in rows], "o-", label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(agents, [f"{row['reds']}x{row['blues']}" for row in rows])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("team (R x B, B = 1.5 R; log scale of R + B)")
    ax.set_ylabel("ns per agent-step")
    ax.set_title("Cost per agent-step against team size")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=3, fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def sweep(args, tables, blue, red, config, n_dev, load0, t_start) -> int:
    """Agent-steps/s against team size (B = 1.5 R): hdsl with the full table and with
    `straight` alone, numpy on one core; JSON + PNG of the cost per agent-step."""
    from hdsl.runtime import sim

    straight = blue.subset(["straight"])
    t_straight = sim.Tables(straight, red)
    rows = []
    for r in SWEEP_R:
        b = int(round(1.5 * r))
        e = args.sweep_episodes
        pop = random_chromosomes(blue, r, b, args.chromosomes, args.seed + r, config.n_warehouses)
        pop_s = random_chromosomes(straight, r, b, args.chromosomes, args.seed + r, config.n_warehouses)
        log(f"[sweep {r}x{b}] hdsl ...")
        hd = time_hdsl(tables, config, r, b, pop, e, args.seed + 2, args.chunk)
        log(f"  hdsl {hd['rate']:.0f}; straight ...")
        hs = time_hdsl(t_straight, config, r, b, pop_s, e, args.seed + 2, args.chunk)
        log(f"  straight {hs['rate']:.0f}; numpy ...")
        nm = time_numpy(config, r, b, pop, max(64, e // 4), args.seed + 1)
        log(f"  numpy {nm['rate']:.0f}")
        rows.append({"reds": r, "blues": b, "agents": r + b, "episodes": e, "devices": n_dev,
                     "agent_steps_per_s": {"hdsl": round(hd["rate"], 1), "hdsl_straight": round(hs["rate"], 1),
                                           "numpy": round(nm["rate"], 1)},
                     "ns_per_agent_step": {"hdsl": round(1e9 / hd["rate"], 1),
                                           "hdsl_straight": round(1e9 / hs["rate"], 1),
                                           "numpy": round(1e9 / nm["rate"], 1)},
                     "mean_steps": round(hd["mean_steps"], 1), "compile_s": round(hd["compile_s"], 1),
                     "numpy_episodes": nm["episodes"]})
    total = time.perf_counter() - t_start
    out = {"sweep": rows, "definition": DEFINITION, "load_average": [round(x, 2) for x in load0],
           "load_average_end": [round(x, 2) for x in os.getloadavg()], "bench_total_s": round(total, 1),
           "notes": "hdsl = full 11-heuristic table on all devices; hdsl_straight = the same simulator with only "
                    "`straight` (reads no agent set), so hdsl - hdsl_straight is the heuristics' set work; numpy "
                    "on one core on a quarter of the episodes (at least 64)"}
    stem = Path(args.out)
    stem.parent.mkdir(parents=True, exist_ok=True)
    stem.with_suffix(".json").write_text(json.dumps(out, indent=1))
    plot_sweep(rows, n_dev, stem.with_suffix(".png"))
    log(f"wrote {stem.with_suffix('.json')} and {stem.with_suffix('.png')} in {total:.0f} s")
    print(json.dumps(out, indent=1 if args.json else None))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
