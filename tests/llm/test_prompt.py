"""The prompt is generated from the language itself, so it cannot drift."""

from __future__ import annotations

import json

import pytest

from hdsl.cli import main
from hdsl.dsl.checker import check_source
from hdsl.dsl.ops import BINARY_SIGS, OPS, UNARY_SIGS
from hdsl.dsl.types import AGENT_FIELDS, CONSTANTS, OBSERVATIONS, SELF_FIELDS, VEC2_FIELDS
from hdsl.heuristics import PAPER_ORDER, library_paths
from hdsl.llm.extract import extract
from hdsl.llm.ingest import DUPLICATE, Ingester, Provenance
from hdsl.llm.prompt import DEFAULT_EXAMPLES, build_prompt, language_reference


@pytest.fixture(scope="module")
def prompt() -> str:
    return build_prompt()


def test_every_builtin_appears_with_its_signature_and_edge_case(prompt):
    for name, op in OPS.items():
        assert f"{name}(" in prompt, name
        for sig in op.signature_text().split(" | "):
            assert sig in prompt, sig
        if op.edge:
            assert op.edge in prompt, name


def test_every_observation_field_constant_and_operator_appears(prompt):
    for name in OBSERVATIONS["heuristic"]:
        assert f"`{name}`" in prompt, name
    for fields in (AGENT_FIELDS, SELF_FIELDS, VEC2_FIELDS):
        for name, (_t, doc) in fields.items():
            assert f"`{name}`" in prompt and doc in prompt, name
    for name in CONSTANTS:
        assert f"`{name}`" in prompt
    for op in list(BINARY_SIGS) + list(UNARY_SIGS):
        assert f"`{op}`" in prompt, op


def test_the_grammar_section_covers_every_rule_and_keyword(prompt):
    from hdsl.dsl.parser import _KEYWORDS, grammar_text
    from hdsl.llm.ebnf import read_lark

    for rule in read_lark(grammar_text()).nonterminals():
        if rule.name != "stmt":
            assert f"\n{rule.name} " in prompt, rule.name
    for kw in _KEYWORDS:
        assert f"`{kw}`" in prompt, kw


def test_the_scenario_is_described(prompt):
    for words in ("target at the origin", "sinusoidal", "colliding", "every red is dead", "see everything"):
        assert words in prompt


def test_default_examples_are_quoted_verbatim_and_the_task_asks_for_n(prompt):
    shipped = {p.stem: p for p in library_paths()}
    for name in DEFAULT_EXAMPLES:
        assert shipped[name].read_text().rstrip("\n") in prompt
    assert "Propose 5 new defender strategies" in prompt
    assert "Propose 3 new" in build_prompt(n=3)
    for name in PAPER_ORDER:  # the model is told which names are taken
        assert name in prompt


def test_every_hdsl_block_in_the_prompt_checks(prompt):
    """The sketch in the reference and the examples are real, checked programs;
    ingesting the prompt finds only the examples (as duplicates) and no errors."""
    blocks = [c for c in extract(prompt) if c.kind == "hdsl"]
    assert len(blocks) == 1 + len(DEFAULT_EXAMPLES)
    for c in blocks:
        _, diags = check_source(c.text, "prompt")
        assert not diags, [d.header() for d in diags]
    outs = Ingester(None, Provenance("prompt")).ingest_text(prompt, "prompt")
    assert {o.name for o in outs if o.status == DUPLICATE} == set(DEFAULT_EXAMPLES)
    assert not [o for o in outs if o.status == "rejected"]


# Each "common mistake" the prompt warns about really is a checker error.
MISTAKES = {
    "np.linalg.norm": "let d = np.linalg.norm(self.pos)",
    "return": "return target",
    "if:": "if t > 1.0:\n        let a = 1",
    "self.position": "let p = self.position",
    "self.velocity": "let v = self.velocity",
    "//": "let a = 1 // one",
    "== on vectors": "let same = self.pos == target",
    "vec * vec": "let d = self.pos * target",
    "fields on a set": "let p = reds.pos",
    "len": "let n = len(reds)",
    "list": "let v = [1.0, 2.0]",
    "draw reads t": "draw a = t",
    "draw reads reds": "draw n = count(reds)",
}


