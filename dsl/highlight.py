"""Syntax highlighting for hdsl: a Pygments lexer and a TextMate grammar.

Both are built from the same word lists, which come from the parser (its
reserved keywords), the op table (builtins) and the type system (fields,
observations, constants), so neither can drift from the language:

- ``HdslLexer`` is registered with Pygments under the name ``hdsl`` (the
  ``pygments.lexers`` entry point in pyproject.toml), so Sphinx, MkDocs,
  Jupyter and ``rich`` highlight ``hdsl`` code blocks; ``hdslc fmt`` uses it
  (``print_source``) when it prints source to a terminal.
- ``textmate_grammar()`` is the grammar the VS Code extension ships
  (``editors/vscode/syntaxes/hdsl.tmLanguage.json``); regenerate it with
  ``python -m hdsl.dsl.highlight textmate > editors/vscode/syntaxes/hdsl.tmLanguage.json``.
  A test regenerates it and compares, so a new keyword or builtin that is
  not in the shipped grammar fails the tests.

Pygments ships with rich, a core dependency; nothing here imports jax.
"""

from __future__ import annotations

import json
import re
import sys

from pygments.lexer import RegexLexer, bygroups, words
from pygments.token import Comment, Error, Keyword, Name, Number, Operator, Punctuation, Whitespace

from hdsl.dsl.ops import OPS
from hdsl.dsl.parser import _KEYWORDS
from hdsl.dsl.types import CONSTANTS, OBSERVATIONS, SELF_FIELDS, VEC2_FIELDS

# ---------------------------------------------------------------- the word lists

# Every reserved word of the parser, by role. A keyword the parser gains and
# this table lacks is an error at import, not a silently uncoloured word.
KEYWORD_ROLES: dict[str, tuple[str, ...]] = {
    "program": ("heuristic", "attacker"),
    "declaration": ("param", "draw", "let"),
    "output": ("seek", "move", "steer"),
    "conditional": ("if", "then", "else"),
    "word_operator": ("and", "or", "not"),
    "type": ("float", "int"),
    "range": ("in",),
    "boolean": ("true", "false"),
}
_listed = [w for ws in KEYWORD_ROLES.values() for w in ws]
if sorted(_listed) != sorted(_KEYWORDS):  # pragma: no cover - a guard against drift
    raise RuntimeError(f"highlight.KEYWORD_ROLES {sorted(_listed)} differs from the parser's keywords {sorted(_KEYWORDS)}")

KEYWORDS: tuple[str, ...] = tuple(sorted(_KEYWORDS))
BUILTINS: tuple[str, ...] = tuple(sorted(OPS))
FIELDS: tuple[str, ...] = tuple(sorted({*SELF_FIELDS, *VEC2_FIELDS}))
OBSERVATION_NAMES: tuple[str, ...] = tuple(sorted({n for kind in OBSERVATIONS.values() for n in kind} - {"self"}))
LANGUAGE_VARIABLES: tuple[str, ...] = ("it", "self")
CONSTANT_NAMES: tuple[str, ...] = tuple(sorted(CONSTANTS))

# The grammar's NUMBER terminal (grammar.lark), unanchored.
NUMBER_RE = r"(?:\d+\.(?!\.)\d*|\.\d+|\d+)(?:[eE][+-]?\d+)?"
FLOAT_RE = r"(?:\d+\.(?!\.)\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+"
INT_RE = r"\d+"
NAME_RE = r"[A-Za-z_][A-Za-z0-9_]*"


def _alt(names) -> str:
    # longest first, so a name is never cut short by a shorter alternative
    return "|".join(re.escape(n) for n in sorted(names, key=lambda n: (-len(n), n)))


# ---------------------------------------------------------------- Pygments


