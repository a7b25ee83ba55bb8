"""The Pygments lexer (dsl/highlight.py): registered as `hdsl`, clean on every
shipped heuristic, and what hdslc and the docs use to colour source."""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest
from pygments import highlight
from pygments.formatters import HtmlFormatter
from pygments.token import Comment, Error, Keyword, Name, Number, Operator

from hdsl.dsl.highlight import HdslLexer, print_source
from hdsl.dsl.ops import OPS

ROOT = Path(__file__).resolve().parents[2]


def shipped() -> list[Path]:
    return sorted((ROOT / "heuristics").glob("*.hdsl")) + sorted((ROOT / "heuristics" / "attackers").glob("*.hdsl"))


def test_the_shipped_library_is_there():
    assert len(shipped()) >= 12


@pytest.mark.parametrize("path", shipped(), ids=lambda p: p.name)
def test_every_shipped_heuristic_lexes_without_error_tokens(path):
    text = path.read_text(encoding="utf-8")
    toks = list(HdslLexer().get_tokens(text))
    assert "".join(v for _, v in toks) == text if text.endswith("\n") else text + "\n"
    errors = [(t, v) for t, v in toks if t in Error]
    assert errors == []


def kinds(text: str) -> dict[str, set]:
    out: dict[str, set] = {}
    for t, v in HdslLexer().get_tokens(text):
        out.setdefault(v, set()).add(t)
    return out


def test_token_kinds():
    k = kinds("# hi\nheuristic h {\n    param p: int in 0..4 = 0\n    let q = rank(allocated, p, dist(self.pos, it.pos)) * float(1) and not true\n    seek q.pos + vec(1.5e-3, .5)\n}\n")
    assert k["# hi"] == {Comment.Single}
    assert k["heuristic"] == {Keyword.Declaration} and k["param"] == {Keyword.Declaration}
    assert Name.Class in k["h"]
    assert k["rank"] == {Name.Builtin} and k["float"] == {Name.Builtin} and k["int"] == {Keyword.Type}
    assert k["allocated"] == {Name.Builtin.Pseudo} and k["self"] == {Name.Builtin.Pseudo}
    assert k["pos"] == {Name.Attribute}
    assert k["0"] == {Number.Integer} and k["4"] == {Number.Integer} and k["1.5e-3"] == {Number.Float} and k[".5"] == {Number.Float}
    assert k[".."] == {Operator}
    assert k["and"] == {Operator.Word} and k["true"] == {Keyword.Constant} and k["seek"] == {Keyword}


def test_unknown_characters_are_error_tokens():
    # the lexer is not a catch-all: what hdsl cannot contain is flagged
    assert any(t in Error for t, _ in HdslLexer().get_tokens('let s = "text" [1]'))


def test_registered_with_pygments_as_hdsl():
    from pygments.lexers import get_lexer_by_name, get_lexer_for_filename

    # the entry point in pyproject.toml; an environment installed before it was added needs `pip install -e .` again
    assert isinstance(get_lexer_by_name("hdsl"), HdslLexer)
    assert isinstance(get_lexer_for_filename("chase.hdsl"), HdslLexer)


def test_renders_a_docs_page_code_block():
    page = (ROOT / "docs" / "editors.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```hdsl\n(.*?)```", page, re.S)
    assert blocks, "docs/editors.md has no ```hdsl code block"
    html = highlight(blocks[0], HdslLexer(), HtmlFormatter(nowrap=True))
    assert 'class="err"' not in html
    for name in re.findall(r"\b([a-z_]+)\(", blocks[0]):
        if name in OPS:
            assert f'<span class="nb">{name}</span>' in html
    assert '<span class="k">seek</span>' in html or '<span class="k">move</span>' in html


def test_rich_console_output_is_coloured_only_on_a_terminal():
    from rich.console import Console

    text = (ROOT / "heuristics" / "chase.hdsl").read_text()
    plain = []
    print_source(text, Console(file=io.StringIO(), force_terminal=False), plain.append)
    assert plain == [text]
    buf = io.StringIO()
    print_source(text.rstrip("\n"), Console(file=buf, force_terminal=True, color_system="standard", width=200), plain.append)
    out = buf.getvalue()
    assert "\x1b[" in out and re.sub(r"\x1b\[[0-9;]*m", "", out).split() == text.split()


def test_hdslc_fmt_prints_plain_text_to_a_pipe(capsys):
    from hdsl.cli import main

    path = ROOT / "heuristics" / "chase.hdsl"
    assert main(["fmt", str(path)]) == 0
    assert capsys.readouterr().out == path.read_text()
