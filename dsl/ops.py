"""The op table: every builtin of hdsl, declared once.

Each entry holds the builtin's type signatures, its meaning, its documented
result on edge cases (the language is total), its JAX lowering (a code template
over the compiled prelude, kept as text so this package never imports jax) and
the name of its NumPy reference implementation (in hdsl.compiler.refops). The
checker, the lowering, the reference interpreter, the docs, `hdslc builtins`
and the LLM prompt all read this table; nothing else lists builtins.

Template placeholders: {0}, {1}, ... the lowered arguments (a per-element
argument arrives as the array of its values over the set's members);
{target} the target position (for the null agent); {key} the PRNG key in
scope; {site} a unique integer per call site.
"""

from __future__ import annotations

from dataclasses import dataclass

from hdsl.dsl.types import Each, T

F, I, B, V, AG, S = T.FLOAT, T.INT, T.BOOL, T.VEC2, T.AGENT, T.SET


@dataclass(frozen=True)
class Sig:
    args: tuple
    result: T

    def __str__(self) -> str:
        return f"({', '.join(str(a) for a in self.args)}) -> {self.result}"


@dataclass(frozen=True)
class Op:
    name: str
    sigs: tuple[Sig, ...]
    arg_names: tuple[str, ...]
    doc: str
    category: str
    lower: str
    ref: str
    edge: str = ""  # the documented result on degenerate input
    random: bool = False  # draws from a key

    def signature_text(self) -> str:
        out = []
        for s in self.sigs:
            parts = []
            for n, a in zip(self.arg_names, s.args):
                parts.append(f"{n}: {a}")
            out.append(f"{self.name}({', '.join(parts)}) -> {s.result}")
        return " | ".join(out)


def _op(name, sigs, arg_names, doc, category, lower, edge="", random=False):
    sigs = tuple(Sig(tuple(a), r) for a, r in sigs)
    return Op(name, sigs, tuple(arg_names), doc, category, lower, name, edge, random)


_NUM2 = [((F, F), F), ((I, I), I)]

