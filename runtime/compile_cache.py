"""JAX's persistent compilation cache for the simulating commands.

The simulator is one large XLA program per team shape (the whole heuristic
table inlined into each step), and compiling it takes 5-10 s on a laptop CPU,
a third of a quick run. XLA's output depends only on the program and the
compiler's settings, so it can be kept on disk and reused by the next run:
JAX's persistent compilation cache does that, keyed by the program's HLO, the
compile options, the XLA flags, the devices and the jax/jaxlib versions, so a
changed table, config shape, flag or JAX version misses and recompiles. The
cached executable is the one XLA would build, so results are bit-identical
with and without it (tests/runtime/test_compile_cache.py).

Where: ``HDSL_COMPILE_CACHE`` names the folder; unset, it is
``$XDG_CACHE_HOME/hdsl/xla`` (``~/.cache/hdsl/xla``); ``off`` (or ``0``,
``none``, ``false``, ``no``, or empty) turns it off. A user who configured JAX's own cache
(``JAX_COMPILATION_CACHE_DIR`` or ``jax.config``) keeps it: nothing changes.
Every program is written (``MIN_COMPILE_S`` = 0): the simulator, and the
twenty-odd small eager programs a run compiles, which are quicker to read back
than to compile again. The folder is kept under ``MAX_BYTES`` (JAX evicts the
least recently used entries).

JAX treats a cache folder as trusted code: share one only with people you
trust (JAX's own warning). An unreadable or corrupt entry is a miss (JAX warns
and compiles), never a wrong result.
"""

from __future__ import annotations

import os
from pathlib import Path

from hdsl.dsl.errors import UserError

ENV = "HDSL_COMPILE_CACHE"
OFF = ("off", "0", "none", "false", "no")
MIN_COMPILE_S = 0.0
MAX_BYTES = 2 * 1024**3


class CompileCacheError(UserError, ValueError):
    """HDSL_COMPILE_CACHE names a folder that cannot be created or written."""


def default_dir(environ=None) -> Path:
    """``$XDG_CACHE_HOME/hdsl/xla``, or ``~/.cache/hdsl/xla``."""
    environ = os.environ if environ is None else environ
    base = environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "hdsl" / "xla"


def requested_dir(environ=None) -> Path | None:
    """The folder HDSL_COMPILE_CACHE asks for (default_dir when unset), or None when off."""
    environ = os.environ if environ is None else environ
    raw = environ.get(ENV)
    if raw is None:
        return default_dir(environ)
    if raw.strip().lower() in OFF or raw.strip() == "":
        return None
    return Path(raw).expanduser()


def _writable(folder: Path) -> str | None:
    """None if `folder` exists (or was made) and takes a file; else why not."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def use_compile_cache(environ=None) -> Path | None:
    """Turn on JAX's persistent compilation cache (see the module doc); call it
    before the first compilation. Returns the folder in use, or None where nothing
    was turned on: the cache is off, the user configured JAX's cache already, or
    the default folder cannot be written (then the run just compiles). A folder
    set in HDSL_COMPILE_CACHE that cannot be written raises CompileCacheError."""
    environ = os.environ if environ is None else environ
    import jax

    if environ.get("JAX_COMPILATION_CACHE_DIR") or jax.config.jax_compilation_cache_dir:
        return None
    folder = requested_dir(environ)
    if folder is None:
        return None
    why = _writable(folder)
    if why is not None:
        if environ.get(ENV) is None:
            return None  # the default folder: a read-only home just means no cache
        raise CompileCacheError(f"{ENV}={environ[ENV]!r}: cannot write the compilation cache there ({why}); "
                                f"give a writable folder, or {ENV}=off")
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)
    return folder
