"""The launch values (flags, srun, mpirun), checked before anything starts; the
exit code of a lost process; the run-directory comparison the process tests use."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from hdsl.runtime import distributed
from hdsl.runtime.distributed import DistributedError, Launch, ProcessLostError, resolve

_spec = importlib.util.spec_from_file_location("distributed_rundirs", Path(__file__).with_name("rundirs.py"))
rundirs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(rundirs)

SLURM = {"SLURM_JOB_ID": "4242", "SLURM_STEP_NODELIST": "node[001-002]", "SLURM_NTASKS": "4", "SLURM_PROCID": "2",
         "SLURM_LOCALID": "0"}


def test_no_values_and_one_process_are_no_launch():
    assert resolve(environ={}) is None
    assert resolve(None, "1", None, environ={}) is None
    assert resolve(None, None, None, environ=dict(SLURM, SLURM_NTASKS="1", SLURM_PROCID="0")) is None


def test_flags_make_a_launch():
    got = resolve("127.0.0.1:5000", "2", "1", environ={}, connect_timeout="7", peer_timeout=9)
    assert got == Launch("127.0.0.1:5000", 2, 1, "flags", 7, 9)
    assert resolve("[::1]:5000", 3, 0, environ={}).coordinator == "[::1]:5000"


def test_srun_and_mpirun_need_no_flags():
    got = resolve(environ=SLURM)
    assert (got.coordinator, got.num_processes, got.process_id, got.source) == (None, 4, 2, "SLURM")
    ompi = {"OMPI_MCA_orte_hnp_uri": "1.2.3.4;tcp://10.0.0.1:5000", "OMPI_COMM_WORLD_SIZE": "2", "OMPI_COMM_WORLD_RANK": "1"}
    got = resolve(environ=ompi)
    assert (got.coordinator, got.num_processes, got.process_id, got.source) == (None, 2, 1, "Open MPI")
    got = resolve("head:6000", None, None, environ=SLURM)  # a flag wins over the launcher
    assert (got.coordinator, got.num_processes, got.process_id, got.source) == ("head:6000", 4, 2, "SLURM + flags")
    assert resolve(environ={"JAX_COORDINATOR_ADDRESS": "h:1"}, num_processes=2, process_id=0).coordinator == "h:1"


@pytest.mark.parametrize("values, named", [
    (("127.0.0.1:5000", "0", "0"), "--num-processes '0': expected a positive integer"),
    (("127.0.0.1:5000", "two", "0"), "--num-processes 'two'"),
    (("127.0.0.1:5000", "2", "5"), "--process-id 5: out of range for --num-processes 2"),
    (("127.0.0.1:5000", "2", "-1"), "--process-id '-1': expected an integer >= 0"),
    (("nonsense", "2", "0"), "--coordinator 'nonsense': expected HOST:PORT"),
    (("host:0", "2", "0"), "--coordinator 'host:0'"),
    (("host:70000", "2", "0"), "--coordinator 'host:70000'"),
    ((None, "2", "0"), "--coordinator is missing"),
    (("host:1", "2", None), "--process-id is missing"),
    (("host:1", None, "0"), "--num-processes is missing"),
    ((None, "1", "3"), "--process-id 3: out of range for --num-processes 1"),
])
def test_bad_or_missing_values_are_named(values, named):
    with pytest.raises(DistributedError) as err:
        resolve(*values, environ={})
    assert named in str(err.value)


def test_bad_launcher_values_name_the_variable():
    with pytest.raises(DistributedError, match="SLURM_NTASKS 'x'"):
        resolve(environ=dict(SLURM, SLURM_NTASKS="x"))
    with pytest.raises(DistributedError, match="--peer-timeout 0: expected a positive integer"):
        resolve("h:1", 2, 0, environ={}, peer_timeout=0)


@pytest.mark.parametrize("flags, named", [
    (["--num-processes", "0"], "--num-processes '0'"),
    (["--process-id", "5", "--num-processes", "2", "--coordinator", "127.0.0.1:5000"], "--process-id 5: out of range"),
    (["--coordinator", "nonsense", "--num-processes", "2", "--process-id", "0"], "--coordinator 'nonsense'"),
    (["--num-processes", "2", "--process-id", "1", "--coordinator", "h:1", "--connect-timeout", "soon"], "--connect-timeout 'soon'"),
])
@pytest.mark.parametrize("command", ["evolve", "run"])
def test_the_commands_stop_on_a_bad_value_before_any_work(tmp_path, capsys, monkeypatch, command, flags, named):
    from hdsl.cli import main

    for k in [k for k in __import__("os").environ if k.startswith(("SLURM_", "OMPI_"))] + ["JAX_COORDINATOR_ADDRESS"]:
        monkeypatch.delenv(k, raising=False)
    out = tmp_path / "never"
    code = main([command, "--out", str(out), "-q", *flags])
    err = capsys.readouterr().err
    assert code == 2 and named in err and "Traceback" not in err
    assert not out.exists() and not distributed.active()


def test_a_lost_process_exits_4_with_its_message():
    from hdsl.cli import exit_status

    assert exit_status(ProcessLostError("process 0 of 2: gone")) == (4, "process 0 of 2: gone")
    assert exit_status(DistributedError("bad")) == (2, "bad")
    assert distributed.lost_contact(ValueError("Gloo AllGather failed")) is None  # outside a launch: not ours to judge


def _run_dir(root: Path, rate: float, seconds: float, value: int) -> Path:
    (root / "stage1").mkdir(parents=True)
    (root / "stage1" / "r.json").write_text(json.dumps({"rate": rate, "seconds": seconds}))
    meta = np.frombuffer(json.dumps({"generation": 1}).encode(), np.uint8)
    np.savez(root / "stage1" / "c.npz", fitness=np.array([value, 1]), __meta__=meta)
    (root / "a.png").write_bytes(b"png")
    return root


def test_the_comparison_sees_every_difference_but_the_wall_clock(tmp_path):
    a = _run_dir(tmp_path / "a", 0.5, 1.0, 3)
    assert rundirs.differences(a, _run_dir(tmp_path / "b", 0.5, 99.0, 3)) == []  # only "seconds" differs
    assert rundirs.differences(a, _run_dir(tmp_path / "c", 0.25, 1.0, 3)) == ["differs: stage1/r.json"]
    assert rundirs.differences(a, _run_dir(tmp_path / "d", 0.5, 1.0, 4)) == ["differs: stage1/c.npz"]
    e = _run_dir(tmp_path / "e", 0.5, 1.0, 3)
    (e / "a.png").write_bytes(b"PNG")
    (e / "extra.json").write_text("{}")
    assert rundirs.differences(a, e) == [f"only in {e}: extra.json", "differs: a.png"]
    (a / "index.html").write_text("<p>Wall-clock 63 s. 16 held-out episodes</p>")
    (e / "index.html").write_text("<p>Wall-clock 177 s. 16 held-out episodes</p>")
    assert "differs: index.html" not in rundirs.differences(a, e)  # the report's wall time is masked
    (e / "index.html").write_text("<p>Wall-clock 177 s. 17 held-out episodes</p>")
    assert "differs: index.html" in rundirs.differences(a, e)  # nothing else is
