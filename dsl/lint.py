"""Warnings about programs that check clean: declarations that change nothing.

``lint(program, path)`` returns ``warning`` diagnostics; it never makes a file
fail. A binding is *live* when the output reads it, or a live binding does.
Everything else is dead weight, and for a param it is worse than that: the GA
mutates every param, so an unused one is a gene it searches for nothing.

    param 'spread' is never used: the GA searches it, but it changes nothing  [unused]
    let 'far' is used only by 'gap', which is unused  [unused]

A draw or let whose name starts with ``_`` is exempt (the usual mark of "unused
on purpose"); a param is not, since the GA would still search it.
``hdslc check`` prints these (``--strict`` makes them fail); the language server
shows them as warnings. The table builder, ``hdslc compile`` and the LLM ingest
never see them.
"""

from __future__ import annotations

from hdsl.dsl import ast as A
from hdsl.dsl.diagnostics import Diagnostic

_KIND = {A.Param: "param", A.Draw: "draw", A.Let: "let"}


def _reads(expr) -> set[str]:
    return {n.id for n in A.walk(expr) if isinstance(n, A.Name)}


def _output_exprs(out) -> tuple:
    if isinstance(out, A.Seek):
        return (out.point,)
    if isinstance(out, A.Move):
        return (out.velocity,)
    return (out.turn, out.accel)


def lint(prog: A.Program, path: str) -> list[Diagnostic]:
    """The ``unused`` warnings of one program that checked clean, in declaration order."""
    declared = {d.name for d in prog.decls}
    readers: dict[str, list[str]] = {}  # name -> the bindings that read it
    for d in prog.decls:
        if not isinstance(d, A.Param):
            for name in _reads(d.expr) & declared:
                readers.setdefault(name, []).append(d.name)
    live: set[str] = set()
    for e in _output_exprs(prog.output):
        live |= _reads(e) & declared
    for d in reversed(prog.decls):  # a binding reads only earlier ones, so one backward pass settles it
        if d.name in live and not isinstance(d, A.Param):
            live |= _reads(d.expr) & declared
    out = []
    for d in prog.decls:
        if d.name in live or (d.name.startswith("_") and not isinstance(d, A.Param)):
            continue
        kind = _KIND[type(d)]
        users = readers.get(d.name, [])
        if users:
            names = ", ".join(f"'{u}'" for u in users)
            message = f"{kind} '{d.name}' is used only by {names}, which {'is' if len(users) == 1 else 'are'} unused"
        elif isinstance(d, A.Param):
            message = f"param '{d.name}' is never used: the GA searches it, but it changes nothing"
        else:
            message = f"{kind} '{d.name}' is never used"
        note = ("remove it: the GA mutates every param, whatever its name" if isinstance(d, A.Param)
                else f"remove it, or name it '_{d.name}' if it is unused on purpose")
        out.append(Diagnostic(path, d.name_span, message, "unused", severity="warning", notes=(note,)))
    return out


__all__ = ["lint"]
