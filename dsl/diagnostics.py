"""Located diagnostics, rendered in mypy's style.

    path:line:col: error: message  [code]
        let x = foo(1)
                ^~~

Every front-end phase returns diagnostics as values; nothing here prints.
The CLI decides where they go and which exit code they imply.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Iterable, Sequence

from hdsl.dsl.errors import UserError


@dataclass(frozen=True, order=True)
class Span:
    """A half-open source range. Lines and columns are 1-based."""

    line: int
    col: int
    end_line: int
    end_col: int

    @staticmethod
    def point(line: int, col: int) -> "Span":
        return Span(line, col, line, col + 1)


NO_SPAN = Span(1, 1, 1, 2)


@dataclass(frozen=True)
class Diagnostic:
    path: str
    span: Span
    message: str
    code: str
    severity: str = "error"  # "error" | "warning" (dsl/lint.py; never fails a build) | "note"
    notes: tuple[str, ...] = field(default=())

    def header(self) -> str:
        return (
            f"{self.path}:{self.span.line}:{self.span.col}: "
            f"{self.severity}: {self.message}  [{self.code}]"
        )

    def to_json(self) -> dict:
        return {
            "path": self.path,
            "line": self.span.line,
            "col": self.span.col,
            "end_line": self.span.end_line,
            "end_col": self.span.end_col,
            "severity": self.severity,
            "message": self.message,
            "code": self.code,
            "notes": list(self.notes),
        }


class DiagnosticError(UserError):
    """Raised by convenience APIs (``compile_files``) when a phase reported errors."""

    def __init__(self, diagnostics: Sequence[Diagnostic], sources: dict[str, str] | None = None):
        self.diagnostics = tuple(diagnostics)
        self.sources = dict(sources or {})
        super().__init__(render_all(self.diagnostics, self.sources))


_MAX_SHOWN_LINE = 200


def render(diag: Diagnostic, source: str | None) -> str:
    """The header, then the offending source line and a ``^~~~`` marker."""
    out = [diag.header()]
    if source is not None:
        lines = source.split("\n")  # as the parser counts lines: \f, \v, \r, U+2028 ... do not end one
        if 1 <= diag.span.line <= len(lines):
            text = lines[diag.span.line - 1].rstrip("\r").replace("\t", " ").replace("\0", " ")
            col = diag.span.col - 1
            start = 0
            if len(text) > _MAX_SHOWN_LINE:  # show a window around the column
                start = max(0, col - _MAX_SHOWN_LINE // 2)
                text = text[start : start + _MAX_SHOWN_LINE]
                col -= start
            width = 1
            if diag.span.end_line == diag.span.line:
                width = max(1, diag.span.end_col - diag.span.col)
            width = max(1, min(width, len(text) - col))
            out.append("    " + text)
            out.append("    " + " " * max(col, 0) + "^" + "~" * (width - 1))
    for note in diag.notes:
        out.append(f"{diag.path}:{diag.span.line}:{diag.span.col}: note: {note}")
    return "\n".join(out)


def render_all(diags: Iterable[Diagnostic], sources: dict[str, str]) -> str:
    return "\n".join(render(d, sources.get(d.path)) for d in diags)


def summary(diags: Sequence[Diagnostic], n_files: int) -> str:
    errors = [d for d in diags if d.severity == "error"]
    warnings = sum(d.severity == "warning" for d in diags)
    warned = f", {warnings} warning{'s' * (warnings != 1)}" if warnings else ""
    if not errors:
        if warnings:
            return f"Success: no errors in {n_files} file{'s' * (n_files != 1)}{warned}"
        return f"Success: no issues found in {n_files} file{'s' * (n_files != 1)}"
    files = len({d.path for d in errors})
    return (
        f"Found {len(errors)} error{'s' * (len(errors) != 1)} in {files} "
        f"file{'s' * (files != 1)} (checked {n_files} file{'s' * (n_files != 1)}{warned})"
    )


def did_you_mean(name: str, candidates: Iterable[str]) -> str | None:
    """A 'did you mean' suggestion, or None when nothing is close."""
    pool = sorted(set(candidates))
    close = difflib.get_close_matches(name, pool, n=1, cutoff=0.6)
    if not close:
        lowered = {c.lower(): c for c in pool}
        if name.lower() in lowered:
            close = [lowered[name.lower()]]
    if not close:  # position -> pos, velocity -> vel
        prefixed = [c for c in pool if len(c) >= 3 and (name.lower().startswith(c.lower()) or c.lower().startswith(name.lower()))]
        if prefixed:
            close = [max(prefixed, key=len)]
    return close[0] if close else None
