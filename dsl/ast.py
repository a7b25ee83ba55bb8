"""The typed AST: frozen dataclasses, one per node kind, each with a source span.

Spans (and nothing else) are excluded from equality, so ``parse(format(m)) == m``
holds whenever formatting preserves meaning. Comments are part of the tree
(attached to the statement they precede or trail) so the formatter keeps them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Union

from hdsl.dsl.diagnostics import NO_SPAN, Span


def _span() -> Span:
    return field(default=NO_SPAN, compare=False, repr=False)


class BinOp(str, Enum):
    ADD = "+"
    SUB = "-"
    MUL = "*"
    DIV = "/"
    MOD = "%"
    LT = "<"
    LE = "<="
    GT = ">"
    GE = ">="
    EQ = "=="
    NE = "!="
    AND = "and"
    OR = "or"


class UnOp(str, Enum):
    NEG = "-"
    NOT = "not"


# ---------------------------------------------------------------- expressions


@dataclass(frozen=True)
class Num:
    value: float | int
    is_int: bool
    span: Span = _span()


@dataclass(frozen=True)
class Bool:
    value: bool
    span: Span = _span()


@dataclass(frozen=True)
class Name:
    id: str
    span: Span = _span()


@dataclass(frozen=True)
class Field:
    obj: "Expr"
    name: str
    span: Span = _span()
    name_span: Span = _span()


@dataclass(frozen=True)
class Call:
    func: str
    args: tuple["Expr", ...]
    span: Span = _span()
    func_span: Span = _span()


@dataclass(frozen=True)
class Unary:
    op: UnOp
    operand: "Expr"
    span: Span = _span()


@dataclass(frozen=True)
class Binary:
    op: BinOp
    left: "Expr"
    right: "Expr"
    span: Span = _span()


@dataclass(frozen=True)
class If:
    cond: "Expr"
    then: "Expr"
    else_: "Expr"
    span: Span = _span()


Expr = Union[Num, Bool, Name, Field, Call, Unary, Binary, If]


# ---------------------------------------------------------------- statements


@dataclass(frozen=True)
class Param:
    name: str
    type: str  # "float" | "int"
    lo: Num
    hi: Num
    default: Num
    span: Span = _span()
    name_span: Span = _span()
    comments: tuple[str, ...] = ()
    trailing: str | None = None


@dataclass(frozen=True)
class Draw:
    """A value drawn once per episode (per agent), at spawn."""

    name: str
    expr: Expr
    span: Span = _span()
    name_span: Span = _span()
    comments: tuple[str, ...] = ()
    trailing: str | None = None


@dataclass(frozen=True)
class Let:
    name: str
    expr: Expr
    span: Span = _span()
    name_span: Span = _span()
    comments: tuple[str, ...] = ()
    trailing: str | None = None


Decl = Union[Param, Draw, Let]


@dataclass(frozen=True)
class Seek:
    """Fly to a point at full speed."""

    point: Expr
    span: Span = _span()
    comments: tuple[str, ...] = ()
    trailing: str | None = None


@dataclass(frozen=True)
class Move:
    """Fly with a desired velocity."""

    velocity: Expr
    span: Span = _span()
    comments: tuple[str, ...] = ()
    trailing: str | None = None


@dataclass(frozen=True)
class Steer:
    """Raw (turn, accel), each clipped to [-1, 1]."""

    turn: Expr
    accel: Expr
    span: Span = _span()
    comments: tuple[str, ...] = ()
    trailing: str | None = None


Output = Union[Seek, Move, Steer]


@dataclass(frozen=True)
class Program:
    kind: str  # "heuristic" | "attacker"
    name: str
    decls: tuple[Decl, ...]
    output: Output
    span: Span = _span()
    name_span: Span = _span()
    comments: tuple[str, ...] = ()
    trailing: str | None = None
    closing_comments: tuple[str, ...] = ()  # comments between the output and "}"

    @property
    def params(self) -> tuple[Param, ...]:
        return tuple(d for d in self.decls if isinstance(d, Param))


@dataclass(frozen=True)
class Module:
    programs: tuple[Program, ...]
    path: str = field(default="<string>", compare=False)
    end_comments: tuple[str, ...] = ()  # comments after the last program


class Visitor:
    """One traversal for every pass over the tree (after jinja's ``visitor.py``):
    ``visit(node, ...)`` calls ``visit_<ClassName>(node, ...)``, e.g. ``visit_Binary``,
    or ``generic_visit`` when the subclass has no method for that class. Passes
    subclass it instead of writing an ``isinstance`` ladder per pass."""

    def visit(self, node, *args, **kwargs):
        method = getattr(self, "visit_" + type(node).__name__, None)
        if method is None:
            return self.generic_visit(node, *args, **kwargs)
        return method(node, *args, **kwargs)

    def generic_visit(self, node, *args, **kwargs):
        raise TypeError(f"{type(self).__name__} cannot visit {type(node).__name__}: {node!r}")


def walk(node):
    """Every expression node under (and including) ``node``, parents before children."""
    stack = [node]
    while stack:
        n = stack.pop()
        yield n
        stack.extend(reversed(children(n)))


def children(node) -> tuple:
    """The direct sub-expressions of an expression node, in source order."""
    if isinstance(node, Field):
        return (node.obj,)
    if isinstance(node, Call):
        return node.args
    if isinstance(node, Unary):
        return (node.operand,)
    if isinstance(node, Binary):
        return (node.left, node.right)
    if isinstance(node, If):
        return (node.cond, node.then, node.else_)
    return ()


def dump(node, indent: int = 0) -> str:
    """A stable, readable dump of a tree (spans included) for golden files."""
    pad = "  " * indent
    if isinstance(node, Module):
        return "\n".join(dump(p, indent) for p in node.programs) + "\n"
    if isinstance(node, (list, tuple)):
        return "\n".join(dump(n, indent) for n in node)
    name = type(node).__name__
    span = getattr(node, "span", None)
    where = f" @{span.line}:{span.col}-{span.end_line}:{span.end_col}" if span is not None else ""
    scalars = []
    kids = []
    for f in node.__dataclass_fields__.values():
        if f.name in ("span", "name_span", "func_span"):
            continue
        v = getattr(node, f.name)
        if isinstance(v, (Num, Bool, Name, Field, Call, Unary, Binary, If, Param, Draw, Let, Seek, Move, Steer)):
            kids.append((f.name, v))
        elif isinstance(v, tuple) and v and not isinstance(v[0], str):
            kids.append((f.name, v))
        elif isinstance(v, Enum):
            scalars.append(f"{f.name}={v.value!r}")
        elif v not in ((), None):
            scalars.append(f"{f.name}={v!r}")
    lines = [f"{pad}{name}{where} {' '.join(scalars)}".rstrip()]
    for fname, v in kids:
        lines.append(f"{pad}  .{fname}:")
        lines.append(dump(v, indent + 2))
    return "\n".join(lines)
