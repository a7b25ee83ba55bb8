"""Reading .hdsl inputs for the CLI: files, directories, the shipped library."""

from __future__ import annotations

from pathlib import Path

from hdsl.cli._common import UsageError


def collect(paths, builtin: bool = False, attackers: bool = False) -> list[str]:
    """Expand arguments into .hdsl files (directories recursively), in order."""
    out: list[str] = []
    if builtin:
        from hdsl.heuristics import library_paths

        out.extend(str(p) for p in library_paths())
    if attackers:
        from hdsl.heuristics import attacker_paths

        out.extend(str(p) for p in attacker_paths())
    for p in paths:
        path = Path(p)
        if path.is_dir():
            found = sorted(str(x) for x in path.rglob("*.hdsl"))
            if not found:
                raise UsageError(f"{p}: directory holds no .hdsl files")
            out.extend(found)
        elif path.exists():
            out.append(str(path))
        else:
            raise UsageError(f"{p}: no such file or directory")
    if not out:
        raise UsageError("no input files (give FILES, or --builtin for the shipped library)")
    from hdsl.api import unique_paths

    return unique_paths(out)  # a file named twice (--builtin and its folder) is read once


def write_atomic(path: str | Path, text: str) -> None:
    """Write via a temp file in the same directory and rename, so a reader never sees half a file."""
    from hdsl.runtime.storage import atomic_write_bytes

    try:
        atomic_write_bytes(path, text.encode("utf-8"))
    except OSError as exc:
        raise UsageError(f"{path}: cannot write: {exc.strerror or exc}") from None
