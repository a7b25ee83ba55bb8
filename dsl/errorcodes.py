"""The registry of diagnostic codes: every ``[code]`` a diagnostic (error or warning) can carry.

Each code is declared once with a one-line description and the phase that
reports it (after mypy's ``errorcodes.py``). ``docs/language.md`` lists them,
generated from this table (``python -m hdsl.dsl.reference_doc``), and
tests/dsl/test_errorcodes.py checks that every code the parser, checker,
front end, compiler, LLM ingest and language server emit is declared here.
"""

from __future__ import annotations

from dataclasses import dataclass

#: The phases, in pipeline order.
PHASES = ("read", "parse", "check", "lint", "link", "compile", "llm", "editor")


@dataclass(frozen=True)
class ErrorCode:
    code: str
    description: str
    phase: str  # one of PHASES

    def __post_init__(self) -> None:
        if self.phase not in PHASES:
            raise ValueError(f"error code {self.code!r}: unknown phase {self.phase!r}")


_ALL = (
    ErrorCode("io", "the file cannot be read (missing, a directory, no permission)", "read"),
    ErrorCode("encoding", "the file is not valid UTF-8", "read"),
    ErrorCode("too-large", "a file, a response or a code block over its size limit, or too many programs in one file", "parse"),
    ErrorCode("too-deep", "brackets, syntax or per-element arguments nested beyond the limit", "parse"),
    ErrorCode("syntax", "text the grammar does not accept: an unexpected character, token or end of file", "parse"),
    ErrorCode("empty", "a file that defines no program, or no program of the kind asked for", "parse"),
    ErrorCode("redefinition", "a name declared twice, a builtin's or keyword's name reused, or a program defined in two files", "check"),
    ErrorCode("name-defined", "a name used but not declared (or not visible in this kind of program)", "check"),
    ErrorCode("unknown-builtin", "a call of a function that is not a builtin", "check"),
    ErrorCode("call", "a call with the wrong number of arguments, or of a value that is not a function", "check"),
    ErrorCode("arg-type", "an argument of a builtin with the wrong type", "check"),
    ErrorCode("operator", "an operator applied to operand types it does not accept", "check"),
    ErrorCode("type", "an expression of the wrong type where a type is required (output, condition, if branches)", "check"),
    ErrorCode("field", "a field that the value's type does not have", "check"),
    ErrorCode("literal", "a number literal out of range (32-bit ints, floats up to 1e30)", "check"),
    ErrorCode("param-range", "a param's range empty, too wide or not finite, or its default outside it", "check"),
    ErrorCode("draw-scope", "a draw (fixed at spawn) that reads state which changes during the episode, or is not a number, bool or vec2", "check"),
    ErrorCode("random-scope", "a random builtin inside a per-element argument", "check"),
    ErrorCode("unused", "a warning, never an error: a param, draw or let that the output does not depend on", "lint"),
    ErrorCode("not-hdsl", "a code block in a model's response that is Python, not hdsl", "llm"),
    ErrorCode("llm-policy", "a checked program that ingest refuses: an attacker, an over-long or non-snake_case name", "llm"),
    ErrorCode("internal", "the checker crashed: a bug in hdsl, reported as a diagnostic by the language server", "editor"),
)

CODES: dict[str, ErrorCode] = {c.code: c for c in _ALL}
assert len(CODES) == len(_ALL), "an error code declared twice"


def describe(code: str) -> str:
    """The one-line description of a code ('' for an unknown one)."""
    c = CODES.get(code)
    return c.description if c else ""


__all__ = ["CODES", "PHASES", "ErrorCode", "describe"]