class HdslLexer(RegexLexer):
    """Pygments lexer for hdsl, the swarm-defence strategy language."""

    name = "hdsl"
    aliases = ["hdsl"]
    filenames = ["*.hdsl"]
    mimetypes = ["text/x-hdsl"]

    tokens = {
        "root": [
            (r"[ \t\r\n\f\v]+", Whitespace),
            (r"#[^\n]*", Comment.Single),
            # a program header, a declaration: the name they introduce
            (r"\b(heuristic|attacker)(\s+)(" + NAME_RE + r")", bygroups(Keyword.Declaration, Whitespace, Name.Class)),
            (r"\b(param|draw|let)(\s+)(?!(?:" + _alt(_KEYWORDS) + r")\b)(" + NAME_RE + r")",
             bygroups(Keyword.Declaration, Whitespace, Name.Variable)),
            (words(KEYWORD_ROLES["program"] + KEYWORD_ROLES["declaration"], suffix=r"\b"), Keyword.Declaration),
            # `float(x)` is the builtin; `float` alone is the param type
            (r"\bfloat(?=\s*\()", Name.Builtin),
            (words(KEYWORD_ROLES["type"], prefix=r"\b", suffix=r"\b"), Keyword.Type),
            (words(KEYWORD_ROLES["boolean"], prefix=r"\b", suffix=r"\b"), Keyword.Constant),
            (words(KEYWORD_ROLES["word_operator"], prefix=r"\b", suffix=r"\b"), Operator.Word),
            (words(KEYWORD_ROLES["output"] + KEYWORD_ROLES["conditional"] + KEYWORD_ROLES["range"], prefix=r"\b", suffix=r"\b"), Keyword),
            # a field: the name after a dot
            (r"(\.)(\s*)(" + NAME_RE + r")", bygroups(Punctuation, Whitespace, Name.Attribute)),
            (words(BUILTINS, prefix=r"\b", suffix=r"\b"), Name.Builtin),
            (words(LANGUAGE_VARIABLES + OBSERVATION_NAMES, prefix=r"\b", suffix=r"\b"), Name.Builtin.Pseudo),
            (words(CONSTANT_NAMES, prefix=r"\b", suffix=r"\b"), Name.Constant),
            (r"(?<![A-Za-z0-9_])(?:" + FLOAT_RE + r")", Number.Float),
            (r"(?<![A-Za-z0-9_])" + INT_RE, Number.Integer),
            (NAME_RE, Name),
            (r"\.\.", Operator),
            (r"<=|>=|==|!=|[<>+\-*/%=]", Operator),
            (r"[{}(),:]", Punctuation),
            (r".", Error),
        ],
    }


def lexer() -> HdslLexer:
    return HdslLexer()


def print_source(text: str, console, plain) -> None:
    """Print hdsl source: highlighted on a rich console that is a terminal,
    else through ``plain(text)`` unchanged (pipes and files get the bare text)."""
    if not console.is_terminal:
        plain(text)
        return
    from rich.syntax import Syntax

    console.print(Syntax(text, HdslLexer(), theme="ansi_dark", background_color="default", word_wrap=False))


# ---------------------------------------------------------------- TextMate

SCOPE = "source.hdsl"


