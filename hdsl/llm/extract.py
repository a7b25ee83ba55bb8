"""Find candidate programs in a chat response.

A response is markdown written by a chat model: prose, any number of fenced
code blocks (with or without a language tag, sometimes never closed because
the reply was cut off), sometimes a program pasted without a fence, sometimes
Python instead of hdsl. ``extract(text)`` returns every candidate in order:

- each fenced block (``` or ~~~, any tag); a block holding several programs is
  split into one candidate per program, each keeping the comment lines above it;
- each unfenced ``heuristic NAME { ... }`` span in the prose, found by brace
  matching (comments skipped), with the ``#`` comment lines just above it.

Every candidate remembers where it was (line and column in the response), so
a diagnostic can point into the response file, and how it looks (``kind``):
"hdsl", "python" or "other" (a shell command, JSON, an output sample...).
Nothing here evaluates anything: it is string slicing.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

# A program header at the start of a line: what hdsl code always contains.
_HEADER = re.compile(r"^[ \t]*(?:heuristic|attacker)[ \t]+[A-Za-z_][A-Za-z0-9_]*[ \t]*\{", re.M)
# The same anywhere on a line (for unfenced spans in prose).
_HEADER_ANY = re.compile(r"\b(?:heuristic|attacker)[ \t]+[A-Za-z_][A-Za-z0-9_]*[ \t]*\{")
_FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})[ \t]*(?P<info>[^\n`]*)$")
_HDSL_WORDS = re.compile(r"\b(?:seek|move|steer|let|param|draw)\b")
_PYTHON_LINE = re.compile(
    r"^[ \t]*(?:def [A-Za-z_]\w*\s*\(|class [A-Za-z_]\w*[:(]|import [A-Za-z_]|from [A-Za-z_][\w.]* import |return\b"
    r"|elif\b|for \w+ in .*:\s*$|while .*:\s*$|if .*:\s*$|else:\s*$|@[A-Za-z_])",
    re.M,
)
_PYTHON_TAGS = {"python", "py", "python3", "py3", "numpy", "ipython", "pycon", "jax"}
_MARKDOWN_TAGS = {"markdown", "md"}
_HDSL_TAGS = {"hdsl", "", "text", "txt", "plaintext", "plain", "code"}


@dataclass(frozen=True)
class Candidate:
    """One piece of code found in a response."""

    index: int  # 1-based, in response order
    text: str  # the code as written (fence lines excluded)
    line: int  # 1-based line of the response where text starts
    col: int = 1  # 1-based column of text's first character (unfenced spans may start mid-line)
    fenced: bool = True
    lang: str = ""  # the fence's language tag, lower-cased ("" when none)
    closed: bool = True  # False when the fence was never closed (a cut-off reply)

    @property
    def kind(self) -> str:
        """'hdsl', 'python' or 'other'."""
        return classify(self.text, self.lang)

    def located(self) -> str:
        """The text padded so that line/column positions are the response's:
        diagnostics about it point into the response file."""
        return "\n" * (self.line - 1) + " " * (self.col - 1) + self.text

    def where(self) -> str:
        if self.fenced:
            tag = f"```{self.lang}" if self.lang else "```"
            cut = " (never closed)" if not self.closed else ""
            return f"{tag} block at line {self.line}{cut}"
        return f"unfenced program at line {self.line}"


def classify(text: str, lang: str = "") -> str:
    lang = lang.lower()
    if _HEADER.search(text):
        return "hdsl"  # whatever the tag says: models mislabel blocks
    if lang in _PYTHON_TAGS or (lang in _HDSL_TAGS and len(_PYTHON_LINE.findall(text)) >= 2):
        return "python"
    if lang == "hdsl" or (lang in _HDSL_TAGS and _HDSL_WORDS.search(text)):
        return "hdsl"
    return "other"


def _info_tag(info: str) -> str:
    tag = info.strip().split()[0] if info.strip() else ""
    tag = tag.strip("{}.").lower()
    return tag[:40]


def _fenced_blocks(lines: list[str]):
    """Yield (first_line, last_line_exclusive, tag, closed) of each fenced block (0-based line numbers)."""
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if m is None:
            i += 1
            continue
        fence = m.group("fence")
        tag = _info_tag(m.group("info"))
        j = i + 1
        closed = False
        while j < len(lines):
            close = re.match(r"^[ \t]*(`{3,}|~{3,})[ \t]*$", lines[j])
            if close and close.group(1)[0] == fence[0] and len(close.group(1)) >= len(fence):
                closed = True
                break
            j += 1
        yield i + 1, j, tag, closed
        i = j + 1


def _split_programs(text: str) -> list[tuple[int, str]]:
    """Split code holding several programs into (line offset, text) pieces, one per
    program; the comment lines just above a header go with it."""
    starts = [text.count("\n", 0, m.start()) for m in _HEADER.finditer(text)]
    if len(starts) < 2:
        return [(0, text)]
    lines = text.split("\n")
    cut = []
    for s in starts:
        k = s
        while k > 0 and lines[k - 1].lstrip().startswith("#"):
            k -= 1
        cut.append(k)
    cut[0] = 0
    pieces = []
    for a, b in zip(cut, cut[1:] + [len(lines)]):
        pieces.append((a, "\n".join(lines[a:b]).rstrip("\n")))
    return pieces


def _match_brace(text: str, open_at: int) -> int | None:
    """Index just past the '}' matching text[open_at] == '{', skipping # comments."""
    depth = 0
    i = open_at
    n = len(text)
    while i < n:
        ch = text[i]
        if ch == "#":
            nl = text.find("\n", i)
            i = n if nl < 0 else nl
            continue
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
            if depth == 0:
                return i + 1
        i += 1
    return None


