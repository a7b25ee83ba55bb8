"""Shared pieces of the run commands (evolve, run): config loading, tables, progress."""

from __future__ import annotations

import re
import sys

from hdsl.cli._common import UsageError

SET_HELP = "override one setting, TOML value syntax: --set ga.generations=4 --set stage1.reds=[1,3] (repeatable)"


def add_config_flags(p, default_out: str) -> None:
    p.add_argument("--preset", choices=("quick", "grid", "paper"), default="quick",
                   help="the settings to start from: quick (minutes), grid (the paper's whole Figure 5 grid, under an hour "
                        "on a 2-core CPU), paper (the paper's budget; days on a CPU) (default: quick)")
    p.add_argument("--config", metavar="FILE", help="a TOML file merged over the preset")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    p.add_argument("--seed", type=int, help="the seed (overrides the config's)")
    p.add_argument("--out", default=default_out, metavar="DIR", help=f"run directory (default: {default_out}); running again resumes it")
    p.add_argument("--heuristics", action="append", default=[], metavar="DIR", help="extra .hdsl heuristics folder (repeatable)")
    add_launch_flags(p)


def add_launch_flags(p) -> None:
    from hdsl.runtime.distributed import DEFAULT_CONNECT_TIMEOUT, DEFAULT_PEER_TIMEOUT

    g = p.add_argument_group("multi-process launch (jax.distributed; docs/scaling.md)",
                             "Start the same command once per process, each with its own --process-id; the work is "
                             "spread over every process's devices and process 0 writes --out, which every process must "
                             "see (a shared filesystem). Under srun or mpirun the three values come from the launcher.")
    g.add_argument("--coordinator", metavar="HOST:PORT", help="host of process 0 and a free port, the same for every process")
    g.add_argument("--num-processes", metavar="N", help="how many processes the launch has")
    g.add_argument("--process-id", metavar="I", help="this process's id, 0 .. N-1 (0 writes the run directory)")
    g.add_argument("--connect-timeout", metavar="S", default=DEFAULT_CONNECT_TIMEOUT,
                   help=f"seconds to wait for every process to connect (default: {DEFAULT_CONNECT_TIMEOUT})")
    g.add_argument("--peer-timeout", metavar="S", default=DEFAULT_PEER_TIMEOUT,
                   help=f"seconds of silence after which a process counts as dead (default: {DEFAULT_PEER_TIMEOUT})")


def load_config(args, ui=None):
    """The run's settings; also asks JAX for one CPU device per core (runtime/devices.py)
    before anything has started JAX, so the evaluation uses every core, turns on the
    persistent compilation cache (runtime/compile_cache.py), and joins a
    multi-process launch when the flags or the launcher's environment ask for one
    (runtime/distributed.py). Every value is checked before any work starts, and
    the paths (--heuristics, --config) before JAX is even imported."""
    check_paths(args)
    from hdsl.runtime import distributed
    from hdsl.runtime.compile_cache import use_compile_cache
    from hdsl.runtime.devices import use_cpu_cores
    from hdsl.runtime.runconfig import load_run_config

    launch = distributed.resolve(args.coordinator, args.num_processes, args.process_id,
                                 connect_timeout=args.connect_timeout, peer_timeout=args.peer_timeout)
    cfg = load_run_config(args.preset, args.config, args.overrides, args.seed)
    red_paths(cfg)  # an unknown attacker is a config error now, not after Stage 1 has started
    use_cpu_cores()  # DeviceConfigError, ConfigError: user errors, exit 2 (hdsl.cli.exit_status)
    use_compile_cache()  # CompileCacheError (HDSL_COMPILE_CACHE not writable): exit 2
    if launch is not None:
        distributed.start(launch, on_lost=_on_lost(args, ui))
        if ui is not None and not distributed.is_writer():  # one process prints (and writes)
            ui.quiet, ui.json = True, False
    return cfg


def check_paths(args) -> None:
    """Refuse a --heuristics folder or --config file that is not there, at once: the
    first thing a run command does, before the settings (and JAX) load."""
    from pathlib import Path

    from hdsl.cli._files import collect

    if getattr(args, "heuristics", None):
        collect(list(args.heuristics))  # UsageError: no such file or directory, or no .hdsl files in it
    config = getattr(args, "config", None)
    if config is not None and not Path(config).is_file():
        raise UsageError(f"--config {config}: {'is a directory, not a TOML file' if Path(config).is_dir() else 'no such file'}")


