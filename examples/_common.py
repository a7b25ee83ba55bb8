"""Shared by the examples: where they write (a temp dir, or the path given on argv)."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path


def out_dir(name: str) -> Path:
    """``argv[1]`` if given (created), else a fresh temporary directory: never the repository."""
    if len(sys.argv) > 1:
        path = Path(sys.argv[1])
        path.mkdir(parents=True, exist_ok=True)
        return path
    return Path(tempfile.mkdtemp(prefix=f"hdsl-{name}-"))
