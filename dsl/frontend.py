"""The one front-end driver: read → decode → parse → check → cross-file checks.

Every caller that turns ``.hdsl`` files or text into checked programs goes
through here: ``hdslc check`` / ``compile`` (hdsl/cli/check_cmd.py), the table
builder (``compiler.table.build_table``), the LLM screen and ingest
(hdsl/llm/) and the public API (``hdsl.load``). Nothing here prints or
raises for a bad input: problems are diagnostics, returned as values.

    read_files(paths)      -> ([(path, text)], diagnostics)   unreadable / undecodable files
    check_text(text, path) -> (CheckedModule | None, diagnostics)    one file
    check_sources(items)   -> ([CheckedProgram], diagnostics)  several files, names unique across them
    check_paths(paths, sources) -> FrontEnd                    all of the above (warnings on demand)
    lint_programs(programs) -> [Diagnostic]                   warnings on clean programs (dsl/lint.py)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Mapping, Sequence

from hdsl.dsl.checker import CheckedModule, CheckedProgram, check
from hdsl.dsl.diagnostics import NO_SPAN, Diagnostic, DiagnosticError
from hdsl.dsl.lint import lint
from hdsl.dsl.parser import decode, parse

Source = tuple[str, str]  # (path, text)


@dataclass(frozen=True)
class FrontEnd:
    """What the front end made of some files: the checked programs (in file order,
    then declaration order), every error, the warnings on the programs that checked
    clean (never a reason to fail a build; computed on first use, since only
    ``hdslc check``, the editor and ``hdsl.load`` show them), and the text of every
    file read (for rendering the diagnostics)."""

    programs: tuple[CheckedProgram, ...]
    diagnostics: tuple[Diagnostic, ...]
    sources: Mapping[str, str] = field(default_factory=dict)
    n_files: int = 0

    @cached_property
    def warnings(self) -> tuple[Diagnostic, ...]:
        """The lint warnings (dsl/lint.py) on the programs, in program order."""
        return tuple(lint_programs(self.programs))

    @property
    def ok(self) -> bool:
        """No errors (warnings do not count)."""
        return not self.diagnostics

    def raise_for_errors(self) -> None:
        """Raise ``DiagnosticError`` (a ``UserError``) carrying every diagnostic, if any."""
        if self.diagnostics:
            raise DiagnosticError(self.diagnostics, dict(self.sources))


def read_files(paths: Sequence[str | Path]) -> tuple[list[Source], list[Diagnostic]]:
    """Read and decode files (UTF-8, guarded by ``parser.decode``); one ``io``
    diagnostic per unreadable file, which is then left out."""
    items: list[Source] = []
    diags: list[Diagnostic] = []
    for p in paths:
        p = str(p)
        try:
            data = Path(p).read_bytes()
        except OSError as exc:
            diags.append(Diagnostic(p, NO_SPAN, f"cannot read file: {exc.strerror or exc}", "io"))
            continue
        text, d = decode(data, p)
        diags.extend(d)
        if text is not None:
            items.append((p, text))
    return items, diags


def check_text(text: str, path: str = "<string>") -> tuple[CheckedModule | None, list[Diagnostic]]:
    """Parse and check one file's text: (the checked module, []) or (None, diagnostics)."""
    module, diags = parse(text, path)
    if module is None or diags:
        return None, list(diags)
    checked, diags = check(module)
    if diags:
        return None, list(diags)
    return checked, []


def check_sources(items: Sequence[Source], taken: Mapping[str, str] | None = None) -> tuple[list[CheckedProgram], list[Diagnostic]]:
    """Check (path, text) pairs; a program name may be defined once across all of
    them (and not at all if it is in ``taken``: name -> the path defining it).
    A file with any error contributes no programs."""
    programs: list[CheckedProgram] = []
    diags: list[Diagnostic] = []
    first_seen: dict[str, str] = dict(taken or {})
    for path, text in items:
        checked, d = check_text(text, path)
        diags.extend(d)
        if checked is None:
            continue
        for cp in checked.programs:
            if cp.name in first_seen:
                diags.append(Diagnostic(path, cp.program.name_span, f"program '{cp.name}' is already defined in {first_seen[cp.name]}", "redefinition"))
                continue
            first_seen[cp.name] = path
            programs.append(cp)
    return programs, diags


def lint_programs(programs: Sequence[CheckedProgram]) -> list[Diagnostic]:
    """The warnings (dsl/lint.py) on checked programs, in program order."""
    return [w for cp in programs for w in lint(cp.program, cp.path)]


def check_paths(paths: Sequence[str | Path] = (), sources: Sequence[Source] = ()) -> FrontEnd:
    """The whole front end over files and/or (path, text) sources, files first."""
    items, diags = read_files(paths)
    items = list(items) + [(str(p), t) for p, t in sources]
    programs, d = check_sources(items)
    return FrontEnd(tuple(programs), tuple(diags + d), dict(items), len(paths) + len(sources))


__all__ = ["FrontEnd", "Source", "check_paths", "check_sources", "check_text", "lint_programs", "read_files"]
