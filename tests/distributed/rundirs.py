"""Comparing two run directories file by file, and launching hdslc as several processes."""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np

#: The wall-clock fields, the only content allowed to differ between two runs of one seed.
WALL_CLOCK_KEYS = {"seconds", "wall_seconds", "stage1_seconds"}
#: index.html states the run's wall time once ("... in 12 s" style numbers next to these words).
_HTML_WALL = re.compile(r"(wall[^<\d]{0,40})\d[\d.,]*", re.IGNORECASE)


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in WALL_CLOCK_KEYS}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _npz(path: Path):
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays.pop("__meta__").tobytes().decode()) if "__meta__" in arrays else None
    return arrays, _strip(meta)


def differences(a: Path, b: Path) -> list[str]:
    """Every way run directory b differs from a: a file only in one, or a file whose
    content differs. JSON is compared parsed, without WALL_CLOCK_KEYS; .npz array by
    array (dtype, shape, every value exactly) and its metadata as JSON; index.html
    with the wall time masked; every other file (PNG, GIF) byte for byte."""
    files_a = {p.relative_to(a) for p in a.rglob("*") if p.is_file()}
    files_b = {p.relative_to(b) for p in b.rglob("*") if p.is_file()}
    out = [f"only in {a}: {p}" for p in sorted(files_a - files_b)] + [f"only in {b}: {p}" for p in sorted(files_b - files_a)]
    for rel in sorted(files_a & files_b):
        pa, pb = a / rel, b / rel
        if rel.suffix == ".json":
            same = _strip(json.loads(pa.read_text())) == _strip(json.loads(pb.read_text()))
        elif rel.suffix == ".npz":
            (xa, ma), (xb, mb) = _npz(pa), _npz(pb)
            same = ma == mb and xa.keys() == xb.keys() and all(
                xa[k].dtype == xb[k].dtype and xa[k].shape == xb[k].shape and np.array_equal(xa[k], xb[k]) for k in xa)
        elif rel.suffix == ".html":
            same = _HTML_WALL.sub(r"\1#", pa.read_text()) == _HTML_WALL.sub(r"\1#", pb.read_text())
        else:
            same = pa.read_bytes() == pb.read_bytes()
        if not same:
            out.append(f"differs: {rel}")
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def env(cpu_devices: int, cache: Path | None = None) -> dict:
    """A clean environment (no launcher variables) with `cpu_devices` CPU devices and,
    when `cache` is given, JAX's persistent compilation cache there: the runs of a
    test module then compile each program once (the same executables, so the same
    results), which keeps these tests short on a 2-core CPU."""
    base = {k: v for k, v in os.environ.items()
            if k not in ("JAX_NUM_CPU_DEVICES", "XLA_FLAGS", "JAX_COORDINATOR_ADDRESS")
            and not k.startswith(("SLURM_", "OMPI_"))}
    extra = {} if cache is None else {"JAX_COMPILATION_CACHE_DIR": str(cache), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
                                      "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"}
    return dict(base, HDSL_CPU_DEVICES=str(cpu_devices), PYTHONUNBUFFERED="1", **extra)


def hdslc(args, cpu_devices: int = 1, cache: Path | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hdsl", *args], env=env(cpu_devices, cache), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def launch(args, n: int = 2, cache: Path | None = None, port: int | None = None,
           timeouts=("--connect-timeout", "90", "--peer-timeout", "10")) -> list[subprocess.Popen]:
    """n processes of one launch on 127.0.0.1, one CPU device each."""
    port = port or free_port()
    return [hdslc([*args, "--coordinator", f"127.0.0.1:{port}", "--num-processes", str(n), "--process-id", str(i), *timeouts],
                  cache=cache) for i in range(n)]


def finish(procs, timeout: float) -> list[tuple[int, str]]:
    """(exit code, stderr) of each process; any still running after `timeout` s is killed."""
    out = []
    for p in procs:
        try:
            _, err = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
            err = f"(killed after {timeout} s)\n{err}"
        out.append((p.returncode, err))
    return out
