"""Fixtures of the differential tests: the bench simulators (loaded by path, since
bench/ is not a package) and the shipped tables, compiled once per session."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


def load_bench(name: str):
    """bench/<name>.py as module `name` (the bench scripts import each other by plain name)."""
    if name in sys.modules and getattr(sys.modules[name], "__file__", None) == str(BENCH / f"{name}.py"):
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def oo_sim():
    return load_bench("oo_sim")


@pytest.fixture(scope="session")
def numpy_sim():
    return load_bench("numpy_sim")


@pytest.fixture(scope="session")
def library():
    """(blue table of the 11 shipped heuristics, red table of the shipped attacker)."""
    from hdsl.compiler.table import build_table
    from hdsl.heuristics import library_paths
    from hdsl.runtime import sim

    return build_table(paths=library_paths()), sim.default_red_table()
