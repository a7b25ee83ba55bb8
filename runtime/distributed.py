"""Several processes, one run: JAX's multi-controller runtime (`jax.distributed`).

Every process of a launch runs the same program on the same inputs (SPMD). JAX
joins their devices into one global device set; the simulator's mesh is built
from `jax.devices()` (all processes' devices, runtime/sim.py), so each
population evaluation deals its work list over every device of every process,
and the outcomes are gathered back to every process inside the same compiled
program. Everything outside the simulator (the GA in NumPy, the DP, the
statistics) is computed by every process identically, so no other data moves.

What this module adds around `jax.distributed.initialize`:

* `resolve`: the launch from flags (`--coordinator HOST:PORT --num-processes N
  --process-id I`) or from the environments JAX detects itself (SLURM's srun,
  Open MPI's mpirun), validated with located messages before anything starts.
* `start`: initialises with bounded waits. JAX stops a process (abort, exit 134)
  when its own connect deadline passes, with a message about "another task";
  `start` waits in a helper thread and, `connect_timeout` seconds in, raises a
  `DistributedError` saying who was waited for, before JAX's deadline (set 30 s
  later) is reached.
* A peer watchdog: with JAX's recoverability on (`jax_enable_recoverability`),
  a process that dies makes the collectives of the others fail at once (Gloo:
  "connection closed by peer"), which `lost_contact` turns into a
  `ProcessLostError`; a process that hangs or whose host vanishes stops sending
  heartbeats, and the watchdog thread (the coordination service's live-task
  query) reports it within `peer_timeout` seconds. Where this JAX lacks that
  query, recoverability is left off and JAX's own heartbeat check stops the
  survivors (its message, exit 134) within `peer_timeout` seconds.
* One writer: process 0 writes the run directory (`is_writer`; runtime/storage.py
  skips every write elsewhere). `writer_first` runs a step on process 0 first and
  shares its failure, so all processes stop with the same message.
* `finish`: a bounded exit barrier on every path, so the coordinator (process 0,
  which hosts JAX's coordination service) leaves last.

A coordinator that dies takes the coordination service with it: JAX stops the
other processes at once with its own message ("the leader task was
preempted/died"), exit 134. docs/scaling.md has the whole picture.
"""

from __future__ import annotations

import os
import re
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable, Mapping

from hdsl.dsl.errors import UserError

EXIT_LOST = 4  # the exit code of a process that lost another process of its launch (hdsl.cli)
DEFAULT_CONNECT_TIMEOUT = 120
DEFAULT_PEER_TIMEOUT = 60
_JAX_GRACE = 30  # JAX's own connect deadline is this much later than ours


class DistributedError(UserError):
    """A multi-process launch that cannot start: a bad or missing value, no coordinator."""


class ProcessLostError(DistributedError):
    """Another process of the launch died or stopped answering."""

    exit_code = EXIT_LOST


@dataclass(frozen=True)
class Launch:
    """One process's place in a launch. None: JAX detects it (SLURM, Open MPI)."""

    coordinator: str | None
    num_processes: int
    process_id: int
    source: str  # "flags", "SLURM", "Open MPI" or a mix ("flags + SLURM")
    connect_timeout: int = DEFAULT_CONNECT_TIMEOUT
    peer_timeout: int = DEFAULT_PEER_TIMEOUT

    def describe(self) -> str:
        where = self.coordinator or f"the coordinator {self.source} names"
        return f"process {self.process_id} of {self.num_processes} (coordinator {where})"


# ---------------------------------------------------------------- resolving the launch

_ADDRESS = re.compile(r"(?:\[(?P<v6>[0-9A-Fa-f:.]+)\]|(?P<host>[A-Za-z0-9_.\-]+)):(?P<port>[0-9]{1,5})")


def _integer(raw, what: str, low: int) -> int:
    try:
        value = int(str(raw).strip())
    except ValueError:
        value = None
    if value is None or value < low:
        kind = "a positive integer" if low == 1 else "an integer >= 0"
        raise DistributedError(f"{what} {raw!r}: expected {kind}")
    return value


def check_address(raw: str, what: str = "--coordinator") -> str:
    """HOST:PORT (or [IPv6]:PORT) with a port in 1..65535; returned as given."""
    m = _ADDRESS.fullmatch(str(raw).strip())
    if not m or not 1 <= int(m.group("port")) <= 65535:
        raise DistributedError(f"{what} {raw!r}: expected HOST:PORT, e.g. 10.0.0.1:8476 or node001:8476 "
                               f"(the host of process 0 and a free port, 1-65535)")
    return str(raw).strip()


