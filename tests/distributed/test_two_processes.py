"""Two real processes on 127.0.0.1 (CPU, Gloo) against one: the same files, a lost
process stops the other with a clear message, and the killed run resumes.

Each run is a separate `hdslc` process. The runs of this module share JAX's
persistent compilation cache (rundirs.env), so a program compiled by one run is
loaded by the next; outputs do not depend on it."""

from __future__ import annotations

import importlib.util
import os
import signal
import time
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location("distributed_rundirs", Path(__file__).with_name("rundirs.py"))
rundirs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rundirs)  # the suite imports by path (--import-mode=importlib), so helpers load by path too
differences, finish, free_port, hdslc, launch = rundirs.differences, rundirs.finish, rundirs.free_port, rundirs.hdslc, rundirs.launch

EVOLVE = ["evolve", "--cells", "1x1-2", "--set", "ga.population=6", "--set", "ga.generations=4", "--set", "ga.episodes=6",
          "--set", "stage1.library=3", "--set", "stage1.reeval_episodes=6", "--set", "stage1.table_episodes=8",
          "--set", "stage1.reds=[1,2]", "--set", "stage1.blues=[1,2]", "-q"]
LIMIT = 300  # no run here may take longer (seconds); a hang fails the test instead of stalling CI


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("jax-cache")


@pytest.fixture(scope="module")
def reference(tmp_path_factory, cache):
    """Stage 1 on one process with one CPU device."""
    out = tmp_path_factory.mktemp("ref") / "s1"
    [(code, err)] = finish([hdslc([*EVOLVE, "--out", str(out)], cache=cache)], LIMIT)
    assert code == 0, err
    return out


def test_two_processes_write_what_one_process_writes(reference, cache, tmp_path):
    out = tmp_path / "s1"
    results = finish(launch([*EVOLVE, "--out", str(out)], cache=cache), LIMIT)
    assert [c for c, _ in results] == [0, 0], results
    assert differences(reference, out) == []
    assert len(list(out.rglob("*.npz"))) == 4  # a checkpoint and a library per cell: the comparison saw them


@pytest.mark.slow  # device-count independence within one process is also tested by tests/cli/test_run_cmd.py
def test_one_process_with_two_devices_writes_the_same(reference, cache, tmp_path):
    out = tmp_path / "s1"
    [(code, err)] = finish([hdslc([*EVOLVE, "--out", str(out)], cpu_devices=2, cache=cache)], LIMIT)
    assert code == 0, err
    assert differences(reference, out) == []


def test_a_killed_process_stops_the_other_and_the_rerun_resumes(reference, cache, tmp_path):
    """SIGKILL process 1 once the first checkpoint exists; process 0 must stop within
    a bounded time with exit 4 and a message saying so; the same launch again then
    ends with exactly the uninterrupted run's files."""
    out = tmp_path / "s1"
    procs = launch([*EVOLVE, "--out", str(out)], cache=cache)
    first = out / "stage1" / "cell_r1b1" / "checkpoint.npz"
    deadline = time.monotonic() + LIMIT
    while time.monotonic() < deadline and not first.exists() and all(p.poll() is None for p in procs):
        time.sleep(0.1)
    assert first.exists() and procs[1].poll() is None, "the run ended before it could be killed"
    os.kill(procs[1].pid, signal.SIGKILL)
    killed = time.monotonic()
    [(code, err), (code1, _)] = finish(procs, 60)
    waited = time.monotonic() - killed
    assert code1 == -signal.SIGKILL
    assert code == 4, err
    assert "another process is gone" in err and "resume" in err and "Traceback" not in err
    assert waited < 60  # bounded: Gloo reports the closed connection; the watchdog would within --peer-timeout
    assert not (out / "stage1" / "ptable.json").exists()  # it really stopped mid-run
    results = finish(launch([*EVOLVE, "--out", str(out)], cache=cache), LIMIT)
    assert [c for c, _ in results] == [0, 0], results
    assert differences(reference, out) == []


def test_a_coordinator_that_never_answers_is_a_bounded_wait(tmp_path):
    out = tmp_path / "never"
    # only process 1 is started: process 0, which runs the coordinator, never comes
    p = hdslc([*EVOLVE, "--out", str(out), "--coordinator", f"127.0.0.1:{free_port()}", "--num-processes", "2",
               "--process-id", "1", "--connect-timeout", "3"])
    [(code, err)] = finish([p], 120)
    assert code == 2, err
    assert "no answer from the coordinator within 3 s" in err and "process 1 of 2" in err and "Traceback" not in err
    assert not out.exists()


RUN = ["run", "--set", "ga.population=6", "--set", "ga.generations=2", "--set", "ga.episodes=6", "--set", "stage1.library=3",
       "--set", "stage1.reeval_episodes=6", "--set", "stage1.table_episodes=8", "--set", "stage1.reds=[1,2]",
       "--set", "stage1.blues=[1,2]", "--set", "pipeline.reds=[3]", "--set", "pipeline.ratios=[1.0]", "--set", "pipeline.k=2",
       "--set", "pipeline.allocations=2", "--set", "pipeline.population=6", "--set", "pipeline.episodes=6",
       "--set", "pipeline.rounds=2", "--set", "pipeline.heldout_episodes=16", "--set", "pipeline.baseline_population=6", "-q"]


@pytest.mark.slow  # two whole pipelines with their reports: minutes on a 2-core CPU
def test_a_whole_run_on_two_processes_writes_what_one_process_writes(cache, tmp_path):
    """Stages 1-4, the baselines and the report (every figure, the GIF, index.html)."""
    one, two = tmp_path / "one", tmp_path / "two"
    [(code, err)] = finish([hdslc([*RUN, "--out", str(one)], cache=cache)], 1500)
    assert code == 0, err
    results = finish(launch([*RUN, "--out", str(two)], cache=cache), 1500)
    assert [c for c, _ in results] == [0, 0], results
    assert differences(one, two) == []
    assert (two / "report" / "best_R3_B3.gif").exists() and (two / "pipeline" / "R3_B3" / "rounds.npz").exists()