def _in_inline_code(line_text: str, col0: int) -> bool:
    return line_text[:col0].count("`") % 2 == 1


def extract(text: str) -> list[Candidate]:
    """Every candidate in a response, in order (see the module docstring)."""
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    lines = text.split("\n")
    found: list[tuple[int, int, str, bool, bool, str]] = []  # (line, col, text, fenced, closed, lang)
    covered = [False] * len(lines)
    for first, end, tag, closed in _fenced_blocks(lines):
        for k in range(first - 1, min(end + 1, len(lines))):
            covered[k] = True
        body = "\n".join(lines[first:end])
        if not body.strip():
            continue
        if tag in _MARKDOWN_TAGS:  # a markdown sample: the code blocks inside it are the candidates
            for c in extract(body):
                found.append((first + c.line, c.col, c.text, c.fenced, c.closed and closed, c.lang))
            continue
        for off, piece in _split_programs(body):
            found.append((first + off + 1, 1, piece, True, closed, tag))
    # unfenced programs, in the prose between blocks
    prose = "\n".join(" " * len(lines[k]) if covered[k] else lines[k] for k in range(len(lines)))  # same offsets as text
    line_starts = [0]
    for ln in lines[:-1]:
        line_starts.append(line_starts[-1] + len(ln) + 1)
    pos = 0
    while True:
        m = _HEADER_ANY.search(prose, pos)
        if m is None:
            break
        line0 = prose.count("\n", 0, m.start())
        col0 = m.start() - line_starts[line0]
        if _in_inline_code(lines[line0], col0):
            pos = m.end()
            continue
        close = _match_brace(prose, m.end() - 1)
        stop = close if close is not None else len(prose)
        start = m.start()
        # take the comment lines just above the header (its description)
        k = line0
        if lines[line0][:col0].strip() == "":
            while k > 0 and not covered[k - 1] and lines[k - 1].lstrip().startswith("#"):
                k -= 1
        if k < line0:
            start = line_starts[k]
            col0 = 0
        found.append((k + 1, col0 + 1, prose[start:stop], False, close is not None, ""))
        pos = stop
    found.sort(key=lambda f: (f[0], f[1]))
    return [Candidate(i + 1, t, line, col, fenced, lang, closed) for i, (line, col, t, fenced, closed, lang) in enumerate(found)]
