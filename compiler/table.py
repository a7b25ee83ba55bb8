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
from hdsl.dsl.diagnostics import NO_SPAN, Diagnostic, DiagnosticError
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
    front = check_paths(paths, sources)
    diags = list(front.diagnostics)
    programs = [cp for cp in front.programs if cp.kind == kind] if not diags else list(front.programs)
    if not diags and not programs:
        where = next(iter(front.sources), "<no input>")
        diags.append(Diagnostic(where, NO_SPAN, f"no {kind} programs to compile", "empty"))
    if diags:
        raise DiagnosticError(diags, dict(front.sources))
    return HeuristicTable(programs)


# The front end's entry points under the names this module has always exported.
load_sources = check_sources
__all__ = ["HeuristicTable", "ParamSpec", "build_table", "load_sources", "read_files"]