def _on_lost(args, ui):
    """What the peer watchdog does when another process stops answering: the message, exit 4."""
    import os

    from hdsl.runtime.distributed import EXIT_LOST

    def lost(message: str) -> None:
        sys.stderr.write(f"hdslc {args.command}: {message}\n")
        sys.stderr.flush()
        os._exit(EXIT_LOST)  # the main thread may be blocked in a collective: nothing else would end it

    return lost


def multi_process(command):
    """A run command that may be one process of a launch: a collective that fails
    because another process is gone becomes a ProcessLostError (exit 4, a clear
    message), and every process leaves the launch in order (distributed.finish)."""
    import functools

    @functools.wraps(command)
    def wrapped(args, ui):
        from hdsl.runtime import distributed

        ok, lost = False, None
        try:
            code = command(args, ui)
            ok = True
            return code
        except Exception as exc:
            lost = distributed.lost_contact(exc)
            if lost is not None:
                raise lost from None
            raise
        finally:
            distributed.finish(timeout=60.0 if ok else 10.0, lost=lost is not None)

    return wrapped


def red_paths(cfg) -> list[str]:
    """The attacker file the config names (sim.red_program: a shipped attacker's name or
    an .hdsl file; default the shipped default). Raises ConfigError naming the setting."""
    from pathlib import Path

    from hdsl.heuristics import DEFAULT_ATTACKER, attacker_path, attacker_paths
    from hdsl.runtime.config import ConfigError

    red = getattr(cfg.sim, "red_program", None) or DEFAULT_ATTACKER
    path = Path(red) if red.endswith(".hdsl") else attacker_path(red)
    if not path.is_file():
        shipped = ", ".join(p.stem for p in attacker_paths())
        what = f"no such file {red}" if red.endswith(".hdsl") else f"no shipped attacker '{red}' (shipped: {shipped})"
        raise ConfigError(f"sim.red_program: {what}; give a shipped attacker's name or an .hdsl file")
    return [str(path)]


def open_run_dir(out, cfg, blue, red):
    """The run directory, opened (or checked, when it exists) and config.json written;
    in a launch, by process 0, then checked by every process (runtime/storage.py)."""
    from hdsl.runtime.storage import open_run_shared

    manifest = {"table": blue.hash, "attacker": red.hash, "stage1_config": cfg.digest("seed", "sim", "ga", "stage1")}
    return open_run_shared(out, manifest, cfg.to_dict())


def load_tables(cfg, extra_dirs=()):
    """The blue table (shipped library + extra folders) and the red table (the configured attacker)."""
    from hdsl.cli._files import collect
    from hdsl.compiler.table import build_table
    from hdsl.dsl.diagnostics import DiagnosticError
    from hdsl.heuristics import library_paths

    paths = [str(p) for p in library_paths()]
    if extra_dirs:
        paths += collect(list(extra_dirs))
    try:
        blue = build_table(paths=paths)
        reds = build_table(paths=red_paths(cfg), kind="attacker")
    except DiagnosticError as exc:
        raise UsageError(f"the heuristics do not compile:\n{exc}") from None
    return blue, reds


def parse_cells(text: str):
    """'1-3x1-4' -> [(r, b)...]; '2x3' one cell; '1-5x8' a column."""
    m = re.fullmatch(r"\s*(\d+)(?:-(\d+))?\s*x\s*(\d+)(?:-(\d+))?\s*", text or "")
    if not m:
        raise UsageError(f"--cells {text!r}: expected REDSxBLUES with ranges, e.g. 1-3x1-4 or 2x3")
    r0, r1, b0, b1 = m.group(1), m.group(2) or m.group(1), m.group(3), m.group(4) or m.group(3)
    r0, r1, b0, b1 = int(r0), int(r1), int(b0), int(b1)
    if not (1 <= r0 <= r1 and 1 <= b0 <= b1):
        raise UsageError(f"--cells {text!r}: ranges must be increasing and start at 1 or more")
    return (r0, r1), (b0, b1)
