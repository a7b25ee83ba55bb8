"""Run directories: atomic writes, checkpoints, and provenance checks.

Every file is written to a temporary name in the same directory, fsynced and
renamed over the target, so a killed process leaves either the old file or the
new one, never half of one. In a multi-process launch only process 0 writes
(runtime/distributed.py); the others compute the same bytes and skip the write.
Reading validates: a corrupt or foreign file is a
`StorageError` with a clear message, and nothing earlier is deleted.
"""

from __future__ import annotations

import errno
import io
import json
import os
import stat
import tempfile
import threading
import zipfile
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from hdsl.dsl.errors import UserError
from hdsl.runtime.distributed import is_writer

FORMAT = "hdsl-run/1"


class StorageError(UserError):
    """A run directory or artifact that cannot be used as it is."""


_UMASK_LOCK = threading.Lock()


def _umask() -> int:
    """The process's umask (reading it means setting it: done under a lock, and put back at once)."""
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def _not_a_directory(folder: Path) -> Path | None:
    """The first existing ancestor of `folder` (itself included) that is not a directory, if any."""
    for p in (folder, *folder.parents):
        if p.exists() or p.is_symlink():
            return None if p.is_dir() else p
    return None


def atomic_write_bytes(path, data: bytes) -> None:
    """Write via a temp file in the same directory, fsync, then rename over the
    target: a reader (or a crash) never sees half a file. A symlink is written
    through (its target is replaced, the link stays); a file that exists keeps
    its mode, a new one gets the umask's (0644 under umask 022), folders made on
    the way too (0755). Raises OSError (NotADirectoryError when a folder on the
    way is a file)."""
    path = Path(os.path.realpath(path)) if Path(path).is_symlink() else Path(path)
    blocker = _not_a_directory(path.parent)
    if blocker is not None:
        raise NotADirectoryError(errno.ENOTDIR, f"{blocker} is not a directory", str(blocker))
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        mode = 0o666 & ~_umask()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=str(path.parent))
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), mode)  # mkstemp makes 0600 whatever the umask
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _write_bytes(path: Path, data: bytes) -> None:
    if not is_writer():  # another process of a multi-process launch writes the run directory
        return
    try:
        atomic_write_bytes(path, data)
    except NotADirectoryError as exc:
        raise StorageError(f"{path}: cannot write: {exc.strerror} (earlier results are untouched)") from None
    except OSError as exc:
        raise StorageError(f"{path}: cannot write: {exc.strerror or exc} (earlier results are untouched)") from None


def write_json(path, obj: Any) -> None:
    _write_bytes(Path(path), (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode())


def write_text(path, text: str) -> None:
    _write_bytes(Path(path), text.encode())


def check_folder(folder) -> None:
    """Raise StorageError when `folder`, or a folder above it, exists as something other than a directory."""
    blocker = _not_a_directory(Path(folder))
    if blocker is not None:
        raise StorageError(f"{folder}: cannot write there: {blocker} is not a directory")


def read_json(path) -> Any:
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise StorageError(f"{path}: missing") from None
    except NotADirectoryError:
        raise StorageError(f"{path}: cannot read: {_not_a_directory(path.parent)} is not a directory") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise StorageError(f"{path}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise StorageError(f"{path}: corrupt JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None


def write_arrays(path, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> None:
    """An .npz of named arrays plus a JSON metadata entry, written atomically."""
    buf = io.BytesIO()
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    payload["__meta__"] = np.frombuffer(json.dumps(dict(meta), sort_keys=True).encode(), dtype=np.uint8)
    np.savez(buf, **payload)
    _write_bytes(Path(path), buf.getvalue())


#: What each .npz of a run directory is, and how to recover from a corrupt one (nothing is deleted for you).
_ARTIFACTS = {
    "library.npz": ("cell library", "delete that cell's folder {folder} and run again to recompute the cell"),
    "checkpoint.npz": ("GA checkpoint", "delete it and run again to restart that cell's GA from generation 0"),
    "rounds.npz": ("Stage 3/4 checkpoint", "delete it and run again to redo that scenario's rounds"),
}


def read_arrays(path) -> tuple[dict[str, np.ndarray], dict]:
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise StorageError(f"{path}: missing") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError) as exc:
        what, recover = _ARTIFACTS.get(path.name, ("checkpoint", "delete it to recompute it"))
        raise StorageError(f"{path}: corrupt {what} ({type(exc).__name__}: {exc}); "
                           f"{recover.format(folder=path.parent)}") from None
    if "__meta__" not in arrays:
        raise StorageError(f"{path}: not an hdsl checkpoint (no metadata)")
    try:
        meta = json.loads(arrays.pop("__meta__").tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise StorageError(f"{path}: corrupt checkpoint metadata") from None
    return arrays, meta


def open_run(directory, manifest: Mapping[str, Any]) -> Path:
    """Create a run directory, or check an existing one was made with the same
    table and config (the keys of `manifest` that matter: compared exactly)."""
    d = Path(directory)
    mf = d / "run.json"
    if mf.exists():
        have = read_json(mf)
        if not isinstance(have, dict) or have.get("format") != FORMAT:
            raise StorageError(f"{mf}: not an hdsl run directory (format {have.get('format') if isinstance(have, dict) else '?'})")
        for key, want in manifest.items():
            if have.get(key) != want:
                raise StorageError(
                    f"{d}: this run directory was made with a different {key.replace('_', ' ')} "
                    f"({str(have.get(key))[:16]}… vs {str(want)[:16]}…); use another --out, or delete it to start afresh"
                )
        return d
    if d.exists() and any(d.iterdir()):
        raise StorageError(f"{d}: exists and is not an hdsl run directory; refusing to write into it")
    write_json(mf, {"format": FORMAT, **manifest})
    return d


def open_run_shared(directory, manifest: Mapping[str, Any], config: Any = None) -> Path:
    """`open_run` (then config.json, when given) for a run of one process or of a
    multi-process launch. In a launch process 0 creates or checks the directory
    first and the others check it after, so no process reads it half-made; a
    process that cannot see what process 0 wrote (the directory is not on a
    shared filesystem) stops every process with that message."""
    from hdsl.runtime import distributed

    def step() -> Path:
        d = open_run(directory, manifest)
        if config is not None:
            write_json(d / "config.json", config)
        return d

    def sees() -> str | None:
        mf = Path(directory) / "run.json"
        if mf.is_file():
            return None
        return (f"process {distributed.process_index()} cannot see {mf}, which process 0 wrote: the run directory must be "
                f"on a filesystem every process of the launch shares")

    return distributed.writer_first(step, sees)
