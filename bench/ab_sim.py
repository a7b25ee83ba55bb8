"""The simulator at an earlier commit against the working tree, interleaved in one run.

Checks out REV in a temporary git worktree and starts two worker processes,
one importing hdsl from that checkout and one from this working tree, each
pinned to the same cores. Each worker builds the full shipped table at its own
commit and the same random chromosomes (bench/random_teams.py's `random_chromosomes`,
from this tree), compiles `evaluate_population` for the same episodes, and runs
it once untimed. Then the two take turns: base, new, base, new... `--repeats`
timed runs each, so drift in the machine's speed falls on both sides alike.
Prints JSON: each side's agent-steps/s (best run) and every wall-clock, the
gain (best base wall / best new wall), and whether the outcomes agree.

    python bench/ab_sim.py --base REV [--scenario 10x15] [--episodes 8192] [--devices 1] [--repeats 5]

--devices 1 pins both workers to one core with one JAX CPU device (like
bench/sim.py's hdsl_1dev); --devices N gives each worker N devices, unpinned.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# hdsl's packages and the folders they live in (pyproject.toml's package-dir)
PACKAGE_DIRS = {"dsl": "dsl", "compiler": "compiler", "heuristics": "heuristics", "runtime": "runtime"}

WORKER = r"""
import json, os, sys, time
n_dev, core = int(sys.argv[2]), int(sys.argv[3])
if core >= 0:
    os.sched_setaffinity(0, {core})
sys.path.insert(0, sys.argv[1])  # this tree's bench/, for random_chromosomes
from hdsl.runtime.devices import use_cpu_cores
use_cpu_cores(n_dev)
import jax, jax.numpy as jnp, numpy as np
import hdsl.runtime.sim as sim
from hdsl.compiler.table import build_table
from hdsl.heuristics import library_paths
from hdsl.runtime.config import SimConfig
from random_teams import random_chromosomes  # bench/random_teams.py
R, B, episodes, chromosomes, seed = (int(x) for x in sys.argv[4:9])
config = SimConfig()
blue = build_table(paths=library_paths())
tables = sim.Tables(blue, sim.default_red_table())
pop = jax.tree_util.tree_map(jnp.asarray, random_chromosomes(blue, R, B, chromosomes, seed, config.n_warehouses))
key = jax.random.key(seed)
fn = jax.jit(lambda k, c: sim.evaluate_population(k, c, episodes // chromosomes, tables, config))
t0 = time.perf_counter()
compiled = fn.lower(key, pop).compile()
compile_s = time.perf_counter() - t0
jax.block_until_ready(compiled(key, pop))
print(json.dumps({"ready": sim.__file__, "compile_s": compile_s}), flush=True)
for line in sys.stdin:
    t0 = time.perf_counter()
    o = jax.block_until_ready(compiled(key, pop).outcomes)
    wall = time.perf_counter() - t0
    check = [int(np.asarray(getattr(o, f)).sum()) for f in ("steps", "win", "reds_destroyed", "blues_lost")]
    print(json.dumps({"wall": wall, "check": check}), flush=True)
"""


def import_root(tree: Path, into: Path) -> Path:
    """A folder from which `import hdsl` finds the checkout `tree`: hdsl/ with links
    to tree/hdsl's entries and to the packages that live beside it."""
    pkg = into / "hdsl"
    pkg.mkdir(parents=True)
    for entry in (tree / "hdsl").iterdir():
        (pkg / entry.name).symlink_to(entry)
    for name, folder in PACKAGE_DIRS.items():
        (pkg / name).symlink_to(tree / folder)
    return into


class Worker:
    def __init__(self, pythonpath: str | None, cwd: str, args):
        env = dict(os.environ)
        env.pop("JAX_NUM_CPU_DEVICES", None)  # it, or a device count in XLA_FLAGS, would override --devices
        if "xla_force_host_platform_device_count" in env.get("XLA_FLAGS", ""):
            del env["XLA_FLAGS"]
        if pythonpath:
            env["PYTHONPATH"] = pythonpath
        core = min(os.sched_getaffinity(0)) if args.devices == 1 else -1
        r, b = (int(x) for x in args.scenario.lower().split("x"))
        cmd = [sys.executable, "-c", WORKER, str(ROOT / "bench"), str(args.devices), str(core), str(r), str(b),
               str(args.episodes), str(args.chromosomes), str(args.seed)]
        # cwd away from this tree: `python -c` puts the cwd first on sys.path, where hdsl/ would be found
        self.proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.ready = self._read()

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise SystemExit(f"ab_sim: a worker exited (code {self.proc.wait()}); its error is above")
        return json.loads(line)

    def run(self) -> dict:
        self.proc.stdin.write("run\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self):
        self.proc.stdin.close()
        self.proc.wait()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="the commit to compare against (any git revision)")
    ap.add_argument("--scenario", default="10x15", help="RxB (reds x blues)")
    ap.add_argument("--episodes", type=int, default=8192)
    ap.add_argument("--chromosomes", type=int, default=64)
    ap.add_argument("--devices", type=int, default=1, help="JAX CPU devices per worker (1: pinned to one core)")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs per side, alternating")
    ap.add_argument("--seed", type=int, default=2)
    args = ap.parse_args(argv)
    try:
        r, b = (int(x) for x in args.scenario.lower().split("x"))
    except ValueError:
        ap.error(f"--scenario {args.scenario!r}: expected RxB, for instance 10x15")
    if min(r, b, args.devices, args.repeats, args.chromosomes) < 1 or args.episodes % args.chromosomes:
        ap.error("sizes must be >= 1 and --episodes a multiple of --chromosomes")
    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", args.base + "^{commit}"],
                         capture_output=True, text=True)
    if rev.returncode != 0:
        ap.error(f"--base {args.base!r}: not a commit of {ROOT}")
    commit = rev.stdout.strip()
    with tempfile.TemporaryDirectory(prefix="hdsl-ab-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet", str(tree), commit], check=True)
        try:
            base = Worker(str(import_root(tree, Path(tmp) / "root")), tmp, args)
            new = Worker(None, tmp, args)
            if Path(base.ready["ready"]).resolve().is_relative_to(ROOT):
                raise SystemExit("ab_sim: the base worker imported this working tree, not the checkout")
            walls: dict[str, list[float]] = {"base": [], "new": []}
            checks = {}
            for _ in range(args.repeats):
                for name, w in (("base", base), ("new", new)):
                    out = w.run()
                    walls[name].append(out["wall"])
                    checks[name] = out["check"]
            base.close()
            new.close()
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False)
    agents = r + b
    print(json.dumps({
        "base": commit, "scenario": args.scenario, "episodes": args.episodes, "devices": args.devices,
        "agent_steps_per_s": {k: round(checks[k][0] * agents / min(w), 1) for k, w in walls.items()},
        "walls_s": {k: [round(x, 3) for x in w] for k, w in walls.items()},
        "compile_s": {"base": round(base.ready["compile_s"], 2), "new": round(new.ready["compile_s"], 2)},
        "gain": round(min(walls["base"]) / min(walls["new"]), 3),
        "same_outcomes": checks["base"] == checks["new"],
        "outcome_sums": checks,
    }, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
