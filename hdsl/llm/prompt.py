"""The prompt: the scenario, the language reference, examples and the task.

Everything in the language reference is generated from the language itself --
the grammar file (``grammar_text()``), the op table (``OPS``, operator
signatures and edge cases) and the observation tables (``types.py``) -- so the
prompt cannot describe a language other than the one the checker enforces.
Examples are shipped ``.hdsl`` files, quoted verbatim.

``Scoreboard`` (optional) adds what ``hdslc llm evolve`` measured about the
current library: how often the best teams of a short GA use each heuristic,
the cells where the win rate is lowest, and the source of the most used ones.
It is plain data; ``scoreboard_text`` renders it, quoting each source in a
fence longer than any run of backticks in it, so no text of a program can end
its block.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from hdsl.dsl.ops import BINARY_SIGS, CATEGORIES, OPERATOR_EDGES, OPS, UNARY_SIGS
from hdsl.dsl.parser import grammar_text
from hdsl.dsl.types import AGENT_FIELDS, CONSTANTS, OBSERVATIONS, SELF_FIELDS, VEC2_FIELDS
from hdsl.llm.ebnf import read_lark, to_ebnf

DEFAULT_EXAMPLES = ("chase", "predictive_interception", "zone_defense")
DEFAULT_N = 5

SYSTEM_MESSAGE = (
    "You write defender strategies for a drone-defence simulation in hdsl, a small "
    "declarative language the user describes. Write only hdsl (never Python), one "
    "heuristic per ```hdsl code block, and follow the language reference exactly."
)


def _scenario_numbers() -> str:
    """The simulator's default constants, when the runtime's config is importable."""
    try:
        from hdsl.runtime.config import SimConfig

        c = SimConfig()
    except Exception:  # noqa: BLE001 - the prompt must not depend on the runtime being importable
        return ""
    try:
        lo, hi = c.red_spawn_radius
        return (
            "\nDefault numbers (lengths in field units, time in seconds): time step dt = "
            f"{c.dt:g}, episode limit {c.t_max} steps ({c.t_max * c.dt:g} s); blue speed "
            f"{c.blue_min_speed:g}..{c.blue_max_speed:g} per s, blue turn rate {c.blue_turn_rate:g} rad/s; "
            f"red speed {c.red_min_speed:g}..{c.red_max_speed:g} per s"
            + (" (slower than a blue's top speed)" if c.red_max_speed < c.blue_max_speed else "")
            + f", red turn rate {c.red_turn_rate:g} rad/s; a blue and a red collide "
            f"within {c.blue_radius + c.red_radius:g} of each other; reds launch {lo:g}..{hi:g} from the "
            f"target and destroy it within {c.red_radius + c.target_radius:g} of it.\n"
        )
    except Exception:  # noqa: BLE001 - a renamed config field must not break the prompt
        return ""


def scenario_text() -> str:
    return (
        "## The scenario\n\n"
        "A 2-D open field with a fixed target at the origin (0, 0). Red attacker drones "
        "launch on a ring around the target, at a random bearing, and fly at it along "
        "sinusoidal paths (a wave about the straight line to the target, with a random "
        "amplitude and frequency drawn at launch); reds do not react to blues. Blue defender "
        "drones launch from spawn points near the target. Every drone has a position, a "
        "heading and a speed between its minimum and maximum, and turns at a limited rate. "
        "A blue destroys a red by colliding with it: both are destroyed. A red that reaches "
        "the target destroys it. An episode ends when every red or every blue is dead, the "
        "target is destroyed, or time runs out. Blue wins only if every red is dead and the "
        "target still stands; a timeout is a loss.\n\n"
        "Blues see everything: every drone's position, velocity, heading and speed, at every "
        "step. Each blue runs one heuristic (the program you write) with its own parameter "
        "values; a genetic algorithm later picks, for each blue, a heuristic, a spawn point and "
        "the parameter values, so parameters with sensible ranges are valuable. Large teams are "
        "split into sub-teams, each given a group of reds: `allocated` is the group of my "
        "sub-team (all reds when there is one sub-team), `mates` the rest of my sub-team. "
        "Several blues may run the same heuristic: strategies that spread out (by `self.slot`, "
        "rank or sector) avoid all chasing the same red.\n"
        + _scenario_numbers()
    )


def _fields_table(title: str, fields: dict) -> list[str]:
    out = [title]
    for name, (t, doc) in fields.items():
        out.append(f"- `{name}`: {t} -- {doc}")
    return out


def _sig_list(sigs) -> str:
    return ", ".join(f"{' '.join(str(x) for x in s[:-1])} -> {s[-1]}" for s in sigs)


def language_reference() -> str:
    """The language reference: syntax, values, fields, operators, builtins, rules."""
    g = read_lark(grammar_text())
    obs = OBSERVATIONS["heuristic"]
    lines: list[str] = ["## The language: hdsl", ""]
    lines += [
        "A heuristic is a pure function of what a blue sees, its parameters and the time, "
        "returning where to go. A file holds one or more programs; a program is a list of "
        "declarations followed by exactly one output statement:",
        "",
        "```hdsl",
        "# What the strategy does, in a comment (comments start with #).",
        "heuristic my_strategy {",
        "    param pick: int in 0..4 = 0         # a gene: the GA sets it within the range",
        "    param gain: float in 0.0..2.0 = 1.0",
        "    draw jitter = uniform(-0.1, 0.1)    # drawn once per episode, at launch",
        "    let quarry = rank(allocated, pick, dist(self.pos, it.pos))",
        "    seek quarry.pos + quarry.vel * gain # the one output, always last",
        "}",
        "```",
        "",
        "Statements:",
        "- `heuristic NAME { ... }` -- a defender program (an `attacker` program steers a red; "
        "write heuristics). NAME is a new snake_case name.",
        "- `param NAME: float in LO..HI = DEFAULT` or `param NAME: int in LO..HI = DEFAULT` -- a tunable "
        "parameter; LO < HI, LO <= DEFAULT <= HI, literal numbers only (a negative bound is written -0.5).",
        "- `draw NAME = EXPR` -- a value fixed for the whole episode, computed at launch; it may only "
        "read params, earlier draws, constants and self's spawn-time fields "
        "(index, max_speed, min_speed, turn_rate, spawn_pos, spawn_heading, squad, slot, squad_size).",
        "- `let NAME = EXPR` -- a named value, recomputed every step; later statements may use it.",
        "- exactly one output, last: `seek POINT` (fly to a point at full speed), `move VELOCITY` "
        "(fly with this velocity; the controller turns and accelerates towards it), or "
        "`steer TURN, ACCEL` (raw controls, each clipped to [-1, 1]: turn > 0 turns counter-clockwise).",
        "- expressions: numbers, `true`/`false`, names, `a.field`, calls `f(x, y)`, "
        "`+ - * / %`, comparisons, `and or not`, parentheses, and `if COND then A else B` "
        "(an expression: both branches are computed and one is selected; it needs an else).",
        "",
        "Grammar (EBNF, generated from the parser's grammar; `x*` repeats, `[ x ]` is optional; "
        "whitespace and newlines are free; `#` starts a comment to the end of the line). "
        "Operators, loosest first: if-then-else; or; and; not; comparisons (not chainable); "
        "+ -; * / %; unary minus; field access and calls.",
        "",
        "```ebnf",
        to_ebnf(g),
        "```",
        "",
        "Keywords (never usable as names): " + ", ".join(f"`{k}`" for k in _keywords(g)) + ".",
        "",
        "Reserved names: a `param`, `let` or `draw` cannot be named after a keyword, a builtin, an "
        "observation value, a constant or `it`. The builtin names are: " + ", ".join(f"`{n}`" for n in sorted(OPS)) + ". "
        "So write `param turn: float ...`, not `param rotate: ...`, and `let top = ...`, not `let max = ...`.",
        "",
        "### Types",
        "",
        "float, int (converts to float where needed), bool, vec2 (a 2-D vector; build one with "
        "`vec(x, y)`, read `.x` and `.y`), agent (one drone), agent set (a set of drones). "
        "There are no strings, lists, indexing, loops, functions you define, assignments or "
        "mutation: only `let` bindings of expressions.",
        "",
        "### What a heuristic sees",
        "",
    ]
    for name, (t, _attr, doc) in obs.items():
        lines.append(f"- `{name}`: {t} -- {doc}")
    for name, (t, value, doc) in CONSTANTS.items():
        lines.append(f"- `{name}`: {t} constant = {value:.6g} -- {doc}")
    lines.append("- `it`: inside a per-element argument of a set builtin, the member being looked at "
                 "(e.g. `dist(it.pos, target)` in `argmin(reds, dist(it.pos, target))`)")
    lines.append("")
    lines += _fields_table("Fields of an agent (`it`, `nearest(reds, self.pos)`, ...):", AGENT_FIELDS)
    lines.append("")
    self_only = {k: v for k, v in SELF_FIELDS.items() if k not in AGENT_FIELDS}
    lines += _fields_table("`self` has every agent field and also:", self_only)
    lines.append("")
    lines += _fields_table("Fields of a vec2:", VEC2_FIELDS)
    lines += [
        "",
        "A set has no fields: reduce it first (`nearest(reds, self.pos).pos`, `mean(reds, it.pos)`, "
        "`count(allocated)`). Dead drones are removed from every set automatically.",
        "",
        "### Operators",
        "",
    ]
    for op, sigs in BINARY_SIGS.items():
        lines.append(f"- `{op}`: {_sig_list(sigs)}")
    for op, sigs in UNARY_SIGS.items():
        lines.append(f"- unary `{op}`: {_sig_list(sigs)}")
    lines += [
        "",
        "`==` and `!=` do not apply to vectors: compare points with `dist(a, b) < 0.01`. "
        "For a dot product use `dot(a, b)`, not `a * b`.",
        "",
        "### Builtins",
        "",
        "A per-element argument (written `T of it`) is an expression evaluated for every member "
        "of the set argument, with `it` naming the member.",
        "",
    ]
    for cat, title in CATEGORIES.items():
        lines.append(f"{title}:")
        for op in OPS.values():
            if op.category != cat:
                continue
            sig = op.signature_text().replace(" | ", "  |  ")
            edge = f" Edge case: {op.edge}." if op.edge else ""
            lines.append(f"- `{sig}` -- {op.doc}.{edge}")
        lines.append("")
    lines += [
        "### Totality: every operation is defined for every input",
        "",
        "A heuristic never fails and never produces NaN or infinity:",
    ]
    for what, edge in OPERATOR_EDGES.items():
        lines.append(f"- `{what}`: {edge}" if what != "overflow" else f"- {edge}")
    lines += [
        "- a reduction over an empty set returns the null agent (`alive = false`, at the target, at rest) "
        "or 0 / false / true as listed above; test it with `exists(a)` or `count(s) > 0`.",
        "- every builtin's edge case is listed with it above.",
        "",
        "### Common mistakes (each is a checker error)",
        "",
        "- Python or NumPy: `def`, `return`, `import`, `np.linalg.norm(v)` (write `norm(v)`), "
        "`math.atan2` (write `atan2`), lists `[x, y]` (write `vec(x, y)`), `len(reds)` (write `count(reds)`).",
        "- statement `if ...:` blocks: use the expression `if c then a else b`.",
        "- misspelt fields: it is `self.pos`, not `self.position`; `self.vel`, not `self.velocity`.",
        "- a missing output: the program must end with `seek`, `move` or `steer`.",
        "- `//` or `/* */` comments: comments start with `#`.",
        "- `==` on vectors, `*` between two vectors, fields on a set (`reds.pos`).",
        "- reading `reds`, `t` or `self.pos` in a `draw` (a draw is fixed at launch).",
        "- a param, let or draw named after a builtin (`param rotate: ...`, `let sign = ...`, `draw limit = ...`): "
        "builtin names are reserved; choose another name.",
    ]
    return "\n".join(lines)


def _keywords(g) -> list[str]:
    """Every keyword of the grammar: its word-like string literals."""
    from hdsl.llm.ebnf import Alt, Lit, Repeat, Seq

    words: set[str] = set()

    def walk(n):
        if isinstance(n, Lit):
            if n.text[:1].isalpha():
                words.add(n.text)
        elif isinstance(n, (Seq,)):
            for i in n.items:
                walk(i)
        elif isinstance(n, Alt):
            for o in n.options:
                walk(o)
        elif isinstance(n, Repeat):
            walk(n.item)

    for r in g.rules.values():
        walk(r.body)
    return sorted(words)


def default_task(n: int) -> str:
    """The task when none is given: propose n new strategies."""
    return (
        f"Propose {n} new defender strategies for the blue team, different from the examples "
        "and from each other (for example: intercepting the attacker that will reach the target "
        "first, splitting the work by `self.slot`, guarding a ring, herding, sweeping, "
        "cooperating through `mates`)."
    )


def standing_instructions(n: int | None) -> str:
    """What every answer must respect, whatever the task: the format, the naming, the
    shipped names, the language. ``n``: how many heuristics to write (None: as many as
    the task asks for)."""
    count = f"Write {n} heuristic{'s' if n != 1 else ''}" if n is not None else "Write the heuristics the task asks for"
    return (
        f"{count}: each in its own ```hdsl block, starting with a `#` comment that says "
        "what it does and what each param means. Give each a new snake_case name (not one of the shipped "
        f"heuristics: {', '.join(_shipped_names())}), give it 1-3 params with sensible ranges, name no param, "
        "let or draw after a builtin or keyword (see \"Reserved names\"), and use only the syntax, values, "
        "fields and builtins listed above."
    )


def _shipped_names() -> list[str]:
    from hdsl.heuristics import PAPER_ORDER

    return list(PAPER_ORDER)


def load_examples(names_or_paths: Sequence[str] | None = None) -> list[tuple[str, str]]:
    """(label, text) of each example: a shipped heuristic's name, or a file path.

    Raises FileNotFoundError / OSError for a missing file; the CLI reports it."""
    from hdsl.heuristics import library_paths

    shipped = {p.stem: p for p in library_paths()}
    out = []
    for item in names_or_paths or DEFAULT_EXAMPLES:
        path = Path(item)
        label = path.name
        if not path.exists() and item in shipped:
            path, label = shipped[item], item
        out.append((label, path.read_text(encoding="utf-8")))
    return out


@dataclass(frozen=True)
class ScoreRow:
    """One heuristic of the library on the scoreboard."""

    name: str
    use: float  # share of the genes of the best teams that run it, 0..1
    origin: str = ""  # "shipped", "base", "added in round 2 (lift +0.05)", ...


@dataclass(frozen=True)
class Scoreboard:
    """What was measured about the current library (``hdslc llm evolve``)."""

    round: int  # the round this prompt is for (1-based)
    rounds: int  # of how many
    measured: str  # how the numbers were measured, one sentence
    rows: tuple[ScoreRow, ...]  # the library, most used first
    weakest: tuple[tuple[int, int, float], ...] = ()  # (reds, blues, P) of the cells where P is lowest
    sources: tuple[tuple[str, str], ...] = ()  # (name, program text) of the most used ones
    taken: tuple[str, ...] = field(default=())  # names no new heuristic may have (the library's, earlier candidates')


def _fence(text: str) -> str:
    """A backtick fence longer than any run of backticks in ``text``."""
    longest = max((len(m) for m in re.findall(r"`+", text)), default=0)
    return "`" * max(3, longest + 1)


def scoreboard_text(board: Scoreboard, quoted: Sequence[str] = ()) -> str:
    """The scoreboard as a prompt section. ``quoted``: names whose source the prompt
    already shows (the examples): not quoted twice."""
    lines = [
        "## The library so far, and how its heuristics are used",
        "",
        f"This is round {board.round} of {board.rounds} of growing the library. {board.measured}",
        "",
        "| heuristic | share of the best teams' defenders | origin |",
        "|---|---:|---|",
    ]
    for row in board.rows:
        lines.append(f"| `{row.name}` | {100 * row.use:.0f}% | {row.origin} |")
    if board.weakest:
        lines += ["", "Cells (reds x blues) where the best team found wins least often, so where a new idea helps most:", ""]
        lines += [f"- {r} reds x {b} blues: the best team wins {p:.0%} of the episodes" for r, b, p in board.weakest]
    shown = [(name, text) for name, text in board.sources if name not in set(quoted)]
    if shown:
        lines += ["", "The most used heuristics, in full:", ""]
        for name, text in shown:
            fence = _fence(text)
            lines += [f"`{name}`:", "", f"{fence}hdsl", text.rstrip("\n"), fence, ""]
    lines += [
        "",
        "Write heuristics that add something the library lacks (a new idea, not a variant of one above with other "
        "numbers): a heuristic is kept only if the best teams do measurably better with it in the library.",
    ]
    if board.taken:
        lines += ["These names are taken; do not reuse them: " + ", ".join(f"`{n}`" for n in board.taken) + "."]
    return "\n".join(lines)


def build_prompt(task: str | None = None, n: int | None = DEFAULT_N, examples: Sequence[tuple[str, str]] | None = None,
                 scoreboard: Scoreboard | None = None) -> str:
    """The whole, self-contained prompt. A custom ``task`` replaces the default task
    (propose ``n`` strategies) but not the standing instructions (format, naming,
    reserved and shipped names), which ask for ``n`` heuristics; ``n=None`` with a
    task leaves the count to the task. ``scoreboard`` adds a section on the current
    library (``hdslc llm evolve``) before the task."""
    if examples is None:
        examples = load_examples()
    parts = [
        "# Writing drone-defence heuristics in hdsl",
        "",
        scenario_text(),
        language_reference(),
        "",
        "## Examples",
        "",
        "These heuristics are part of the shipped library; they check, compile and run.",
        "",
    ]
    for label, text in examples:
        parts += [f"`{label}`:", "", "```hdsl", text.rstrip("\n"), "```", ""]
    if scoreboard is not None:
        parts += [scoreboard_text(scoreboard, [label for label, _ in examples]), ""]
    if not task and n is None:
        n = DEFAULT_N
    parts += ["## Your task", "", task if task else default_task(n), "", standing_instructions(n), ""]
    return "\n".join(parts)
