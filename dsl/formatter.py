"""The canonical formatter: ``format_module(m)`` prints source that parses back
to an equal tree (``parse(format_module(m)) == m``), comments included."""

from __future__ import annotations

from hdsl.dsl import ast as A

INDENT = "    "

# Binding strength of each node kind (higher binds tighter), as in grammar.lark.
_IF, _OR, _AND, _NOT, _CMP, _SUM, _TERM, _UNARY, _POSTFIX = range(1, 10)
_BIN_LEVEL = {
    A.BinOp.OR: _OR, A.BinOp.AND: _AND,
    A.BinOp.LT: _CMP, A.BinOp.LE: _CMP, A.BinOp.GT: _CMP, A.BinOp.GE: _CMP, A.BinOp.EQ: _CMP, A.BinOp.NE: _CMP,
    A.BinOp.ADD: _SUM, A.BinOp.SUB: _SUM, A.BinOp.MUL: _TERM, A.BinOp.DIV: _TERM, A.BinOp.MOD: _TERM,
}


def _level(e) -> int:
    if isinstance(e, A.If):
        return _IF
    if isinstance(e, A.Binary):
        return _BIN_LEVEL[e.op]
    if isinstance(e, A.Unary):
        return _NOT if e.op is A.UnOp.NOT else _UNARY
    if isinstance(e, A.Num) and e.value < 0:
        return _UNARY
    return _POSTFIX + 1


def number(n: A.Num) -> str:
    if n.is_int:
        return str(int(n.value))
    text = repr(float(n.value))
    if "e" in text:  # 1e-06 -> 1e-6, 1e+20 -> 1e20
        mantissa, exponent = text.split("e")
        text = f"{mantissa}e{int(exponent)}"
    return text


def expr(e, min_level: int = 0) -> str:
    text = _expr(e)
    if _level(e) < min_level:
        return f"({text})"
    return text


class _Printer(A.Visitor):
    """Canonical text of expressions and statements, one method per node class."""

    def visit_Num(self, e: A.Num) -> str:
        return number(e)

    def visit_Bool(self, e: A.Bool) -> str:
        return "true" if e.value else "false"

    def visit_Name(self, e: A.Name) -> str:
        return e.id

    def visit_Field(self, e: A.Field) -> str:
        return f"{expr(e.obj, _POSTFIX)}.{e.name}"

    def visit_Call(self, e: A.Call) -> str:
        return f"{e.func}({', '.join(expr(a) for a in e.args)})"

    def visit_Unary(self, e: A.Unary) -> str:
        if e.op is A.UnOp.NOT:
            return f"not {expr(e.operand, _NOT)}"
        return f"-{expr(e.operand, _UNARY)}"

    def visit_Binary(self, e: A.Binary) -> str:
        lvl = _BIN_LEVEL[e.op]
        if lvl == _CMP:  # non-associative: both sides one level tighter
            return f"{expr(e.left, _SUM)} {e.op.value} {expr(e.right, _SUM)}"
        return f"{expr(e.left, lvl)} {e.op.value} {expr(e.right, lvl + 1)}"

    def visit_If(self, e: A.If) -> str:
        return f"if {expr(e.cond)} then {expr(e.then)} else {expr(e.else_)}"

    def visit_Param(self, s: A.Param) -> str:
        return f"param {s.name}: {s.type} in {number(s.lo)}..{number(s.hi)} = {number(s.default)}"

    def visit_Draw(self, s: A.Draw) -> str:
        return f"draw {s.name} = {expr(s.expr)}"

    def visit_Let(self, s: A.Let) -> str:
        return f"let {s.name} = {expr(s.expr)}"

    def visit_Seek(self, s: A.Seek) -> str:
        return f"seek {expr(s.point)}"

    def visit_Move(self, s: A.Move) -> str:
        return f"move {expr(s.velocity)}"

    def visit_Steer(self, s: A.Steer) -> str:
        return f"steer {expr(s.turn)}, {expr(s.accel)}"


_PRINTER = _Printer()
_expr = _stmt = _PRINTER.visit


def _comment(text: str) -> str:
    """Comments keep their text exactly (what follows '#', trailing blanks dropped)."""
    return "#" + text


def _with_comments(lines: list[str], node, text: str, indent: str) -> None:
    for c in node.comments:
        lines.append(indent + _comment(c))
    line = indent + text
    if node.trailing is not None:
        line += "  " + _comment(node.trailing)
    lines.append(line)


def format_program(p: A.Program) -> str:
    lines: list[str] = []
    _with_comments(lines, p, f"{p.kind} {p.name} {{", "")
    prev = None
    for d in p.decls:  # a blank line wherever the kind of declaration changes
        if prev is not None and type(prev) is not type(d):
            lines.append("")
        _with_comments(lines, d, _stmt(d), INDENT)
        prev = d
    if p.decls:
        lines.append("")
    _with_comments(lines, p.output, _stmt(p.output), INDENT)
    for c in p.closing_comments:
        lines.append(INDENT + _comment(c))
    lines.append("}")
    return "\n".join(lines)


def format_module(m: A.Module) -> str:
    parts = [format_program(p) for p in m.programs]
    text = "\n\n".join(parts)
    if m.end_comments:
        text += "\n\n" + "\n".join(_comment(c) for c in m.end_comments)
    return text + "\n"
