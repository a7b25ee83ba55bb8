"""Finding candidates in chat responses: fences of every kind, unfenced programs, classification."""

from __future__ import annotations

from hdsl.llm.extract import classify, extract

PROG = "heuristic a {\n    seek target\n}"


def test_fences_of_every_kind():
    text = (
        "intro\n```hdsl\n" + PROG + "\n```\n"
        "~~~\n" + PROG.replace(" a ", " b ") + "\n~~~\n"
        "1. in a list:\n   ```hdsl\n   " + PROG.replace(" a ", " c ").replace("\n", "\n   ") + "\n   ```\n"
        "````\n" + PROG.replace(" a ", " d ") + "\n````\n"
    )
    cands = extract(text)
    assert [c.lang for c in cands] == ["hdsl", "", "hdsl", ""]
    assert [c.line for c in cands] == [3, 8, 14, 19]
    assert all(c.kind == "hdsl" and c.fenced and c.closed for c in cands)


def test_an_unclosed_fence_runs_to_the_end():
    (c,) = extract("Here:\n```hdsl\nheuristic a {\n    seek tar")
    assert not c.closed and c.text.endswith("seek tar") and "never closed" in c.where()


def test_a_block_with_several_programs_is_split_with_their_comments():
    text = "```hdsl\n# first\nheuristic a { seek target }\n\n# second\n# more\nheuristic b { seek target }\n```\n"
    a, b = extract(text)
    assert a.text.startswith("# first") and "heuristic b" not in a.text
    assert b.text.startswith("# second\n# more\nheuristic b") and b.line == 5


def test_unfenced_programs_by_brace_matching_with_the_comment_above():
    text = "Try this:\n\n# Guard the target.\nheuristic g { # a { in a comment\n    let a = 1\n    seek target\n}\nThat's all } folks.\n"
    (c,) = extract(text)
    assert not c.fenced and c.line == 3 and c.col == 1
    assert c.text.startswith("# Guard the target.") and c.text.endswith("seek target\n}")


def test_an_unfenced_program_mid_line_keeps_its_column():
    text = "Answer: heuristic z { seek target } -- done"
    (c,) = extract(text)
    assert (c.line, c.col) == (1, 9) and c.text == "heuristic z { seek target }"
    assert c.located() == " " * 8 + c.text


def test_inline_code_in_prose_is_not_a_candidate():
    assert extract("write `heuristic NAME { ... }` and one `seek`") == []


def test_located_text_lines_up_with_the_response():
    text = "a\nb\n```hdsl\n" + PROG + "\n```\n"
    (c,) = extract(text)
    assert c.located().splitlines()[c.line - 1] == text.splitlines()[c.line - 1]


def test_crlf_and_empty_blocks():
    cands = extract("```\r\n\r\n```\r\n```hdsl\r\n" + PROG.replace("\n", "\r\n") + "\r\n```\r\n")
    assert len(cands) == 1 and "\r" not in cands[0].text


def test_markdown_samples_are_opened():
    text = "````markdown\nSee:\n```hdsl\n" + PROG + "\n```\n````\n"
    (c,) = extract(text)
    assert c.lang == "hdsl" and c.line == 4 and c.text == PROG


def test_classification():
    assert classify(PROG, "python") == "hdsl"  # a mislabelled hdsl block is hdsl
    assert classify("import numpy as np\ndef f(x):\n    return x\n", "") == "python"
    assert classify("x = 1", "python") == "python"
    assert classify("def f():\n    return 1", "py") == "python"
    assert classify("hdslc check a.hdsl", "bash") == "other"
    assert classify('{"a": 1}', "json") == "other"
    assert classify("let a = 1\nseek target", "") == "hdsl"  # the wrapper forgotten: the checker will say so
    assert classify("some output", "") == "other"