def textmate_grammar() -> dict:
    """The TextMate grammar of hdsl (the VS Code extension's syntaxes/hdsl.tmLanguage.json)."""
    kw = KEYWORD_ROLES
    reserved = _alt(_KEYWORDS)

    def word_rule(names, scope):
        return {"match": r"\b(?:" + _alt(names) + r")\b", "name": f"{scope}.hdsl"}

    return {
        "$schema": "https://raw.githubusercontent.com/martinring/tmlanguage/master/tmlanguage.json",
        "name": "hdsl",
        "scopeName": SCOPE,
        "fileTypes": ["hdsl"],
        "comment": "Generated by `python -m hdsl.dsl.highlight textmate` from the parser's keywords, the op table and the type system. Do not edit by hand.",
        "patterns": [
            {"include": "#comment"},
            {"include": "#program"},
            {"include": "#declaration"},
            {"include": "#keyword"},
            {"include": "#field"},
            {"include": "#builtin"},
            {"include": "#variable"},
            {"include": "#number"},
            {"include": "#operator"},
            {"include": "#punctuation"},
            {"include": "#name"},
        ],
        "repository": {
            "comment": {"match": r"(#).*$", "name": "comment.line.number-sign.hdsl",
                        "captures": {"1": {"name": "punctuation.definition.comment.hdsl"}}},
            "program": {
                "match": r"\b(" + _alt(kw["program"]) + r")\b(?:\s+(" + NAME_RE + r"))?",
                "captures": {"1": {"name": "storage.type.program.hdsl"}, "2": {"name": "entity.name.type.program.hdsl"}},
            },
            "declaration": {
                "match": r"\b(" + _alt(kw["declaration"]) + r")\b(?:\s+(?!(?:" + reserved + r")\b)(" + NAME_RE + r"))?",
                "captures": {"1": {"name": "storage.type.declaration.hdsl"}, "2": {"name": "variable.other.definition.hdsl"}},
            },
            "keyword": {
                "patterns": [
                    {"match": r"\bfloat(?=\s*\()", "name": "support.function.builtin.hdsl"},
                    word_rule(kw["type"], "storage.type.primitive"),
                    word_rule(kw["output"], "keyword.control.output"),
                    word_rule(kw["conditional"], "keyword.control.conditional"),
                    word_rule(kw["word_operator"], "keyword.operator.logical"),
                    word_rule(kw["range"], "keyword.other.range"),
                    word_rule(kw["boolean"], "constant.language.boolean"),
                ]
            },
            "field": {
                "patterns": [
                    {"match": r"(\.)\s*(" + _alt(FIELDS) + r")\b",
                     "captures": {"1": {"name": "punctuation.accessor.hdsl"}, "2": {"name": "support.variable.property.hdsl"}}},
                    {"match": r"(\.)\s*(" + NAME_RE + r")",
                     "captures": {"1": {"name": "punctuation.accessor.hdsl"}, "2": {"name": "variable.other.property.hdsl"}}},
                ]
            },
            "builtin": word_rule(BUILTINS, "support.function.builtin"),
            "variable": {
                "patterns": [
                    word_rule(LANGUAGE_VARIABLES, "variable.language"),
                    word_rule(OBSERVATION_NAMES, "support.variable.observation"),
                    word_rule(CONSTANT_NAMES, "constant.language.math"),
                ]
            },
            "number": {
                "patterns": [
                    {"match": r"(?<![A-Za-z0-9_])(?:" + FLOAT_RE + r")", "name": "constant.numeric.float.hdsl"},
                    {"match": r"(?<![A-Za-z0-9_])" + INT_RE, "name": "constant.numeric.integer.hdsl"},
                ]
            },
            "operator": {
                "patterns": [
                    {"match": r"\.\.", "name": "keyword.operator.range.hdsl"},
                    {"match": r"<=|>=|==|!=|<|>", "name": "keyword.operator.comparison.hdsl"},
                    {"match": r"[-+*/%]", "name": "keyword.operator.arithmetic.hdsl"},
                    {"match": r"=", "name": "keyword.operator.assignment.hdsl"},
                ]
            },
            "punctuation": {
                "patterns": [
                    {"match": r"[{}]", "name": "punctuation.section.block.hdsl"},
                    {"match": r"[()]", "name": "punctuation.section.parens.hdsl"},
                    {"match": r",", "name": "punctuation.separator.comma.hdsl"},
                    {"match": r":", "name": "punctuation.separator.colon.hdsl"},
                ]
            },
            "name": {"match": NAME_RE, "name": "variable.other.hdsl"},
        },
    }


def textmate_json() -> str:
    """The grammar as the exact text of the shipped file."""
    return json.dumps(textmate_grammar(), indent=2, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv != ["textmate"]:
        sys.stderr.write("usage: python -m hdsl.dsl.highlight textmate   (prints the TextMate grammar)\n")
        return 2
    sys.stdout.write(textmate_json())
    return 0


if __name__ == "__main__":
    sys.exit(main())
