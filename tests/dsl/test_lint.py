"""Warnings on programs that check clean (dsl/lint.py): unused params, draws and lets."""

from __future__ import annotations

import glob
from pathlib import Path

import pytest

from hdsl.dsl.frontend import check_paths, check_text
from hdsl.dsl.lint import lint

ROOT = Path(__file__).resolve().parents[2]


def warnings_of(body: str) -> list[tuple[int, str]]:
    text = "heuristic h {\n" + body + "}\n"
    module, errors = check_text(text, "h.hdsl")
    assert not errors, errors
    return [(d.span.line, d.message) for d in lint(module.programs[0].program, "h.hdsl")]


def test_a_program_whose_bindings_all_feed_the_output_has_no_warning():
    assert warnings_of("    param lead: float in 0.0..2.0 = 1.0\n"
                       "    draw side = uniform(-1.0, 1.0)\n"
                       "    let q = nearest(allocated, self.pos)\n"
                       "    seek q.pos + q.vel * lead + vec(side, 0.0)\n") == []


def test_unused_param_draw_and_let_are_each_named_at_their_name():
    got = warnings_of("    param spread: float in 0.0..1.0 = 0.5\n"
                      "    draw jitter = uniform(0.0, 1.0)\n"
                      "    let far = dist(self.pos, target) > 0.5\n"
                      "    seek target\n")
    assert got == [(2, "param 'spread' is never used: the GA searches it, but it changes nothing"),
                   (3, "draw 'jitter' is never used"),
                   (4, "let 'far' is never used")]


def test_a_binding_read_only_by_dead_ones_is_dead_too():
    got = warnings_of("    param k: float in 0.0..1.0 = 0.5\n"
                      "    let a = k * 2.0\n"
                      "    let b = a + 1.0\n"
                      "    let c = a - 1.0\n"
                      "    seek target\n")
    assert got == [(2, "param 'k' is used only by 'a', which is unused"),
                   (3, "let 'a' is used only by 'b', 'c', which are unused"),
                   (4, "let 'b' is never used"), (5, "let 'c' is never used")]


def test_reads_inside_per_element_arguments_and_ifs_count():
    assert warnings_of("    param r: float in 0.0..1.0 = 0.3\n"
                       "    let near = any(reds, dist(it.pos, target) < r)\n"
                       "    let home = if near then target else self.spawn_pos\n"
                       "    seek home\n") == []


@pytest.mark.parametrize("decl, warned", [("let _spare = 1.0", False), ("draw _spare = uniform(0.0, 1.0)", False),
                                          ("param _spare: int in 0..3 = 1", True)])
def test_underscore_exempts_draws_and_lets_not_params(decl, warned):
    assert bool(warnings_of(f"    {decl}\n    seek target\n")) is warned


def test_warnings_never_fail_the_front_end():
    text = "heuristic h {\n    let spare = 1.0\n    seek target\n}\n"
    front = check_paths(sources=[("h.hdsl", text)])
    assert front.ok and [p.name for p in front.programs] == ["h"]
    assert [(w.severity, w.code) for w in front.warnings] == [("warning", "unused")]
    broken = check_paths(sources=[("b.hdsl", text.replace("1.0", "nope"))])
    assert not broken.ok and broken.warnings == ()  # a file with an error is not linted


def test_the_shipped_library_and_the_examples_have_no_dead_bindings():
    from hdsl.heuristics import attacker_paths, library_paths

    paths = [str(p) for p in (*library_paths(), *attacker_paths())] + sorted(glob.glob(str(ROOT / "examples" / "**" / "*.hdsl"), recursive=True))
    front = check_paths(paths)
    assert front.ok and len(front.programs) >= 30
    assert [w.header() for w in front.warnings] == []
