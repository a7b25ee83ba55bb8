"""How much of a command's wall-clock is XLA compilation.

Runs an `hdslc` command in this process with `jax.monitoring` listeners on
JAX's compile events and prints JSON: wall seconds, compile seconds (tracing,
lowering and XLA's backend compile of every jitted or eager-op computation
that missed the in-memory cache, plus the time spent reading programs from the
persistent compilation cache), the number of backend compiles, their share
of the wall-clock, the persistent cache's hits and misses, and the ten
costliest compiled functions (from `jax_log_compiles`' log records).

    python bench/compile_share.py -- evolve --preset quick --out /tmp/q

The command uses the persistent compilation cache as `hdslc` does
(runtime/compile_cache.py; HDSL_COMPILE_CACHE). `--cache cold` points it at a
new empty folder (a first run on a fresh machine), `--cache warm` runs the
command once untimed into a new folder and then times a second run against
it; `--cache off` turns it off; the default leaves HDSL_COMPILE_CACHE as it is.
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fresh", action="store_true", help="delete the command's --out folder first")
    ap.add_argument("--cache", choices=("cold", "warm", "off"), help="the persistent compilation cache (see above)")
    ap.add_argument("cmd", nargs=argparse.REMAINDER, help="the hdslc arguments, after --")
    args = ap.parse_args(argv)
    cmd = [a for a in args.cmd if a != "--"] if args.cmd[:1] == ["--"] else args.cmd
    if args.fresh and "--out" in cmd:
        shutil.rmtree(cmd[cmd.index("--out") + 1], ignore_errors=True)
    if args.cache == "off":
        os.environ["HDSL_COMPILE_CACHE"] = "off"
    elif args.cache:
        os.environ["HDSL_COMPILE_CACHE"] = tempfile.mkdtemp(prefix="hdsl-xla-")
    if args.cache == "warm":  # fill the cache in another process, then time this one against it
        prep = ["--out", tempfile.mkdtemp(prefix="hdsl-prep-")] if "--out" in cmd else []
        prep_cmd = [a for i, a in enumerate(cmd) if a != "--out" and (i == 0 or cmd[i - 1] != "--out")] + prep
        subprocess.run([sys.executable, "-m", "hdsl", *prep_cmd, "-q"], check=True)

    from hdsl.runtime.devices import use_cpu_cores  # before jax starts, as the CLI does

    use_cpu_cores()
    import jax
    import jax.monitoring

    totals: dict[str, float] = collections.defaultdict(float)
    counts: dict[str, int] = collections.defaultdict(int)

    def on_duration(event: str, duration: float, **_):
        if event.startswith("/jax/core/compile/") or event.startswith("/jax/compilation_cache/"):
            totals[event] += duration
            counts[event] += 1

    jax.monitoring.register_event_duration_secs_listener(on_duration)

    def on_event(event: str, **_):
        if event.startswith("/jax/compilation_cache/"):
            counts[event] += 1

    jax.monitoring.register_event_listener(on_event)

    per_fn: dict[str, float] = collections.defaultdict(float)
    fn_count: dict[str, int] = collections.defaultdict(int)
    pattern = re.compile(r"Finished XLA compilation of (\S+) in ([0-9.e-]+) s")

    class Grab(logging.Handler):
        def emit(self, record):
            m = pattern.search(record.getMessage())
            if m:
                per_fn[m.group(1)] += float(m.group(2))
                fn_count[m.group(1)] += 1

    jax.config.update("jax_log_compiles", True)
    handler = Grab(level=logging.DEBUG)
    for name in ("jax._src.dispatch", "jax._src.interpreters.pxla", "jax"):
        lg = logging.getLogger(name)
        lg.addHandler(handler)
        lg.setLevel(logging.DEBUG)
        lg.propagate = False  # keep the log lines off stderr

    from hdsl.cli import main as hdslc

    t0 = time.perf_counter()
    rc = hdslc(cmd + (["-q"] if "-q" not in cmd else []))
    wall = time.perf_counter() - t0
    keys = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
            "/jax/core/compile/backend_compile_duration")
    retrieval = totals["/jax/compilation_cache/cache_retrieval_time_sec"]
    compile_s = sum(totals[k] for k in keys) + retrieval
    top = sorted(per_fn.items(), key=lambda kv: -kv[1])[:10]
    print(json.dumps({
        "command": "hdslc " + " ".join(cmd), "rc": rc, "wall_s": round(wall, 2), "compile_s": round(compile_s, 2),
        "compile_fraction": round(compile_s / wall, 4),
        "backend_compiles": counts["/jax/core/compile/backend_compile_duration"],
        "by_phase_s": {**{k.rsplit("/", 1)[1]: round(totals[k], 2) for k in keys},
                       "cache_retrieval_time_sec": round(retrieval, 2)},
        "persistent_cache": {"dir": os.environ.get("HDSL_COMPILE_CACHE", "(default)"), "mode": args.cache or "as set",
                             "hits": counts["/jax/compilation_cache/cache_hits"],
                             "misses": counts["/jax/compilation_cache/cache_misses"]},
        "top_compiled": [{"fn": f, "s": round(s, 2), "n": fn_count[f]} for f, s in top],
    }, indent=1))
    return 0 if rc == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
