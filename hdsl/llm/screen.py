"""Screen accepted candidates: compile them next to the shipped library, then
(when the simulator provides it) a quick small-scale evaluation of each.

``build_screen_table(dir)`` parses, checks and compiles the shipped heuristics
plus every ``*.hdsl`` in ``dir`` into one HeuristicTable, with a status per
candidate file. ``screen_candidates(table, cells, episodes, seed)`` runs the
evaluation through ``hdsl.runtime.sim.evaluate_table_homogeneous``; until the
simulator provides that function it raises ``SimulatorUnavailable`` with a
clear message.

The interface expected from the simulator (to be wired by the runtime)::

    evaluate_table_homogeneous(table, reds, blues, episodes, seed) -> sequence of float

the win rate of each program of ``table`` (in table order) when all ``blues``
defenders run it with its default parameters against ``reds`` attackers, over
``episodes`` episodes drawn from ``seed`` (the same episodes for every program).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from hdsl.dsl.diagnostics import render
from hdsl.dsl.errors import InternalError

MAX_CELL = 64
SIMULATOR_FUNCTION = "hdsl.runtime.sim.evaluate_table_homogeneous"


class SimulatorUnavailable(InternalError, RuntimeError):
    """The simulator does not (yet) provide the screening entry point."""


@dataclass(frozen=True)
class FileStatus:
    path: str
    status: str  # ok | rejected | clash | not-a-heuristic | unreadable
    names: tuple[str, ...] = ()
    detail: str = ""
    rendered: str = ""

    def to_json(self) -> dict:
        return {"path": self.path, "status": self.status, "names": list(self.names), "detail": self.detail, "rendered": self.rendered}


@dataclass
class ScreenBuild:
    table: object | None  # a HeuristicTable (shipped + good candidates), or None
    shipped: tuple[str, ...] = ()
    candidates: tuple[str, ...] = ()  # program names from the candidate directory, in the table
    files: list[FileStatus] = field(default_factory=list)
    error: str | None = None  # the table could not be built at all


@dataclass(frozen=True)
class ScreenRow:
    name: str
    origin: str  # "shipped" | "candidate"
    win_rates: tuple[float, ...]  # one per cell, in the order given


def parse_cells(text: str) -> list[tuple[int, int]]:
    """``"1x1,2x3"`` -> [(1, 1), (2, 3)]: (reds, blues) per cell. Raises ValueError."""
    cells = []
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)\s*[xX×]\s*(\d+)", part)
        if m is None:
            raise ValueError(f"expected cells like 1x1,2x3 (REDSxBLUES), got {part!r}")
        r, b = int(m.group(1)), int(m.group(2))
        if not (1 <= r <= MAX_CELL and 1 <= b <= MAX_CELL):
            raise ValueError(f"cell {part}: reds and blues must be between 1 and {MAX_CELL}")
        cells.append((r, b))
    if not cells:
        raise ValueError("no cells given")
    return cells


def candidate_files(directory: Path) -> list[Path]:
    return sorted(p for p in directory.glob("*.hdsl") if p.is_file())


def build_screen_table(directory: Path, library: bool = True) -> ScreenBuild:
    """Check every candidate file, then compile shipped + good candidates into one table."""
    from hdsl.compiler.table import HeuristicTable
    from hdsl.dsl.frontend import check_paths, check_sources, read_files
    from hdsl.heuristics import library_paths

    shipped = check_paths(library_paths() if library else [])
    shipped_progs, shipped_diags = shipped.programs, shipped.diagnostics
    if shipped_diags:  # pragma: no cover - the shipped library is tested to check
        return ScreenBuild(None, error="the shipped library does not check: " + shipped_diags[0].header())
    taken = {cp.name: cp.path for cp in shipped_progs}
    statuses: list[FileStatus] = []
    good = []
    for path in candidate_files(directory):
        items, io = read_files([path])
        if io:
            statuses.append(FileStatus(str(path), "unreadable", detail=io[0].message))
            continue
        progs, diags = check_sources(items)
        source = items[0][1]
        if diags:
            statuses.append(FileStatus(str(path), "rejected", detail=diags[0].message, rendered="\n".join(render(d, source) for d in diags)))
            continue
        heur = [cp for cp in progs if cp.kind == "heuristic"]
        if not heur:
            statuses.append(FileStatus(str(path), "not-a-heuristic", tuple(cp.name for cp in progs), "holds no defender heuristic"))
            continue
        clash = [cp.name for cp in heur if cp.name in taken]
        if clash:
            statuses.append(FileStatus(str(path), "clash", tuple(clash), f"'{clash[0]}' is already defined in {taken[clash[0]]}"))
            continue
        for cp in heur:
            taken[cp.name] = str(path)
        good.extend(heur)
        statuses.append(FileStatus(str(path), "ok", tuple(cp.name for cp in heur)))
    programs = list(shipped_progs) + good
    if not programs:
        return ScreenBuild(None, files=statuses, error="nothing to compile: no shipped heuristics and no good candidates")
    try:
        table = HeuristicTable(programs)
    except Exception as exc:  # noqa: BLE001 - a compiler bug must be reported, not crash the screen
        return ScreenBuild(None, files=statuses, error=f"compiling the table failed: {type(exc).__name__}: {exc}")
    return ScreenBuild(table, tuple(cp.name for cp in shipped_progs), tuple(cp.name for cp in good), statuses)


def screen_candidates(table, cells: Sequence[tuple[int, int]], episodes: int, seed: int,
                      candidates: Sequence[str] = (), config=None) -> list[ScreenRow]:
    """Win rate of every program of table in every (reds, blues) cell, on
    config (a SimConfig; default SimConfig()).

    Raises SimulatorUnavailable when the simulator does not provide
    evaluate_table_homogeneous (see the module docstring)."""
    try:
        from hdsl.runtime.sim import evaluate_table_homogeneous
    except ImportError as exc:
        raise SimulatorUnavailable(
            f"the simulator is not available yet: screening needs {SIMULATOR_FUNCTION}(table, reds, blues, episodes, seed) "
            f"({exc}). The candidates above were checked and compiled; evaluate them with the pipeline meanwhile."
        ) from None
    per_cell = []
    for reds, blues in cells:
        rates = [float(x) for x in evaluate_table_homogeneous(table, reds, blues, episodes, seed, config=config)]
        if len(rates) != len(table.names):
            raise RuntimeError(f"{SIMULATOR_FUNCTION} returned {len(rates)} win rates for {len(table.names)} programs")
        per_cell.append(rates)
    cand = set(candidates)
    return [
        ScreenRow(name, "candidate" if name in cand else "shipped", tuple(per_cell[c][i] for c in range(len(cells))))
        for i, name in enumerate(table.names)
    ]

