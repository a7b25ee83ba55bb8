"""The one AST traversal (dsl/ast.py: Visitor, walk) that the passes share."""

from __future__ import annotations

import pytest

from hdsl.dsl import ast as A
from hdsl.dsl.parser import parse


def _expr(text: str):
    module, diags = parse(f"heuristic h {{\n    seek {text}\n}}\n", "v.hdsl")
    assert not diags
    return module.programs[0].output.point


def test_walk_visits_parents_before_children_in_source_order():
    e = _expr("if a > 1.0 then f(b, -c) else d.pos")
    names = [n.id if isinstance(n, A.Name) else type(n).__name__ for n in A.walk(e)]
    assert names == ["If", "Binary", "a", "Num", "Call", "b", "Unary", "c", "Field", "d"]


def test_visitor_dispatches_on_the_node_class_and_refuses_what_it_does_not_know():
    class Count(A.Visitor):
        def visit_Name(self, e):
            return 1

        def visit_Binary(self, e):
            return self.visit(e.left) + self.visit(e.right)

    assert Count().visit(_expr("a + b")) == 2
    with pytest.raises(TypeError, match="cannot visit Num"):
        Count().visit(_expr("a + 1.0"))
