"""The persistent compilation cache (runtime/compile_cache.py): where it goes, that a
second run reads it and gets bit-identical results, that a corrupt entry is only a
miss, and that a folder that cannot be written is a clear error before any work."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hdsl.runtime import compile_cache as cc

SMALL = ["--cells", "1x1", "--set", "ga.population=6", "--set", "ga.generations=1", "--set", "ga.episodes=6",
         "--set", "stage1.library=3", "--set", "stage1.reeval_episodes=6", "--set", "stage1.table_episodes=8", "-q"]


def test_requested_dir():
    assert cc.requested_dir({"XDG_CACHE_HOME": "/x"}) == Path("/x/hdsl/xla")
    assert cc.requested_dir({"HOME": "/h"}).parts[-2:] == ("hdsl", "xla")
    for off in ("off", "OFF", "0", "none", "false", ""):
        assert cc.requested_dir({cc.ENV: off}) is None
    assert cc.requested_dir({cc.ENV: "/somewhere/else"}) == Path("/somewhere/else")


def _evolve(out, cache):
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_NUM_CPU_DEVICES", "XLA_FLAGS",
                                                            "JAX_COMPILATION_CACHE_DIR")}
    env.update(HDSL_CPU_DEVICES="1", HDSL_COMPILE_CACHE=str(cache))
    return subprocess.run([sys.executable, "-m", "hdsl", "evolve", "--out", str(out), *SMALL], env=env,
                          capture_output=True, text=True, timeout=600)


def _results(out: Path) -> dict:
    cell = out / "stage1" / "cell_r1b1"
    got = {"result": json.loads((cell / "result.json").read_text()),
           "ptable": json.loads((out / "stage1" / "ptable.json").read_text())}
    with np.load(cell / "library.npz") as lib:
        got["library"] = {k: lib[k].tolist() for k in lib.files}
    for entry in (got["result"], got["ptable"]):
        for key in [k for k in entry if "wall" in k or k.endswith("_s") or "time" in k]:
            entry.pop(key)
    return got


def _simulator_entries(cache: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in cache.glob("jit__run_items-*-atime")}


def test_a_second_run_reads_the_cache_and_gets_the_same_results(tmp_path):
    cache = tmp_path / "xla"
    first = _evolve(tmp_path / "a", cache)
    assert first.returncode == 0, first.stderr
    written = _simulator_entries(cache)
    assert written, f"the simulator's program was not cached: {sorted(p.name for p in cache.iterdir())}"

    second = _evolve(tmp_path / "b", cache)
    assert second.returncode == 0, second.stderr
    read = _simulator_entries(cache)
    assert read.keys() == written.keys()  # no new program: the same key, so a hit
    assert read != written  # JAX stamps an entry's access time when it reads it
    assert _results(tmp_path / "b") == _results(tmp_path / "a")

    for entry in cache.glob("jit__run_items-*-cache"):
        entry.write_bytes(b"not an executable")
    third = _evolve(tmp_path / "c", cache)
    assert third.returncode == 0, third.stderr  # a corrupt entry is a miss: JAX warns and compiles
    assert "Traceback" not in third.stderr
    assert _results(tmp_path / "c") == _results(tmp_path / "a")


def test_a_folder_that_cannot_be_written_is_a_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    p = _evolve(tmp_path / "run", blocker / "cache")
    assert p.returncode == 2
    assert "HDSL_COMPILE_CACHE" in p.stderr and "cannot write" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "run").exists()  # before any work


@pytest.mark.parametrize("value", ["off", "0"])
def test_off_turns_it_off(tmp_path, value):
    code = ("import os, jax; from hdsl.runtime.compile_cache import use_compile_cache; "
            "print(use_compile_cache(), jax.config.jax_compilation_cache_dir)")
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env[cc.ENV] = value
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["None", "None"]


def test_a_users_own_jax_cache_is_kept(tmp_path):
    code = ("import jax; from hdsl.runtime.compile_cache import use_compile_cache; "
            "print(use_compile_cache(), jax.config.jax_compilation_cache_dir)")
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(tmp_path / "mine"), HDSL_COMPILE_CACHE=str(tmp_path / "ours"))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["None", str(tmp_path / "mine")]
    assert not (tmp_path / "ours").exists()