@pytest.mark.parametrize("what", list(MISTAKES))
def test_each_common_mistake_named_in_the_prompt_is_an_error(what):
    text = "heuristic m {\n    " + MISTAKES[what] + "\n    seek target\n}\n"
    _, diags = check_source(text, "m.hdsl")
    assert diags, what


def test_a_missing_output_is_an_error():
    _, diags = check_source("heuristic m {\n    let a = 1\n}\n", "m.hdsl")
    assert diags


def test_language_reference_does_not_list_attacker_only_values():
    ref = language_reference()
    assert "`blues`" not in ref  # a heuristic cannot see it


def test_cli_prompt(capsys):
    assert main(["llm", "prompt", "--n", "2"]) == 0
    out = capsys.readouterr().out
    assert "Propose 2 new defender strategies" in out and "intercept(" in out


def test_cli_prompt_custom_task_and_examples(capsys, tmp_path):
    mine = tmp_path / "mine.hdsl"
    mine.write_text("# mine\nheuristic mine_guard {\n    seek target\n}\n")
    assert main(["llm", "prompt", "--examples", "circle", str(mine), "--task", "Write ONE heuristic.", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["examples"] == ["circle", "mine.hdsl"]
    assert "heuristic mine_guard" in data["prompt"] and "heuristic circle" in data["prompt"]
    task = data["prompt"].split("## Your task", 1)[1]
    assert task.lstrip().startswith("Write ONE heuristic.") and "Propose" not in task
    # a custom task keeps the standing instructions: format, naming, reserved and shipped names
    assert "Write the heuristics the task asks for: each in its own ```hdsl block" in task
    assert "snake_case" in task and "Reserved names" in task and "threat_weighted_positioning" in task
    assert data["n"] is None
    assert "heuristic chase {" not in data["prompt"]


def test_a_custom_task_honours_n(capsys):
    assert main(["llm", "prompt", "--task", "Guard the target closely.", "--n", "3", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    task = data["prompt"].split("## Your task", 1)[1]
    assert data["n"] == 3 and "Guard the target closely." in task and "Write 3 heuristics: each in its own" in task


def test_the_prompt_states_the_reserved_names(prompt):
    from hdsl.dsl.ops import OPS

    reserved = prompt[prompt.index("Reserved names"):].split("\n", 1)[0]
    for name in ("rotate", "limit", "sign", "rank", "count", "min", "max"):
        assert f"`{name}`" in reserved
    assert all(f"`{name}`" in reserved for name in OPS)
    assert "named after a builtin" in prompt.split("### Common mistakes", 1)[1]


def test_a_builtin_named_param_gets_one_diagnostic_with_the_right_fix():
    text = ("heuristic swing {\n    param rotate: float in -1.0..1.0 = 0.3\n"
            "    seek self.pos + rotate(target - self.pos, rotate)\n}\n")
    _, diags = check_source(text, "m.hdsl")
    assert [(d.span.line, d.code) for d in diags] == [(2, "redefinition")]
    assert "cannot be used as a param name" in diags[0].message and "rename the param" in diags[0].notes[0]
    assert not any("call it as" in d.message for d in diags)


def test_cli_prompt_bad_examples(capsys, tmp_path):
    assert main(["llm", "prompt", "--examples", str(tmp_path / "missing.hdsl")]) == 2
    assert "cannot read example" in capsys.readouterr().err
    broken = tmp_path / "broken.hdsl"
    broken.write_text("heuristic broken { seek nope }\n")
    assert main(["llm", "prompt", "--examples", str(broken)]) == 1
    err = capsys.readouterr().err
    assert "name 'nope' is not defined" in err and "Traceback" not in err
    assert main(["llm", "prompt", "--n", "0"]) == 2
