"""Stage 1 of the quick preset on 1 process x 1 device, 1 x 2 and 2 x 1, printed as JSON.

Each layout runs `hdslc evolve --preset quick` from scratch into its own run
directory, as a fresh process (or two, a launch on 127.0.0.1 with Gloo
collectives), and is timed from start to exit: `wall_s` includes starting
Python and JAX, compiling the simulator (once per layout: no compilation cache
is used) and writing the run directory; `stage1_s` is Stage 1's own clock
(process 0's `seconds`). `same_results` says whether every layout wrote the
same P(r, b) table and cell results as 1 x 1 (wall-clock fields excepted).

    python bench/distributed.py [--cells 1-5x1-8] [--set KEY=VALUE ...] [--layouts 1x1,1x2,2x1]

Time it alone on the machine (here: `flock /tmp/hdsl-cpu.lock python bench/distributed.py`).
On a 2-core CPU, 1 x 2 and 2 x 1 both put one device on each core; 2 x 1 adds
the launch (connecting, a second Python and a second compilation, on the same
two cores) and the all-gather of outcomes between the processes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(devices: int) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_NUM_CPU_DEVICES", "XLA_FLAGS", "JAX_COMPILATION_CACHE_DIR")
           and not k.startswith(("SLURM_", "OMPI_"))}
    return dict(env, HDSL_CPU_DEVICES=str(devices))


def run_layout(processes: int, devices: int, out: Path, extra: list[str]) -> dict:
    base = [sys.executable, "-m", "hdsl", "evolve", "--preset", "quick", "--out", str(out), "--json", *extra]
    if processes == 1:
        cmds = [base]
    else:
        port = _free_port()
        cmds = [[*base, "--coordinator", f"127.0.0.1:{port}", "--num-processes", str(processes), "--process-id", str(i)]
                for i in range(processes)]
    t0 = time.perf_counter()
    procs = [subprocess.Popen(c, env=_env(devices), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c in cmds]
    outs = [p.communicate() for p in procs]
    wall = time.perf_counter() - t0
    for p, (_, err) in zip(procs, outs):
        if p.returncode != 0:
            raise SystemExit(f"{processes} x {devices}: exit {p.returncode}\n{err[-3000:]}")
    text = outs[0][0]
    summary = json.loads(text[text.index("{"):])  # Gloo's C++ code prints a line to stdout when it connects
    return {"processes": processes, "devices_per_process": devices, "devices": processes * devices,
            "wall_s": round(wall, 2), "stage1_s": round(float(summary["seconds"]), 2), "cells": len(summary["cells"])}


def _results(out: Path) -> dict:
    """P(r, b) and every cell's result.json, for comparing layouts."""
    res = {"ptable": json.loads((out / "stage1" / "ptable.json").read_text())}
    for f in sorted((out / "stage1").glob("cell_*/result.json")):
        res[f.parent.name] = json.loads(f.read_text())
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", help="only these cells (hdslc evolve --cells), e.g. 1-2x1-4 (default: the whole quick grid)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--layouts", default="1x1,1x2,2x1", help="PROCESSESxDEVICES, comma-separated (default: 1x1,1x2,2x1)")
    args = ap.parse_args(argv)
    extra = (["--cells", args.cells] if args.cells else []) + [x for o in args.overrides for x in ("--set", o)]
    layouts = [tuple(int(x) for x in s.split("x")) for s in args.layouts.split(",")]
    rows, results = [], {}
    with tempfile.TemporaryDirectory(prefix="hdsl-bench-dist-") as tmp:
        for p, d in layouts:
            out = Path(tmp) / f"{p}x{d}"
            rows.append(run_layout(p, d, out, extra))
            results[(p, d)] = _results(out)
    first = next(iter(results.values()))
    for row, res in zip(rows, results.values()):
        row["same_results"] = res == first
    base = rows[0]["wall_s"]
    for row in rows:
        row["speedup_vs_first"] = round(base / row["wall_s"], 3)
    print(json.dumps({"bench": "distributed", "preset": "quick", "cells": args.cells or "all", "overrides": args.overrides,
                      "cpu": platform.processor() or platform.machine(), "cores": len(os.sched_getaffinity(0)),
                      "python": sys.version.split()[0], "layouts": rows}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