def _cluster(environ: Mapping[str, str]) -> tuple[str, str, str] | None:
    """(name, process-count variable, process-id variable) of the launcher JAX
    would detect here, when it started more than one process; else None. The
    tests are JAX's own (jax._src.clusters: SlurmCluster, OmpiCluster)."""
    if all(v in environ for v in ("SLURM_JOB_ID", "SLURM_STEP_NODELIST", "SLURM_NTASKS", "SLURM_PROCID", "SLURM_LOCALID")):
        return "SLURM", "SLURM_NTASKS", "SLURM_PROCID"
    if "OMPI_MCA_orte_hnp_uri" in environ:
        return "Open MPI", "OMPI_COMM_WORLD_SIZE", "OMPI_COMM_WORLD_RANK"
    return None


def resolve(coordinator: str | None = None, num_processes=None, process_id=None, *, environ: Mapping[str, str] | None = None,
            connect_timeout=None, peer_timeout=None) -> Launch | None:
    """The launch this process belongs to, or None for a single process.

    Explicit values win; missing ones come from the launcher's environment (srun:
    SLURM_NTASKS / SLURM_PROCID, and JAX derives the coordinator from the node
    list; mpirun: OMPI_COMM_WORLD_SIZE / _RANK), or JAX_COORDINATOR_ADDRESS for the
    coordinator. One process in all (N = 1) is no launch. Raises DistributedError,
    naming the flag or variable, for a bad or missing value."""
    environ = os.environ if environ is None else environ
    cluster = _cluster(environ)
    sources = set()
    n = pid = None
    if num_processes is not None:
        n, sources = _integer(num_processes, "--num-processes", 1), sources | {"flags"}
    elif cluster and environ.get(cluster[1]):
        n, sources = _integer(environ[cluster[1]], cluster[1], 1), sources | {cluster[0]}
    if process_id is not None:
        pid, sources = _integer(process_id, "--process-id", 0), sources | {"flags"}
    elif cluster and environ.get(cluster[2]) and (n or 0) > 1:
        pid, sources = _integer(environ[cluster[2]], cluster[2], 0), sources | {cluster[0]}
    address = None
    if coordinator is not None:
        address, sources = check_address(coordinator), sources | {"flags"}
    elif environ.get("JAX_COORDINATOR_ADDRESS"):
        address = check_address(environ["JAX_COORDINATOR_ADDRESS"], "JAX_COORDINATOR_ADDRESS")
    if n is None and pid is None and address is None:
        return None
    if n is None:
        raise DistributedError("--num-processes is missing: a multi-process launch needs --coordinator HOST:PORT, "
                               "--num-processes N and --process-id I (or srun / mpirun, which set all three)")
    if n == 1:
        if pid not in (None, 0):
            raise DistributedError(f"--process-id {pid}: out of range for --num-processes 1 (process ids run 0 .. N-1)")
        return None
    if pid is None:
        raise DistributedError(f"--process-id is missing: each of the {n} processes needs its own, 0 .. {n - 1}")
    if pid >= n:
        raise DistributedError(f"--process-id {pid}: out of range for --num-processes {n} (process ids run 0 .. {n - 1})")
    if address is None and cluster is None:
        raise DistributedError("--coordinator is missing: give HOST:PORT of process 0 (the same on every process)")
    return Launch(address, n, pid, " + ".join(sorted(sources)) or "flags",
                  _integer(DEFAULT_CONNECT_TIMEOUT if connect_timeout is None else connect_timeout, "--connect-timeout", 1),
                  _integer(DEFAULT_PEER_TIMEOUT if peer_timeout is None else peer_timeout, "--peer-timeout", 1))


# ---------------------------------------------------------------- starting

@dataclass
class _State:
    launch: Launch
    client: object = None
    watchdog: threading.Thread | None = None
    finishing: threading.Event | None = None


_STATE: _State | None = None  # while in a launch (start .. finish)
_ROLE = (0, 1)  # (process id, process count) of the launch this process joined; kept after finish


def active() -> bool:
    """True in a process of a multi-process launch (after `start`, before `finish`)."""
    return _STATE is not None


def process_index() -> int:
    return _ROLE[0]


def process_count() -> int:
    return _ROLE[1]


def is_writer() -> bool:
    """Whether this process writes the run directory: process 0, or the only process."""
    return _ROLE[0] == 0


def _default_on_lost(message: str) -> None:
    sys.stderr.write(message + "\n")
    sys.stderr.flush()
    os._exit(EXIT_LOST)


