"""Name resolution and static type checking.

``check(module)`` returns ``(CheckedModule, diagnostics)``. Every error in the
file is reported: an ill-typed expression gets the type ERROR, which is
compatible with everything, so one mistake does not cascade into many.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hdsl.dsl import ast as A
from hdsl.dsl.diagnostics import Diagnostic, Span, did_you_mean
from hdsl.dsl.ops import BINARY_SIGS, OPS, UNARY_SIGS, Op, Sig
from hdsl.dsl.types import CONSTANTS, OBSERVATIONS, SPAWN_FIELDS, Each, T, assignable, fields_of, unify

MAX_INT_RANGE = 1_000_000
MAX_EACH_DEPTH = 32  # per-element arguments inside per-element arguments (Python allows 100 indentation levels)


@dataclass
class CheckedProgram:
    """A program with the facts later phases need: the type of every
    expression node, the signature chosen at every call, the random call
    sites. Keyed by node identity; the program keeps its nodes alive."""

    program: A.Program
    path: str
    types: dict[int, T] = field(default_factory=dict)
    sigs: dict[int, Sig] = field(default_factory=dict)
    sites: dict[int, int] = field(default_factory=dict)  # id(call) -> random call-site number
    binding_types: dict[str, T] = field(default_factory=dict)

    def type_of(self, node) -> T:
        return self.types[id(node)]

    @property
    def name(self) -> str:
        return self.program.name

    @property
    def kind(self) -> str:
        return self.program.kind

    @property
    def params(self) -> tuple[A.Param, ...]:
        return self.program.params


@dataclass
class CheckedModule:
    module: A.Module
    programs: tuple[CheckedProgram, ...]


_BIND_PARAM, _BIND_DRAW, _BIND_LET, _BIND_OBS, _BIND_CONST = "param", "draw", "let", "observation", "constant"


class _Checker(A.Visitor):
    def __init__(self, path: str):
        self.path = path
        self.diags: list[Diagnostic] = []

    def error(self, span: Span, message: str, code: str, *notes: str) -> None:
        self.diags.append(Diagnostic(self.path, span, message, code, notes=tuple(notes)))

    # ------------------------------------------------------------ programs

    def program(self, prog: A.Program) -> CheckedProgram:
        cp = CheckedProgram(prog, self.path)
        self.cp = cp
        self.kind = prog.kind
        self.scope: dict[str, tuple[T, str]] = {}
        for name, (t, _attr, _doc) in OBSERVATIONS[prog.kind].items():
            self.scope[name] = (t, _BIND_OBS)
        for name, (t, _v, _doc) in CONSTANTS.items():
            self.scope[name] = (t, _BIND_CONST)
        self.site = 0
        self.it_stack: list[T] = []
        # > 0 while checking the arguments of a call that is not a builtin: which of them are
        # per-element cannot be told, so `it` there is not a second error (the call's is the one)
        self.unknown_call = 0
        self.in_draw = False
        for decl in prog.decls:
            if isinstance(decl, A.Param):
                self.param(decl)
            elif isinstance(decl, A.Draw):
                self.in_draw = True
                t = self.expr(decl.expr)
                self.in_draw = False
                self.bind(decl.name, decl.name_span, t, _BIND_DRAW)
                if t == T.SET or t in (T.AGENT, T.SELF):
                    self.error(decl.expr.span, f"a draw must be a number, a bool or a vec2, not {t}", "draw-scope")
            else:
                t = self.expr(decl.expr)
                self.bind(decl.name, decl.name_span, t, _BIND_LET)
        self.output(prog.output)
        cp.binding_types = {k: v[0] for k, v in self.scope.items() if v[1] in (_BIND_PARAM, _BIND_DRAW, _BIND_LET)}
        return cp

    def bind(self, name: str, span: Span, t: T, how: str) -> None:
        if name in self.scope:
            prev = self.scope[name][1]
            what = {"observation": "an observation value", "constant": "a constant"}.get(prev, f"already a {prev}")
            self.error(span, f"cannot redefine '{name}': it is {what}", "redefinition")
            return
        if name == "it":
            self.error(span, "'it' is reserved for the element of a set builtin", "redefinition")
            return
        if name in OPS:
            # One diagnostic, at the declaration. The name is still bound (with its declared
            # type), so later uses check as the author meant instead of each reporting
            # "'rotate' is a builtin function; call it as rotate(...)", the wrong fix.
            self.error(span, f"'{name}' is the name of a builtin and cannot be used as a {how} name", "redefinition",
                       f"rename the {how}, e.g. '{name}_{'amount' if how == _BIND_PARAM else 'value'}'; builtin names and keywords are reserved")
        self.scope[name] = (t, how)

    def param(self, p: A.Param) -> None:
        lo, hi, default = p.lo, p.hi, p.default
        ok = True
        if p.type == "int":
            for v, what in ((lo, "lower bound"), (hi, "upper bound"), (default, "default")):
                if not v.is_int:
                    self.error(v.span, f"the {what} of int param '{p.name}' must be an integer, not {v.value!r}", "param-range")
                    ok = False
        if ok and not hi.value > lo.value:
            self.error(p.span, f"param '{p.name}': the range {lo.value}..{hi.value} is empty; write LO..HI with LO < HI", "param-range")
            ok = False
        if ok and not (lo.value <= default.value <= hi.value):
            self.error(default.span, f"param '{p.name}': default {default.value} is outside {lo.value}..{hi.value}", "param-range")
        if ok and p.type == "int" and hi.value - lo.value > MAX_INT_RANGE:
            self.error(p.span, f"param '{p.name}': int range is too wide (at most {MAX_INT_RANGE:,} values)", "param-range")
        for v in (lo, hi, default):
            if abs(v.value) > 1e6:
                self.error(v.span, f"param '{p.name}': bounds and defaults must lie within +-1e6", "param-range")
                break
        self.bind(p.name, p.name_span, T.INT if p.type == "int" else T.FLOAT, _BIND_PARAM)

    def output(self, out) -> None:
        if isinstance(out, A.Seek):
            self.expect(out.point, T.VEC2, "seek needs a point (vec2)")
        elif isinstance(out, A.Move):
            self.expect(out.velocity, T.VEC2, "move needs a velocity (vec2)")
        else:
            self.expect(out.turn, T.FLOAT, "steer needs a float turn")
            self.expect(out.accel, T.FLOAT, "steer needs a float accel")

    def expect(self, e: A.Expr, want: T, context: str) -> T:
        t = self.expr(e)
        if not assignable(t, want):
            self.error(e.span, f"{context}, got {t}", "type")
        return t

    # ------------------------------------------------------------ expressions

    def expr(self, e) -> T:
        t = self._expr(e)
        self.cp.types[id(e)] = t
        return t

    def _expr(self, e) -> T:
        return self.visit(e)  # visit_<node class> below; A.Visitor raises TypeError for a non-expression

    def visit_Num(self, e: A.Num) -> T:
        if e.is_int and abs(e.value) > 2**31 - 1:
            self.error(e.span, f"integer literal {e.value} does not fit in 32 bits", "literal")
            return T.ERROR
        if not e.is_int and abs(e.value) > 1e30:
            self.error(e.span, "float literal is too large (the limit is 1e30)", "literal")
            return T.ERROR
        return T.INT if e.is_int else T.FLOAT

    def visit_Bool(self, e: A.Bool) -> T:
        return T.BOOL

    def visit_Name(self, e: A.Name) -> T:
        return self.name(e)

    def visit_Field(self, e: A.Field) -> T:
        return self.field(e)

    def visit_Call(self, e: A.Call) -> T:
        return self.call(e)

    def visit_Unary(self, e: A.Unary) -> T:
        t = self.expr(e.operand)
        if t == T.ERROR:
            return T.ERROR
        for operand, result in UNARY_SIGS[e.op.value]:  # an exact match first: -1 is an int
            if t == operand:
                return result
        for operand, result in UNARY_SIGS[e.op.value]:
            if assignable(t, operand):
                return result
        self.error(e.span, f"operator '{e.op.value}' does not apply to {t}", "operator")
        return T.ERROR

    def visit_Binary(self, e: A.Binary) -> T:
        lt, rt = self.expr(e.left), self.expr(e.right)
        if T.ERROR in (lt, rt):
            return T.ERROR
        for l, r, result in BINARY_SIGS[e.op.value]:
            if lt == l and rt == r:
                return result
        for l, r, result in BINARY_SIGS[e.op.value]:
            if assignable(lt, l) and assignable(rt, r):
                return result
        hint = ()
        if e.op.value in ("==", "!=") and T.VEC2 in (lt, rt):
            hint = ("compare vectors by distance, e.g. dist(a, b) < 1e-3",)
        if e.op.value == "*" and lt == rt == T.VEC2:
            hint = ("for the dot product use dot(a, b)",)
        self.error(e.span, f"operator '{e.op.value}' does not apply to {lt} and {rt}", "operator", *hint)
        return T.ERROR

    def visit_If(self, e: A.If) -> T:
        self.expect(e.cond, T.BOOL, "the condition of if must be a bool")
        a, b = self.expr(e.then), self.expr(e.else_)
        u = unify(a, b)
        if u is None:
            self.error(e.span, f"the branches of if have different types: {a} and {b}", "type")
            return T.ERROR
        return u

    def name(self, e: A.Name) -> T:
        if e.id == "it":
            if not self.it_stack and self.unknown_call:
                return T.ERROR
            if not self.it_stack:
                self.error(e.span, "'it' is only defined inside a per-element argument, e.g. argmin(reds, dist(it.pos, target))", "name-defined")
                return T.ERROR
            return self.it_stack[-1]
        if e.id in self.scope:
            t, how = self.scope[e.id]
            if self.in_draw and e.id == "self" and e is not getattr(self, "field_obj", None):
                self.error(e.span, "a draw is fixed at spawn and cannot read 'self' as a whole, which changes during the episode", "draw-scope",
                           "a draw may read self's spawn-time fields, e.g. self.spawn_pos")
                return T.ERROR
            if self.in_draw and how in (_BIND_OBS, _BIND_LET) and e.id not in ("self", "target"):
                self.error(e.span, f"a draw is fixed at spawn and cannot read '{e.id}', which changes during the episode", "draw-scope",
                           "a draw may read params, earlier draws, constants and self's spawn-time fields")
                return T.ERROR
            return t
        if e.id in OPS:
            self.error(e.span, f"'{e.id}' is a builtin function; call it as {e.id}(...)", "name-defined")
            return T.ERROR
        other_kind = "attacker" if self.kind == "heuristic" else "heuristic"
        if e.id in OBSERVATIONS[other_kind]:
            article = {"heuristic": "a heuristic", "attacker": "an attacker"}
            self.error(e.span, f"'{e.id}' is not visible in {article[self.kind]} (only in {article[other_kind]})", "name-defined")
            return T.ERROR
        candidates = list(self.scope) + (["it"] if self.it_stack else [])
        suggestion = did_you_mean(e.id, candidates)
        notes = (f"did you mean '{suggestion}'?",) if suggestion else ()
        self.error(e.span, f"name '{e.id}' is not defined", "name-defined", *notes)
        return T.ERROR

    def field(self, e: A.Field) -> T:
        self.field_obj = e.obj  # `self.FIELD` in a draw: the field is checked below
        t = self.expr(e.obj)
        if t == T.ERROR:
            return T.ERROR
        fields = fields_of(t)
        if fields is None:
            hint = ()
            if t == T.SET:
                hint = ("a set has no fields; reduce it first, e.g. nearest(reds, self.pos).pos or mean(reds, it.pos)",)
            self.error(e.name_span, f"{t} has no field '{e.name}'", "field", *hint)
            return T.ERROR
        if e.name not in fields:
            suggestion = did_you_mean(e.name, fields)
            notes = [f"did you mean '{suggestion}'?"] if suggestion else []
            if t == T.AGENT and e.name in fields_of(T.SELF):
                notes.append(f"'{e.name}' is a field of self only")
            notes.append(f"fields of {t}: {', '.join(fields)}")
            self.error(e.name_span, f"{t} has no field '{e.name}'", "field", *notes)
            return T.ERROR
        if self.in_draw and isinstance(e.obj, A.Name) and e.obj.id == "self" and e.name not in SPAWN_FIELDS:
            self.error(e.span, f"a draw is fixed at spawn and cannot read self.{e.name}, which changes during the episode", "draw-scope")
            return T.ERROR
        return fields[e.name][0]

    def call(self, e: A.Call) -> T:
        op = OPS.get(e.func)
        if op is None:
            self.unknown_call += 1
            for a in e.args:
                self.expr(a)
            self.unknown_call -= 1
            if e.func in self.scope:
                self.error(e.func_span, f"'{e.func}' is a value, not a function", "call")
                return T.ERROR
            suggestion = did_you_mean(e.func, OPS)
            notes = [f"did you mean '{suggestion}'?"] if suggestion else []
            notes.append("see `hdslc builtins` for the list of builtins")
            self.error(e.func_span, f"unknown builtin '{e.func}'", "unknown-builtin", *notes)
            return T.ERROR
        if op.random:
            if self.it_stack:
                self.error(e.span, f"{op.name}() cannot be used inside a per-element argument", "random-scope")
            self.site += 1
            self.cp.sites[id(e)] = self.site
        arity = {len(s.args) for s in op.sigs}
        if len(e.args) not in arity:
            want = " or ".join(str(n) for n in sorted(arity))
            self.error(e.span, f"{op.name}() takes {want} argument{'s' * (max(arity) != 1)}, got {len(e.args)}", "call",
                       f"signature: {op.signature_text()}")
            for a in e.args:
                self.expr(a)
            return T.ERROR
        return self.resolve(op, e)

    def resolve(self, op: Op, e: A.Call) -> T:
        sigs = [s for s in op.sigs if len(s.args) == len(e.args)]
        # Per-element args need `it` bound to the set's element: type them in that scope.
        each_positions = {i for s in sigs for i, a in enumerate(s.args) if isinstance(a, Each)}
        arg_types: list[T] = []
        for i, a in enumerate(e.args):
            if i in each_positions:
                if arg_types and arg_types[0] not in (T.SET, T.ERROR):
                    self.error(e.args[0].span, f"argument 'set' of {op.name}() must be agent set, got {arg_types[0]}", "arg-type",
                               f"signature: {op.signature_text()}")
                    return T.ERROR
                if len(self.it_stack) >= MAX_EACH_DEPTH:  # each level is a nested function in the generated code
                    self.error(a.span, f"per-element arguments nested too deeply (more than {MAX_EACH_DEPTH} levels)", "too-deep")
                    return T.ERROR
                self.it_stack.append(T.AGENT)
                arg_types.append(self.expr(a))
                self.it_stack.pop()
            else:
                arg_types.append(self.expr(a))
        if T.ERROR in arg_types:
            results = {s.result for s in sigs}
            return results.pop() if len(results) == 1 else T.ERROR
        for exact in (True, False):
            for s in sigs:
                if all(self._arg_ok(t, want, exact) for t, want in zip(arg_types, s.args)):
                    self.cp.sigs[id(e)] = s
                    return s.result
        # no signature fits: name the first bad argument against the first signature
        s = sigs[0]
        for i, (t, want) in enumerate(zip(arg_types, s.args)):
            if not self._arg_ok(t, want, False):
                name = op.arg_names[i] if i < len(op.arg_names) else f"#{i + 1}"
                wants = " or ".join(sorted({str(x.args[i].of if isinstance(x.args[i], Each) else x.args[i]) for x in sigs}))
                hint = []
                if t == T.SET and wants in ("agent", "vec2"):
                    hint.append("pick one member first, e.g. nearest(reds, self.pos)")
                if wants == "agent set" and t in (T.AGENT, T.SELF):
                    hint.append("a single agent is not a set")
                self.error(e.args[i].span, f"argument '{name}' of {op.name}() must be {wants}, got {t}", "arg-type",
                           *hint, f"signature: {op.signature_text()}")
                break
        return T.ERROR

    @staticmethod
    def _arg_ok(t: T, want, exact: bool) -> bool:
        w = want.of if isinstance(want, Each) else want
        if exact:
            return t == w or (t == T.SELF and w == T.AGENT)
        return assignable(t, w)


def check(module: A.Module) -> tuple[CheckedModule, list[Diagnostic]]:
    """Resolve names and check types of every program in a module."""
    from hdsl.dsl.parser import deep_recursion

    checker = _Checker(module.path)
    out = []
    seen: dict[str, A.Program] = {}
    with deep_recursion():
        for prog in module.programs:
            if prog.name in seen:
                checker.error(prog.name_span, f"program '{prog.name}' is defined twice in this file (first at line {seen[prog.name].span.line})", "redefinition")
            seen.setdefault(prog.name, prog)
            out.append(checker.program(prog))
    diags = sorted(checker.diags, key=lambda d: (d.span.line, d.span.col))
    return CheckedModule(module, tuple(out)), diags


def check_source(text: str, path: str = "<string>") -> tuple[CheckedModule | None, list[Diagnostic]]:
    """Parse and check source text in one call (``dsl.frontend.check_text``)."""
    from hdsl.dsl.frontend import check_text

    return check_text(text, path)
