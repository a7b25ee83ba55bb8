"""hdslc compile: .hdsl files → a standalone jax.numpy module, optionally certified branch-free."""

from __future__ import annotations

import argparse

from hdsl.cli._common import EXIT_DIAGNOSTICS, EXIT_OK, UsageError, add_output_flags
from hdsl.cli._files import collect, write_atomic

EXAMPLES = """\
examples:
  hdslc compile --builtin -o table.py        the shipped library as one module
  hdslc compile chase.hdsl circle.hdsl -o t.py
  hdslc compile --builtin --certify          prove every program and the dispatch branch-free
  hdslc compile --attackers -o reds.py       the shipped attacker programs
  python -c "import table; print(table.NAMES)"   the output needs only jax
"""


def add_parser(sub) -> None:
    p = sub.add_parser("compile", help="compile .hdsl files to a JAX module", description=(
        "Compile .hdsl files into one standalone Python module of jax.numpy code: one function per "
        "program, their parameter specs, and the table's act() dispatch. With no -o, the module is printed."),
        epilog=EXAMPLES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="*", metavar="FILE")
    p.add_argument("-o", "--output", metavar="OUT.py", help="write the module here (atomically)")
    p.add_argument("--builtin", action="store_true", help="include the shipped defender heuristics")
    p.add_argument("--attackers", action="store_true", help="include the shipped attacker programs")
    p.add_argument("--certify", action="store_true", help="check every jaxpr for cond/while/switch/callbacks and print primitive counts")
    add_output_flags(p)
    p.set_defaults(func=run)


def run(args, ui) -> int:
    from hdsl.cli.check_cmd import check_files
    from hdsl.dsl.diagnostics import render, summary

    files = collect(args.files, builtin=args.builtin, attackers=args.attackers)
    programs, diags, sources, _warnings = check_files(files)  # warnings: hdslc check shows them
    if diags:
        for d in diags:
            ui.error(render(d, sources.get(d.path)))
        ui.error(summary(diags, len(files)))
        return EXIT_DIAGNOSTICS
    kinds = {cp.kind for cp in programs}
    if len(kinds) > 1:
        raise UsageError("these files mix heuristic and attacker programs; compile each kind into its own table")
    from hdsl.compiler.table import HeuristicTable

    table = HeuristicTable(programs)
    result = {
        "hash": table.hash, "kind": table.kind, "n_int": table.n_int, "n_float": table.n_float,
        "programs": [{"name": n, "path": p, "params": [s.__dict__ for s in specs]} for n, p, specs in zip(table.names, table.paths, table.params)],
    }
    if args.output:
        write_atomic(args.output, table.source)
        result["output"] = args.output
    status = EXIT_OK
    if args.certify:
        from hdsl.compiler.certify import certify

        certs = certify(table)
        result["certificates"] = [{"name": c.name, "ok": c.ok, "total": c.total, "forbidden": c.forbidden, "counts": dict(c.counts)} for c in certs]
        if not all(c.ok for c in certs):
            status = EXIT_DIAGNOSTICS
            for c in certs:
                if not c.ok:
                    ui.error(f"{c.name}: not branch-free: {c.forbidden}")
    if ui.json:
        ui.emit_json(result)
        return status
    if not args.output and not args.certify:
        ui.out(table.source)
        return status
    from rich.table import Table

    t = Table(title=f"{len(table)} {table.kind} program(s), table hash {table.hash[:16]}", title_justify="left")
    t.add_column("id", justify="right")
    t.add_column("program", style="bold")
    t.add_column("params")
    t.add_column("source", style="dim")
    for i, (name, path, specs) in enumerate(zip(table.names, table.paths, table.params)):
        t.add_row(str(i), name, ", ".join(f"{s.name}: {s.type} {s.lo}..{s.hi}" for s in specs) or "-", path)
    ui.table(t)
    if args.certify:
        c = Table(title="branch-free certificate (jaxpr primitive counts)", title_justify="left")
        c.add_column("program", style="bold")
        c.add_column("ok")
        c.add_column("primitives", justify="right")
        c.add_column("most used")
        c.add_column("forbidden")
        for cert in certs:
            top = ", ".join(f"{k} {v}" for k, v in cert.counts.most_common(5))
            c.add_row(cert.name, "yes" if cert.ok else "NO", str(cert.total), top, ", ".join(f"{k} {v}" for k, v in cert.forbidden.items()) or "none")
        ui.table(c)
    if args.output:
        ui.info(f"wrote {args.output}")
    return status
