"""The hdsl type system: float, int, bool, vec2, agent, agent set (and the
observer `self`, an agent with extra fields)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class T(str, Enum):
    FLOAT = "float"
    INT = "int"
    BOOL = "bool"
    VEC2 = "vec2"
    AGENT = "agent"
    SELF = "self"  # an agent with the observer's extra fields; usable wherever an agent is
    SET = "agent set"
    ERROR = "<error>"  # the type of an expression that already has a diagnostic

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class Each:
    """A per-element argument of a set builtin: evaluated once per member of
    the set argument, with `it` naming the member. `of` is its type."""

    of: T

    def __str__(self) -> str:
        return f"{self.of} of it"


ArgType = T | Each


def assignable(src: T, dst: T) -> bool:
    """May a value of type src be used where dst is expected?"""
    if src == dst or src == T.ERROR or dst == T.ERROR:
        return True
    if src == T.INT and dst == T.FLOAT:
        return True
    if src == T.SELF and dst == T.AGENT:
        return True
    return False


def unify(a: T, b: T) -> T | None:
    """The common type of the branches of an `if`, or None."""
    if a == b:
        return a
    if T.ERROR in (a, b):
        return T.ERROR
    if {a, b} == {T.INT, T.FLOAT}:
        return T.FLOAT
    if {a, b} == {T.SELF, T.AGENT}:
        return T.AGENT
    return None


# Fields of each record type: name -> (type, meaning)
AGENT_FIELDS: dict[str, tuple[T, str]] = {
    "pos": (T.VEC2, "position"),
    "vel": (T.VEC2, "velocity (speed along heading)"),
    "heading": (T.FLOAT, "heading, radians"),
    "speed": (T.FLOAT, "speed"),
    "alive": (T.BOOL, "false for the null agent a reduction over an empty set returns"),
    "index": (T.INT, "index of the agent in its team (-1 for the null agent)"),
    "max_speed": (T.FLOAT, "the agent's top speed"),
}

SELF_FIELDS: dict[str, tuple[T, str]] = {
    **AGENT_FIELDS,
    "min_speed": (T.FLOAT, "the slowest this agent can fly"),
    "turn_rate": (T.FLOAT, "maximum turn rate, radians per second"),
    "spawn_pos": (T.VEC2, "where this agent started the episode"),
    "spawn_heading": (T.FLOAT, "the heading this agent started with"),
    "squad": (T.INT, "the sub-team this agent belongs to"),
    "slot": (T.INT, "this agent's index within its sub-team (0-based)"),
    "squad_size": (T.INT, "the number of agents in this agent's sub-team"),
}

# Fields of `self` that are fixed for the whole episode: the only ones a `draw` may read.
SPAWN_FIELDS = frozenset({"index", "max_speed", "min_speed", "turn_rate", "spawn_pos", "spawn_heading", "squad", "slot", "squad_size"})

VEC2_FIELDS: dict[str, tuple[T, str]] = {
    "x": (T.FLOAT, "first component"),
    "y": (T.FLOAT, "second component"),
}


def fields_of(t: T) -> dict[str, tuple[T, str]] | None:
    return {T.AGENT: AGENT_FIELDS, T.SELF: SELF_FIELDS, T.VEC2: VEC2_FIELDS}.get(t)


# The values a program sees, by program kind: name -> (type, obs attribute, meaning).
OBSERVATIONS: dict[str, dict[str, tuple[T, str, str]]] = {
    "heuristic": {
        "self": (T.SELF, "me", "the defender running this heuristic"),
        "target": (T.VEC2, "target", "position of the defended target"),
        "reds": (T.SET, "foes", "every living attacker"),
        "allocated": (T.SET, "allocated", "the living attackers allocated to my sub-team (all reds when the team is one sub-team)"),
        "mates": (T.SET, "mates", "the other living defenders of my sub-team"),
        "team": (T.SET, "team", "every living defender, me included"),
        "t": (T.FLOAT, "t", "time since the episode began, seconds"),
        "dt": (T.FLOAT, "dt", "the simulation time step, seconds"),
    },
    "attacker": {
        "self": (T.SELF, "me", "the attacker running this program"),
        "target": (T.VEC2, "target", "position of the target being attacked"),
        "blues": (T.SET, "foes", "every living defender"),
        "mates": (T.SET, "mates", "the other living attackers of my group"),
        "team": (T.SET, "team", "every living attacker, me included"),
        "t": (T.FLOAT, "t", "time since the episode began, seconds"),
        "dt": (T.FLOAT, "dt", "the simulation time step, seconds"),
    },
}

CONSTANTS: dict[str, tuple[T, float, str]] = {
    "pi": (T.FLOAT, 3.141592653589793, "the ratio of a circle's circumference to its diameter"),
}
