"""Lowering: a checked program → readable, branch-free jax.numpy source.

This is the one code generator: `hdslc compile` writes its output to a file,
and the in-process table compiles the very same text. Generated identifiers are
derived from checked names (which the grammar restricts to [A-Za-z_][A-Za-z0-9_]*)
with a prefix, numbers are emitted with repr(), and no text a user wrote is
ever emitted as code: only identifiers and numeric literals derived from it.

Shapes: a heuristic function sees one agent. Scalars are (), vec2 is (2,), an
agent set has a leading member axis. A per-element argument (`it`) becomes a
nested function vmapped over the set, so nested reductions need no special
shape bookkeeping.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from hdsl.dsl import ast as A
from hdsl.dsl.checker import CheckedProgram
from hdsl.dsl.ops import OPS
from hdsl.dsl.types import CONSTANTS, OBSERVATIONS, Each, T

_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")

_BIN_INFIX = {
    A.BinOp.ADD: "+", A.BinOp.SUB: "-", A.BinOp.MUL: "*",
    A.BinOp.LT: "<", A.BinOp.LE: "<=", A.BinOp.GT: ">", A.BinOp.GE: ">=",
    A.BinOp.EQ: "==", A.BinOp.NE: "!=",
}


def ident(prefix: str, name: str) -> str:
    """A generated identifier. Names come from the grammar's NAME token; check anyway."""
    if not _IDENT.match(name):
        raise ValueError(f"refusing to emit identifier from {name!r}")
    return f"{prefix}{name}"


def function_name(program_name: str, kind: str = "heuristic") -> str:
    return ident("h_" if kind == "heuristic" else "a_", program_name)


@dataclass
class _Block:
    indent: str
    lines: list[str] = field(default_factory=list)

    def emit(self, line: str) -> None:
        self.lines.append(self.indent + line)


