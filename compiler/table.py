"""The HeuristicTable: an ordered, content-hashed set of compiled programs.

The runtime sees only this object: names, parameter specs, gene slot counts,
the hash that names its results on disk, and one pure function `act`.
"""

from __future__ import annotations

import types
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from hdsl.compiler import codegen
from hdsl.dsl.checker import CheckedProgram
from hdsl.dsl.errors import UserError
from hdsl.dsl.diagnostics import DiagnosticError
from hdsl.dsl.frontend import check_paths, check_sources, read_files


@dataclass(frozen=True)
class ParamSpec:
    name: str
    type: str  # "float" | "int"
    lo: float | int
    hi: float | int
    default: float | int

    def decode(self, int_gene: int | None = None, float_gene: float | None = None):
        """The value a gene stands for, as the compiled code computes it."""
        if self.type == "int":
            return int(self.lo) + abs(int(int_gene)) % (int(self.hi) - int(self.lo) + 1)
        u = min(max(float(float_gene), 0.0), 1.0)
        return self.lo + (self.hi - self.lo) * u


class HeuristicTable:
    """Compiled programs of one kind ("heuristic" or "attacker"), in a fixed order."""

    def __init__(self, programs: Sequence[CheckedProgram], source: str | None = None):
        self.programs = tuple(programs)
        self.source = source if source is not None else codegen.module_source(list(self.programs))
        self.kind = self.programs[0].kind
        self.names = tuple(cp.name for cp in self.programs)
        self.params = tuple(
            tuple(ParamSpec(*spec) for spec in codegen.param_specs(cp)) for cp in self.programs
        )
        self.n_int, self.n_float = codegen.slot_counts(list(self.programs))
        self.hash = codegen.table_hash(list(self.programs))
        self.paths = tuple(cp.path for cp in self.programs)
        self._module = _load_module(self.source, self.hash)
        self.act = self._module.act
        self.batch_last = self._module.BATCH_LAST  # act takes batch-last views too
        self.functions = self._module.PROGRAMS

    def __len__(self) -> int:
        return len(self.programs)

    def __hash__(self) -> int:
        return hash(self.hash)

    def __eq__(self, other) -> bool:
        return isinstance(other, HeuristicTable) and other.hash == self.hash

    def __repr__(self) -> str:
        return f"HeuristicTable({self.kind}, {list(self.names)}, hash={self.hash[:12]})"

    def index(self, name: str) -> int:
        return self.names.index(name)

    def subset(self, names: Sequence[str]) -> "HeuristicTable":
        return HeuristicTable([self.programs[self.index(n)] for n in names])

    def decode_params(self, hid: int, igenes, fgenes) -> dict:
        """The parameter values one agent's genes stand for."""
        out = {}
        ni = nf = 0
        for spec in self.params[hid]:
            if spec.type == "int":
                out[spec.name] = spec.decode(int_gene=int(igenes[ni]))
                ni += 1
            else:
                out[spec.name] = spec.decode(float_gene=float(fgenes[nf]))
                nf += 1
        return out


def _load_module(source: str, thash: str) -> types.ModuleType:
    """Execute generated code (derived identifiers and numbers only) as a module."""
    module = types.ModuleType(f"hdsl_table_{thash[:12]}")
    code = compile(source, f"<hdsl table {thash[:12]}>", "exec")
    exec(code, module.__dict__)  # noqa: S102 - our own generated code, never user text
    return module


def build_table(paths: Sequence[str | Path] = (), sources: Sequence[tuple[str, str]] = (), kind: str = "heuristic") -> HeuristicTable:
    """Compile files and/or (path, text) sources into a table of programs of one kind.

    The front end is ``dsl.frontend.check_paths``. Raises DiagnosticError with
    every diagnostic when anything fails to check."""
    check_kind(kind)
    front = check_paths(paths, sources)
    if front.diagnostics:
        raise DiagnosticError(list(front.diagnostics), dict(front.sources))
    return HeuristicTable(programs_of_kind(front.programs, kind, list(front.sources)))


#: The kinds of program a table holds, and what each is.
KINDS = {"heuristic": "defender heuristics", "attacker": "attackers"}


def check_kind(kind) -> str:
    """`kind` when it is a kind of program ("heuristic" or "attacker"); else UserError."""
    if kind not in KINDS:
        raise UserError(f"kind must be 'heuristic' (defenders) or 'attacker', got {kind!r}")
    return kind


def programs_of_kind(programs: Sequence[CheckedProgram], kind: str, files: Sequence[str]) -> list[CheckedProgram]:
    """The programs of one kind; a UserError naming the files read and the kinds they hold when there is none."""
    chosen = [cp for cp in programs if cp.kind == kind]
    if chosen:
        return chosen
    shown = ", ".join(files[:3]) + (f" and {len(files) - 3} more" if len(files) > 3 else "")
    found = sorted({cp.kind for cp in programs})
    held = f"they hold only {' and '.join(KINDS[k] for k in found)}" if found else "they hold no program"
    where = f"the {len(files)} file{'s' * (len(files) != 1)} read ({shown})" if files else "no input files"
    raise UserError(f"no {kind} programs to compile in {where}: {held}")


# The front end's entry points under the names this module has always exported.
load_sources = check_sources
__all__ = ["HeuristicTable", "ParamSpec", "build_table", "load_sources", "read_files"]
