"""Check candidates from a chat response and keep the good ones.

``Ingester`` takes candidates (from ``extract``), checks each with the real
checker, applies a small policy for machine-written code, deduplicates by
canonical form against the shipped library, the output directory and earlier
candidates, and writes each accepted program at once, atomically, as
``<name>.hdsl`` in canonical form under a provenance header. It returns
``Outcome`` values; it never prints.

What a response contains is only ever parsed and checked: no text of it
reaches eval, exec, import or a shell.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Sequence

from hdsl.dsl import ast as A
from hdsl.dsl.checker import check_source
from hdsl.dsl.diagnostics import Diagnostic, Span, render
from hdsl.dsl.formatter import format_module, format_program
from hdsl.dsl.parser import parse
from hdsl.runtime.storage import atomic_write_bytes
from hdsl.llm.extract import Candidate, extract

MAX_RESPONSE_CHARS = 2_000_000  # a chat reply is a few kB; beyond this it is not a reply
MAX_CANDIDATE_CHARS = 64_000  # a heuristic is a few hundred characters
MAX_CANDIDATES = 200
MAX_NAME_LENGTH = 64
DEFAULT_OUT = "llm_accepted"

ACCEPTED, REJECTED, DUPLICATE, IGNORED = "accepted", "rejected", "duplicate", "ignored"


@dataclass(frozen=True)
class Outcome:
    """What became of one candidate (or of one program in it)."""

    candidate: Candidate
    status: str  # accepted | rejected | duplicate | ignored
    reason: str
    name: str | None = None
    diagnostics: tuple[Diagnostic, ...] = ()
    rendered: str = ""  # the diagnostics, located in the response (for people)
    rendered_local: str = ""  # the same, located in the candidate alone (for a repair request)
    path: str | None = None  # the file written, when accepted
    duplicate_of: str | None = None
    renamed_from: str | None = None
    sha256: str | None = None  # of the canonical program text (before the provenance header)
    round: int = 0  # 0: the first answer; k: the k-th repair
    repair_of: int | None = None  # the first answer's candidate this repairs

    def to_json(self) -> dict:
        c = self.candidate
        return {
            "candidate": c.index,
            "round": self.round,
            "repair_of": self.repair_of,
            "where": c.where(),
            "line": c.line,
            "lang": c.lang,
            "kind": c.kind,
            "status": self.status,
            "reason": self.reason,
            "name": self.name,
            "path": self.path,
            "duplicate_of": self.duplicate_of,
            "renamed_from": self.renamed_from,
            "sha256": self.sha256,
            "diagnostics": [d.to_json() for d in self.diagnostics],
            "rendered": self.rendered,
        }


# ------------------------------------------------------------------ canonical form


def _strip(node):
    return replace(node, comments=(), trailing=None)


def canonical_key(program: A.Program) -> str:
    """The program's canonical text with its name and every comment removed: two
    programs with the same key differ only in name, layout or comments."""
    bare = replace(
        program,
        name="_",
        decls=tuple(_strip(d) for d in program.decls),
        output=_strip(program.output),
        comments=(),
        trailing=None,
        closing_comments=(),
    )
    return format_program(bare)


def content_hash(program: A.Program) -> str:
    return hashlib.sha256(format_program(program).encode("utf-8")).hexdigest()


# ------------------------------------------------------------------ policy


def policy_diagnostics(program: A.Program, path: str) -> list[Diagnostic]:
    """Rules for machine-written programs, beyond the language's own: a defender
    heuristic, with a name fit for a file, and no dunder names anywhere."""
    out = []
    if program.kind != "heuristic":
        out.append(Diagnostic(path, program.span, f"'{program.name}' is an {program.kind} program; only defender heuristics are ingested", "llm-policy",
                              notes=("write `heuristic NAME { ... }`",)))
    if len(program.name) > MAX_NAME_LENGTH:
        out.append(Diagnostic(path, program.name_span, f"program name is too long ({len(program.name)} characters; the limit is {MAX_NAME_LENGTH})", "llm-policy"))
    bindings = [(program.name, program.name_span)] + [(d.name, d.name_span) for d in program.decls]
    for name, span in bindings:
        if name.startswith("__") or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", name):
            out.append(Diagnostic(path, span, f"name '{name}' is not allowed in an ingested program: use a plain snake_case name", "llm-policy",
                                  notes=("names must start with a letter; dunder names are refused",)))
    return out


# Habits of chat models writing a language they have just read about: a note
# for the diagnostic on a line that shows one (the checker's message stays as is).
_HINTS = (
    (re.compile(r"\b(?:np|numpy|math|jnp|jax|scipy)\s*\."), "hdsl has no modules: np.linalg.norm(v) is norm(v), math.atan2(y, x) is atan2(y, x), np.clip is clip, np.hypot(x, y) is norm(vec(x, y))"),
    (re.compile(r"^\s*return\b"), "hdsl has no return: a program ends with one output, seek POINT, move VELOCITY or steer TURN, ACCEL"),
    (re.compile(r"^\s*(?:if|elif|else|for|while)\b.*:\s*$"), "hdsl has no if statements or loops: write an expression, `let x = if c then a else b`"),
    (re.compile(r"^\s*(?:def|class|import|from)\b"), "hdsl is not Python: a program is `heuristic NAME { param ... let ... seek ... }`"),
    (re.compile(r"//|/\*"), "comments start with #"),
    (re.compile(r"&&|\|\||!(?!=)"), "write and, or, not"),
    (re.compile(r"\*\*|\^"), "hdsl has no power operator: write x * x, or sqrt, exp and log"),
    (re.compile(r"[-+*/]="), "hdsl has no assignment operators: bind a new name with let"),
    (re.compile(r"\b(?:True|False)\b"), "the booleans are true and false"),
    (re.compile(r"\blen\s*\("), "the size of a set is count(set)"),
    (re.compile(r"\b(?:self|it|target)\s*\[|\w\s*\[\s*\d"), "hdsl has no indexing: use .x and .y, rank(set, k, key), or nearest(set, point)"),
    (re.compile(r"\bvar\b|\bconst\b|;\s*$"), "declare values with let NAME = EXPR; no semicolons"),
)


def with_hints(diags: Sequence[Diagnostic], source: str) -> list[Diagnostic]:
    """Add a note to each diagnostic whose line shows a known Python/JS habit."""
    lines = source.splitlines()
    out = []
    for d in diags:
        line = lines[d.span.line - 1] if 1 <= d.span.line <= len(lines) else ""
        notes = [hint for pattern, hint in _HINTS if pattern.search(line) and hint not in d.notes]
        if "'}'" in d.message.split(";")[0] and "'seek'" in d.message:
            notes.insert(0, "a program ends with exactly one output: seek POINT, move VELOCITY or steer TURN, ACCEL")
        out.append(replace(d, notes=tuple(d.notes) + tuple(notes[:2])) if notes else d)
    return out


def diagnose(text: str, path: str) -> tuple[A.Module | None, list[Diagnostic]]:
    """check_source plus the policy. Returns (module, []) or (None, diagnostics)."""
    checked, diags = check_source(text, path)
    if checked is None:
        return None, with_hints(diags, text)
    pol = [d for p in checked.module.programs for d in policy_diagnostics(p, path)]
    if pol:
        return None, pol
    return checked.module, []


def _render(diags: Sequence[Diagnostic], source: str) -> str:
    return "\n".join(render(d, source) for d in diags)


def _diag(path: str, cand: Candidate, message: str, code: str, *notes: str) -> Diagnostic:
    first = cand.text.split("\n", 1)[0]
    width = max(1, min(len(first.rstrip()), 80))
    return Diagnostic(path, Span(cand.line, cand.col, cand.line, cand.col + width), message, code, notes=tuple(notes))


# ------------------------------------------------------------------ the index


class DedupIndex:
    """Canonical keys and names already taken: the shipped library, the output
    directory, and everything accepted so far."""

    def __init__(self):
        self.keys: dict[str, str] = {}  # canonical key -> what it is ("shipped chase", a path)
        self.names: set[str] = set()

    def add_program(self, program: A.Program, where: str) -> None:
        self.keys.setdefault(canonical_key(program), where)
        self.names.add(program.name)

    def add_file(self, path: Path, label: str | None = None) -> bool:
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            return False
        module, diags = parse(text, str(path))
        if module is None or diags:
            return False
        for p in module.programs:
            self.add_program(p, label or str(path))
        return True

    @classmethod
    def for_dir(cls, out_dir: Path | None, library: bool = True) -> "DedupIndex":
        idx = cls()
        if library:
            from hdsl.heuristics import attacker_paths, library_paths

            for p in library_paths():
                idx.add_file(p, f"shipped heuristic '{p.stem}'")
            for p in attacker_paths():
                idx.add_file(p, f"shipped attacker '{p.stem}'")
        if out_dir is not None and out_dir.is_dir():
            for p in sorted(out_dir.glob("*.hdsl")):
                idx.add_file(p)
        return idx

    def free_name(self, name: str) -> str:
        if name not in self.names:
            return name
        k = 2
        while f"{name}_v{k}" in self.names:
            k += 1
        return f"{name}_v{k}"


# ------------------------------------------------------------------ writing


def write_atomic(path: Path, text: str) -> None:
    """Atomic write (temp file + rename; see runtime/storage.py). Raises OSError."""
    atomic_write_bytes(path, text.encode("utf-8"))


def _clean(text: str, limit: int = 200) -> str:
    """Safe for a one-line comment: no control characters, bounded length."""
    text = re.sub(r"[\x00-\x1f\x7f]", "?", str(text))
    return text if len(text) <= limit else text[: limit - 1] + "…"


@dataclass(frozen=True)
class Provenance:
    source: str  # the response file, or "<base_url> conversation"
    model: str | None = None
    date: str | None = None  # ISO 8601, UTC; now when None
    extra: tuple[tuple[str, str], ...] = ()

    def lines(self, cand: Candidate, sha: str, renamed_from: str | None, round_: int, repair_of: int | None = None) -> tuple[str, ...]:
        date = self.date or _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")
        out = [
            " provenance: written by a language model, accepted by hdslc llm",
            f"   source: {_clean(self.source)} (candidate {cand.index}: {cand.where()}{_round_text(round_, repair_of)})",
            f"   model: {_clean(self.model) if self.model else 'unknown'}",
            f"   date: {date}",
            f"   sha256: {sha}  (of the program below, before this header)",
        ]
        if renamed_from:
            out.append(f"   renamed: from '{renamed_from}', a name already taken")
        for k, v in self.extra:
            out.append(f"   {_clean(k, 40)}: {_clean(v)}")
        return tuple(out)


# ------------------------------------------------------------------ the ingester


@dataclass
class Ingester:
    out_dir: Path | None  # None: check only, write nothing
    provenance: Provenance
    index: DedupIndex = field(default=None)  # type: ignore[assignment]
    library: bool = True

    def __post_init__(self):
        if self.index is None:
            self.index = DedupIndex.for_dir(self.out_dir, self.library)

    # -- one response
    def ingest_text(self, text: str, path: str, round_: int = 0, repair_of: int | None = None) -> list[Outcome]:
        """Every candidate of a response, checked and (when good) written."""
        if len(text) > MAX_RESPONSE_CHARS:
            cand = Candidate(1, text[:200], 1, fenced=False)
            d = Diagnostic(path, Span(1, 1, 1, 2), f"response too large ({len(text):,} characters; the limit is {MAX_RESPONSE_CHARS:,}): not ingested", "too-large")
            return [Outcome(cand, REJECTED, "response too large", diagnostics=(d,), rendered=render(d, None), rendered_local=render(d, None), round=round_)]
        cands = extract(text)
        out: list[Outcome] = []
        for cand in cands[:MAX_CANDIDATES]:
            out.extend(self.ingest_candidate(cand, path, round_, repair_of))
        if len(cands) > MAX_CANDIDATES:
            extra = cands[MAX_CANDIDATES]
            d = _diag(path, extra, f"too many code blocks ({len(cands)}; the first {MAX_CANDIDATES} were checked)", "too-large")
            out.append(Outcome(extra, REJECTED, "too many candidates", diagnostics=(d,), rendered=render(d, text), round=round_))
        return out

    # -- one candidate
    def ingest_candidate(self, cand: Candidate, path: str, round_: int = 0, repair_of: int | None = None) -> list[Outcome]:
        return [replace(o, repair_of=repair_of) for o in self._candidate(cand, path, round_, repair_of)]

    def _candidate(self, cand: Candidate, path: str, round_: int, repair_of: int | None) -> list[Outcome]:
        kind = cand.kind
        local_path = f"candidate-{cand.index}.hdsl"
        if kind == "other":
            tag = f"a ```{cand.lang} block" if cand.lang else "a block"
            return [Outcome(cand, IGNORED, f"{tag} without an hdsl program", round=round_)]
        if kind == "python":
            notes = ("an hdsl program is `heuristic NAME { param ... let ... seek ... }`; see the language reference",)
            d = _diag(path, cand, "this is Python, not hdsl", "not-hdsl", *notes)
            dl = replace(d, path=local_path, span=Span(1, 1, 1, d.span.end_col - d.span.col + 1))
            return [Outcome(cand, REJECTED, "this is Python, not hdsl", diagnostics=(d,), rendered=render(d, cand.located()),
                            rendered_local=render(dl, cand.text), round=round_)]
        if len(cand.text) > MAX_CANDIDATE_CHARS:
            d = _diag(path, cand, f"code block too large ({len(cand.text):,} characters; the limit is {MAX_CANDIDATE_CHARS:,})", "too-large")
            dl = replace(d, path=local_path, span=Span(1, 1, 1, 2))
            return [Outcome(cand, REJECTED, "code block too large", diagnostics=(d,), rendered=render(d, None), rendered_local=render(dl, None), round=round_)]
        located = cand.located()
        module, diags = diagnose(located, path)
        if module is None:
            _, local = diagnose(cand.text, local_path)
            name = _guess_name(cand.text)
            first = diags[0].message if diags else "rejected"
            return [Outcome(cand, REJECTED, first, name=name, diagnostics=tuple(diags), rendered=_render(diags, located),
                            rendered_local=_render(local, cand.text), round=round_)]
        return [self._accept(cand, prog, path, round_, repair_of) for prog in module.programs]

    def _accept(self, cand: Candidate, prog: A.Program, path: str, round_: int, repair_of: int | None) -> Outcome:
        key = canonical_key(prog)
        sha = content_hash(prog)
        if key in self.index.keys:
            return Outcome(cand, DUPLICATE, f"same program as {self.index.keys[key]}", name=prog.name,
                           duplicate_of=self.index.keys[key], sha256=sha, round=round_)
        name = self.index.free_name(prog.name)
        renamed_from = prog.name if name != prog.name else None
        final = replace(prog, name=name)
        header = self.provenance.lines(cand, sha, renamed_from, round_, repair_of)
        final = replace(final, comments=header + tuple(final.comments))
        text = format_module(A.Module((final,), path, ()))
        written = None
        if self.out_dir is not None:
            target = self.out_dir / f"{name}.hdsl"
            write_atomic(target, text)
            written = str(target)
        self.index.add_program(final, written or f"candidate {cand.index}")
        reason = "accepted" + (f" (renamed from '{renamed_from}')" if renamed_from else "")
        return Outcome(cand, ACCEPTED, reason, name=name, path=written, renamed_from=renamed_from, sha256=sha, round=round_)


def _round_text(round_: int, repair_of: int | None) -> str:
    if not round_:
        return ""
    if repair_of is None:
        return f", round {round_}"
    return f", repair round {round_} of candidate {repair_of}"


def _guess_name(text: str) -> str | None:
    m = (re.search(r"^[ \t]*(?:heuristic|attacker)\s+([A-Za-z_][A-Za-z0-9_]*)\s*\{", text, re.M)
         or re.search(r"\b(?:heuristic|attacker)\s+([A-Za-z_][A-Za-z0-9_]*)\s*\{", text))
    if m:
        return m.group(1)[:MAX_NAME_LENGTH]
    m = re.search(r"\b(?:def|class)\s+([A-Za-z_][A-Za-z0-9_]*)", text)
    return m.group(1)[:MAX_NAME_LENGTH] if m else None


def summarize(outcomes: Iterable[Outcome]) -> dict:
    counts = {ACCEPTED: 0, REJECTED: 0, DUPLICATE: 0, IGNORED: 0}
    for o in outcomes:
        counts[o.status] += 1
    return counts