class _Lowerer:
    def __init__(self, cp: CheckedProgram):
        self.cp = cp
        self.names: dict[str, str] = {}  # hdsl binding -> python identifier
        self.it_names: list[str] = []
        self.tmp = 0
        self.observations = OBSERVATIONS[cp.kind]

    def fresh(self, stem: str) -> str:
        self.tmp += 1
        return f"_{stem}{self.tmp}"

    def function(self) -> str:
        prog = self.cp.program
        fname = function_name(prog.name, prog.kind)
        head = [f"def {fname}(obs, ig, fg, key, ekey):", f'    """{prog.kind} {prog.name} ({_safe_doc(self.cp.path)}:{prog.span.line})."""']
        block = _Block("    ")
        n_int = n_float = 0
        for decl in prog.decls:
            if isinstance(decl, A.Param):
                var = ident("p_", decl.name)
                if decl.type == "int":
                    block.emit(f"{var} = _param_int(ig[{n_int}], {int(decl.lo.value)}, {int(decl.hi.value)})")
                    n_int += 1
                else:
                    block.emit(f"{var} = _param_float(fg[{n_float}], {float(decl.lo.value)!r}, {float(decl.hi.value)!r})")
                    n_float += 1
                self.names[decl.name] = var
            elif isinstance(decl, A.Draw):
                var = ident("d_", decl.name)
                self.key = "ekey"
                code = self.expr(decl.expr, block)
                block.emit(f"{var} = {code}")
                self.names[decl.name] = var
            else:
                var = ident("v_", decl.name)
                self.key = "key"
                code = self.expr(decl.expr, block)
                block.emit(f"{var} = {code}")
                self.names[decl.name] = var
        self.key = "key"
        out = prog.output
        if isinstance(out, A.Seek):
            block.emit(f"return _seek({self.expr(out.point, block)})")
        elif isinstance(out, A.Move):
            block.emit(f"return _move({self.expr(out.velocity, block)})")
        else:
            turn = self.expr(out.turn, block)
            accel = self.expr(out.accel, block)
            block.emit(f"return _steer({turn}, {accel}, obs.target)")
        return "\n".join(head + block.lines)

    # ------------------------------------------------------------ expressions

    def expr(self, e, block: _Block) -> str:
        if isinstance(e, A.Num):
            return repr(int(e.value)) if e.is_int else repr(float(e.value))
        if isinstance(e, A.Bool):
            return "True" if e.value else "False"
        if isinstance(e, A.Name):
            if e.id == "it":
                return self.it_names[-1]
            if e.id in self.names:
                return self.names[e.id]
            if e.id in CONSTANTS:
                return repr(CONSTANTS[e.id][1])
            return f"obs.{self.observations[e.id][1]}"
        if isinstance(e, A.Field):
            obj = self.expr(e.obj, block)
            if self.cp.type_of(e.obj) == T.VEC2:
                return f"{obj}[{0 if e.name == 'x' else 1}]"
            return f"{obj}.{e.name}"
        if isinstance(e, A.Unary):
            x = self.expr(e.operand, block)
            return f"jnp.logical_not({x})" if e.op is A.UnOp.NOT else f"(-{x})"
        if isinstance(e, A.Binary):
            return self.binary(e, block)
        if isinstance(e, A.If):
            c = self.expr(e.cond, block)
            a = self.expr(e.then, block)
            b = self.expr(e.else_, block)
            if self.cp.type_of(e) == T.SET:
                return f"_select_set({c}, {a}, {b})"
            if self.cp.type_of(e) in (T.AGENT, T.SELF):
                return f"_select({c}, {a}, {b})"
            return f"jnp.where({c}, {a}, {b})"
        if isinstance(e, A.Call):
            return self.call(e, block)
        raise TypeError(f"cannot lower {e!r}")  # pragma: no cover

    def binary(self, e: A.Binary, block: _Block) -> str:
        a = self.expr(e.left, block)
        b = self.expr(e.right, block)
        if e.op is A.BinOp.AND:
            return f"jnp.logical_and({a}, {b})"
        if e.op is A.BinOp.OR:
            return f"jnp.logical_or({a}, {b})"
        if e.op is A.BinOp.DIV:
            if self.cp.type_of(e.left) == T.VEC2:
                return f"_vdiv({a}, {b})"
            return f"_div({a}, {b})"
        if e.op is A.BinOp.MOD:
            return f"_mod({a}, {b})"
        return f"({a} {_BIN_INFIX[e.op]} {b})"

    def call(self, e: A.Call, block: _Block) -> str:
        op = OPS[e.func]
        sig = self.cp.sigs[id(e)]
        args: list[str] = []
        set_var = None
        for i, (a, want) in enumerate(zip(e.args, sig.args)):
            if isinstance(want, Each):
                args.append(self.each(a, set_var, block))
            else:
                code = self.expr(a, block)
                if i == 0 and want == T.SET and any(isinstance(w, Each) for w in sig.args):
                    set_var = self.fresh("s")
                    block.emit(f"{set_var} = {code}")
                    code = set_var
                args.append(code)
        fill = {"target": "obs.target", "key": self.key, "site": str(self.cp.sites.get(id(e), 0))}
        return op.lower.format(*args, **fill)

    def each(self, e, set_var: str, block: _Block) -> str:
        """A per-element argument: a nested function of `it`, vmapped over the set."""
        it = f"it{len(self.it_names) + 1}"
        fname = self.fresh("each")
        inner = _Block(block.indent + "    ")
        self.it_names.append(it)
        code = self.expr(e, inner)
        self.it_names.pop()
        block.emit(f"def {fname}({it}):")
        block.lines.extend(inner.lines)
        # the value carries the element's batch axes even when it does not depend on `it`
        lift = "_each_vec" if self.cp.type_of(e) == T.VEC2 else "_each_value"
        block.emit(f"    return {lift}({code}, {it}.alive)")
        return f"jax.vmap({fname})({set_var})"


def _safe_doc(path: str) -> str:
    """A path for a docstring: printable, no quotes or backslashes."""
    return "".join(c for c in path if c.isprintable() and c not in "\"'\\") or "<string>"


def lower_program(cp: CheckedProgram) -> str:
    """The source of one heuristic function."""
    return _Lowerer(cp).function()