def start(launch: Launch | None, on_lost: Callable[[str], None] | None = None) -> None:
    """Join the launch (`jax.distributed.initialize`), before anything starts JAX.

    Waits at most launch.connect_timeout seconds for every process to connect,
    then raises DistributedError. on_lost(message) is called (from the watchdog
    thread) when another process stops answering; it must end the process (the
    main thread may be blocked in a collective); default: print the message and
    exit with EXIT_LOST. A second call with the same launch does nothing."""
    global _STATE
    if launch is None:
        return
    if _STATE is not None:
        if _STATE.launch != launch:
            raise DistributedError(f"this process already joined a launch as {_STATE.launch.describe()}")
        return
    import jax
    from jax._src import distributed as jax_distributed

    if jax_distributed.global_state.client is not None:
        raise DistributedError("jax.distributed is already initialised in this process; start the launch through hdsl only")
    try:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")  # CPU collectives across processes
    except (AttributeError, ValueError):  # an older JAX: gloo is its only choice
        pass
    watch = _can_watch(jax_distributed)
    if watch:
        jax.config.update("jax_enable_recoverability", True)
    failure: list[BaseException] = []

    def connect():
        try:
            jax.distributed.initialize(launch.coordinator, launch.num_processes, launch.process_id,
                                       initialization_timeout=launch.connect_timeout + _JAX_GRACE,
                                       heartbeat_timeout_seconds=launch.peer_timeout)
        except BaseException as exc:  # noqa: BLE001 - reported by the waiting thread
            failure.append(exc)

    worker = threading.Thread(target=connect, name="hdsl-connect", daemon=True)
    worker.start()
    worker.join(launch.connect_timeout)
    if worker.is_alive():
        if launch.process_id == 0:
            raise DistributedError(
                f"{launch.describe()}: not every process connected within {launch.connect_timeout} s; start all "
                f"{launch.num_processes} (process ids 0 .. {launch.num_processes - 1}) with the same --coordinator "
                f"(--connect-timeout to wait longer)")
        raise DistributedError(
            f"{launch.describe()}: no answer from the coordinator within {launch.connect_timeout} s; process 0 "
            f"runs it: is it started, and is {launch.coordinator or 'its address'} its host and a free port? "
            f"(--connect-timeout to wait longer)")
    if failure:
        raise DistributedError(f"{launch.describe()}: cannot join the launch: {_first_line(failure[0])}") from None
    global _ROLE
    _STATE = _State(launch, jax_distributed.global_state.client, finishing=threading.Event())
    _ROLE = (launch.process_id, launch.num_processes)
    if jax.process_count() != launch.num_processes:  # pragma: no cover - JAX guarantees this
        raise DistributedError(f"JAX sees {jax.process_count()} processes, not {launch.num_processes}")
    if watch:
        _STATE.watchdog = threading.Thread(target=_watch, args=(_STATE, on_lost or _default_on_lost),
                                           name="hdsl-peer-watchdog", daemon=True)
        _STATE.watchdog.start()


def _can_watch(jax_distributed) -> bool:
    """Whether this JAX's coordination client can list the live processes (the
    watchdog's query) and has the recoverability switch."""
    from jax._src.lib import _jax

    return (hasattr(getattr(_jax, "DistributedRuntimeClient", None), "get_live_nodes")
            and hasattr(jax_distributed, "_ENABLE_RECOVERABILITY"))


def _watch(state: _State, on_lost: Callable[[str], None]) -> None:
    """Ask the coordination service which processes are alive, about once a second.
    The query returns when every live process has asked, or when the service
    gives up on one (no heartbeat for peer_timeout seconds)."""
    launch = state.launch
    ids = list(range(launch.num_processes))
    while not state.finishing.wait(1.0):
        try:
            live = state.client.get_live_nodes(ids)
        except Exception as exc:  # noqa: BLE001 - any failure of the query means the service is gone
            if state.finishing.is_set():
                return
            on_lost(lost_message(f"the coordination service stopped answering ({_first_line(exc)})"))
            return
        if state.finishing.is_set():
            return
        missing = sorted(set(ids) - set(live))
        if missing:
            which = ", ".join(str(i) for i in missing)
            on_lost(lost_message(f"process {which} stopped answering for {launch.peer_timeout} s (dead, hung or unreachable)"))
            return


def lost_message(what: str) -> str:
    launch = _STATE.launch if _STATE else None
    me = launch.describe() if launch else "this process"
    return (f"{me}: {what}. Stopping. Every finished checkpoint is in the run directory: start all processes "
            f"again with the same command (or one process without the launch flags) to resume.")


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)[:300]


_COLLECTIVE_FAILURE = re.compile(r"gloo|nccl|connection (closed|reset|refused)|unavailable|deadline.?exceeded|"
                                 r"coordination service|peer", re.IGNORECASE)