OPS: dict[str, Op] = {
    op.name: op
    for op in [
        # ---------------------------------------------------------- math
        _op("sin", [((F,), F)], ["x"], "sine of x (radians)", "math", "jnp.sin({0})"),
        _op("cos", [((F,), F)], ["x"], "cosine of x (radians)", "math", "jnp.cos({0})"),
        _op("atan2", [((F, F), F)], ["y", "x"], "the angle of the point (x, y), in [-pi, pi]", "math", "_atan2({0}, {1})", "atan2(0, 0) = 0"),
        _op("sqrt", [((F,), F)], ["x"], "square root", "math", "_sqrt({0})", "sqrt(x) = 0 for x < 0"),
        _op("exp", [((F,), F)], ["x"], "e to the power x", "math", "_exp({0})", "x is capped at 60 (exp(60) ~ 1.1e26), so the result stays finite"),
        _op("log", [((F,), F)], ["x"], "natural logarithm", "math", "_log({0})", "x is floored at 1e-30: log(0) = log(-1) = -69.08"),
        _op("abs", [((F,), F), ((I,), I)], ["x"], "absolute value", "math", "jnp.abs({0})"),
        _op("sign", [((F,), F), ((I,), I)], ["x"], "-1, 0 or 1", "math", "_sign({0})"),
        _op("floor", [((F,), I)], ["x"], "the largest integer <= x", "math", "_floor({0})", "saturates at the int32 range"),
        _op("ceil", [((F,), I)], ["x"], "the smallest integer >= x", "math", "_ceil({0})", "saturates at the int32 range"),
        _op("round", [((F,), I)], ["x"], "x rounded to the nearest integer (halves to even)", "math", "_round({0})", "saturates at the int32 range"),
        _op("float", [((F,), F)], ["x"], "x as a float (ints convert implicitly too)", "math", "jnp.float32({0})"),
        _op("min", _NUM2, ["a", "b"], "the smaller of a and b", "math", "jnp.minimum({0}, {1})"),
        _op("max", _NUM2, ["a", "b"], "the larger of a and b", "math", "jnp.maximum({0}, {1})"),
        _op("clip", [((F, F, F), F), ((I, I, I), I)], ["x", "lo", "hi"], "x limited to [lo, hi]", "math", "_clip({0}, {1}, {2})", "if lo > hi the result is lo"),
        _op("wrap_angle", [((F,), F)], ["a"], "the angle a wrapped into [-pi, pi)", "math", "_wrap_angle({0})"),
        _op("lerp", [((F, F, F), F), ((V, V, F), V)], ["a", "b", "t"], "a + (b - a) * t", "math", "_lerp({0}, {1}, {2})"),
        # ---------------------------------------------------------- vectors
        _op("vec", [((F, F), V)], ["x", "y"], "the vector (x, y)", "vector", "_vec({0}, {1}, {target})"),
        _op("norm", [((V,), F)], ["v"], "length of v", "vector", "_norm({0})"),
        _op("unit", [((V,), V)], ["v"], "v scaled to length 1", "vector", "_unit({0})", "unit(vec(0, 0)) = vec(0, 0)"),
        _op("dot", [((V, V), F)], ["a", "b"], "dot product", "vector", "_dot({0}, {1})"),
        _op("cross", [((V, V), F)], ["a", "b"], "2-D cross product a.x*b.y - a.y*b.x (positive when b is counter-clockwise of a)", "vector", "_cross({0}, {1})"),
        _op("dist", [((V, V), F)], ["a", "b"], "distance between points a and b", "vector", "_dist({0}, {1})"),
        _op("angle_of", [((V,), F)], ["v"], "the direction of v, radians in [-pi, pi]", "vector", "_angle_of({0})", "angle_of(vec(0, 0)) = 0"),
        _op("from_angle", [((F,), V)], ["a"], "the unit vector pointing at angle a", "vector", "_from_angle({0}, {target})"),
        _op("rotate", [((V, F), V)], ["v", "a"], "v rotated counter-clockwise by a radians", "vector", "_rotate({0}, {1})"),
        _op("perp", [((V,), V)], ["v"], "v rotated by +90 degrees", "vector", "_perp({0})"),
        _op("limit", [((V, F), V)], ["v", "m"], "v shortened to length at most m", "vector", "_limit({0}, {1})", "m < 0 acts as 0"),
        # ---------------------------------------------------------- agents and sets
        _op("nearest", [((S, V), AG)], ["set", "p"], "the member of set nearest to point p", "set", "_nearest({0}, {1}, {target})", "empty set: the null agent (alive = false, at the target, at rest); ties: the lowest index"),
        _op("argmin", [((S, Each(F)), AG)], ["set", "key"], "the member with the smallest key", "set", "_argmin({0}, {1}, {target})", "empty set: the null agent; ties: the lowest index"),
        _op("argmax", [((S, Each(F)), AG)], ["set", "key"], "the member with the largest key", "set", "_argmax({0}, {1}, {target})", "empty set: the null agent; ties: the lowest index"),
        _op("rank", [((S, I, Each(F)), AG)], ["set", "k", "key"], "the k-th member by ascending key (k = 0 is the smallest)", "set", "_rank({0}, {1}, {2}, {target})", "k is clipped to 0..count-1; empty set: the null agent; ties: the lowest index first"),
        _op("count", [((S,), I)], ["set"], "the number of members", "set", "_count({0})"),
        _op("filter", [((S, Each(B)), S)], ["set", "keep"], "the members for which keep holds", "set", "_filter({0}, {1})"),
        _op("any", [((S, Each(B)), B)], ["set", "pred"], "whether pred holds for some member", "set", "_any({0}, {1})", "empty set: false"),
        _op("all", [((S, Each(B)), B)], ["set", "pred"], "whether pred holds for every member", "set", "_all({0}, {1})", "empty set: true"),
        _op("sum", [((S, Each(F)), F), ((S, Each(V)), V)], ["set", "value"], "the sum of value over the members", "set", "_sum({0}, {1})", "empty set: 0"),
        _op("mean", [((S, Each(F)), F), ((S, Each(V)), V)], ["set", "value"], "the mean of value over the members", "set", "_mean({0}, {1})", "empty set: 0"),
        _op("min_of", [((S, Each(F)), F)], ["set", "value"], "the smallest value over the members", "set", "_min_of({0}, {1})", "empty set: 0"),
        _op("max_of", [((S, Each(F)), F)], ["set", "value"], "the largest value over the members", "set", "_max_of({0}, {1})", "empty set: 0"),
        _op("exists", [((AG,), B)], ["a"], "whether a is a real agent (false for the null agent of an empty reduction)", "set", "{0}.alive"),
        _op("intercept", [((AG, AG), V)], ["pursuer", "quarry"], "where pursuer, flying straight at its max_speed, meets quarry if quarry keeps its velocity", "set", "_intercept({0}, {1})", "no interception (quarry too fast, or max_speed 0): the quarry's position advanced by the time the pursuer needs to reach where it is now"),
        # ---------------------------------------------------------- randomness
        _op("uniform", [((F, F), F)], ["lo", "hi"], "a uniform random draw in [lo, hi): fresh every step in a `let`, fixed for the episode in a `draw`", "random", "_uniform({key}, {site}, {0}, {1})", "deterministic for a given seed; each call site draws its own stream", random=True),
    ]
}

CATEGORIES = {
    "math": "Math",
    "vector": "Vectors",
    "set": "Agents and sets",
    "random": "Randomness",
}

# Operators: op -> list of (left, right, result); unary: op -> list of (operand, result)
BINARY_SIGS = {
    "+": [(F, F, F), (I, I, I), (V, V, V)],
    "-": [(F, F, F), (I, I, I), (V, V, V)],
    "*": [(I, I, I), (F, F, F), (F, V, V), (V, F, V)],
    "/": [(F, F, F), (V, F, V)],
    "%": [(I, I, I), (F, F, F)],
    "<": [(F, F, B)],
    "<=": [(F, F, B)],
    ">": [(F, F, B)],
    ">=": [(F, F, B)],
    "==": [(I, I, B), (F, F, B), (B, B, B)],
    "!=": [(I, I, B), (F, F, B), (B, B, B)],
    "and": [(B, B, B)],
    "or": [(B, B, B)],
}
UNARY_SIGS = {"-": [(F, F), (I, I), (V, V)], "not": [(B, B)]}

OPERATOR_EDGES = {
    "/": "x / 0 = 0 (and v / 0 = vec(0, 0)); int / int is a float division",
    "%": "floored modulo, the sign of the divisor; x % 0 = 0",
    "overflow": "float arithmetic is IEEE float32; a quotient that would overflow saturates at +-1e30; every output is sanitised (NaN -> 0) and clipped to +-1e6 (steer to [-1, 1])",
}