def lost_contact(exc: BaseException) -> ProcessLostError | None:
    """The ProcessLostError for an exception that a collective raised because another
    process is gone (JAX reports it as a runtime error from Gloo or NCCL); None
    for any other exception, and always None outside a launch."""
    if _STATE is None or isinstance(exc, UserError) or not isinstance(exc, (RuntimeError, ValueError)):
        return None
    if not _COLLECTIVE_FAILURE.search(str(exc)):
        return None
    return ProcessLostError(lost_message(f"a collective failed: another process is gone ({_first_line(exc)})"))


# ---------------------------------------------------------------- agreeing

def all_ok(ok: bool) -> list[bool]:
    """Every process's `ok`, in process order (one small all-gather); [ok] alone."""
    if _STATE is None:
        return [bool(ok)]
    import numpy as np
    from jax.experimental import multihost_utils

    flags = multihost_utils.process_allgather(np.array([1 if ok else 0], np.int32))
    return [bool(x) for x in np.asarray(flags).reshape(-1)]


def _broadcast_text(text: str | None) -> str | None:
    """Process 0's text (or None) on every process."""
    import numpy as np
    from jax.experimental import multihost_utils

    data = np.frombuffer((text or "").encode()[:4000], np.uint8)
    head = multihost_utils.broadcast_one_to_all(np.array([-1 if text is None else len(data)], np.int32))
    size = int(np.asarray(head)[0])
    if size < 0:
        return None
    body = multihost_utils.broadcast_one_to_all(np.pad(data, (0, 4000 - len(data))))
    return bytes(np.asarray(body, np.uint8)[:size]).decode(errors="replace")


def writer_first(step: Callable[[], object], shared: Callable[[], str | None] | None = None):
    """Run `step` on process 0 first (it may create files), then on the others
    (where writes are skipped, so it only checks), and return its result.

    A UserError on process 0 stops every process with the same message. Then
    `shared()`, if given, runs on every process: None when this process sees what
    process 0 made, else a message; if any process fails it, every one raises."""
    if _STATE is None:
        return step()
    error = None
    result = None
    if is_writer():
        try:
            result = step()
        except UserError as exc:
            error = exc
    text = _broadcast_text(None if error is None else str(error))
    if text is not None:
        if error is not None:
            raise error
        raise DistributedError(text)
    if not is_writer():
        result = step()
    problem = shared() if shared is not None else None
    flags = all_ok(problem is None)
    if not all(flags):
        bad = ", ".join(str(i) for i, f in enumerate(flags) if not f)
        raise DistributedError(problem or f"process {bad} of {len(flags)} failed the same check: see its message")
    return result


def barrier(name: str) -> None:
    """Wait for every process (a device collective, so a dead peer is an error here)."""
    if _STATE is None:
        return
    from jax.experimental import multihost_utils

    multihost_utils.sync_global_devices(name)


def finish(timeout: float = 30.0, lost: bool = False) -> None:
    """Leave the launch in order: every process meets at a barrier of the
    coordination service (at most `timeout` s, so a process that is gone costs no
    more), then the others disconnect and process 0, which hosts the service,
    waits (at most `timeout` s) for them to go before it does. lost: a process is
    known to be gone, so nobody is waited for. Without the watchdog (an older JAX)
    this is JAX's own shutdown, whose barrier does the same."""
    global _STATE
    state = _STATE
    if state is None:
        return
    _STATE = None
    state.finishing.set()
    import jax

    if state.watchdog is None:
        try:
            jax.distributed.shutdown()
        except Exception:  # noqa: BLE001 - leaving anyway
            pass
        return
    launch, client = state.launch, state.client
    ids = list(range(launch.num_processes))
    if lost:
        timeout = 0.0
    else:
        try:
            client.wait_at_barrier("hdsl-finish", int(timeout * 1000))
        except Exception:  # noqa: BLE001 - a process is gone: leave anyway
            pass
    if launch.process_id != 0:
        try:
            jax.distributed.shutdown()
        except Exception:  # noqa: BLE001
            pass
    else:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if len(client.get_live_nodes(ids)) <= 1:
                    break
            except Exception:  # noqa: BLE001
                break
            time.sleep(0.05)
        try:
            jax.distributed.shutdown()
        except Exception:  # noqa: BLE001
            pass


__all__ = ["DEFAULT_CONNECT_TIMEOUT", "DEFAULT_PEER_TIMEOUT", "EXIT_LOST", "DistributedError", "Launch", "ProcessLostError",
           "active", "all_ok", "barrier", "check_address", "finish", "is_writer", "lost_contact", "lost_message",
           "process_count", "process_index", "resolve", "start", "writer_first"]
