"""01 — Write a heuristic, check it, read the diagnostics, compile it.

Shows the front end through the public API: ``hdsl.check`` on text with a
mistake (diagnostics are values, located, with a suggestion), the fixed text
through ``hdsl.load`` next to the shipped library (names must be unique), and
``hdsl.compile`` to a ``HeuristicTable`` whose generated Python is printed.

    python examples/01_write_and_check.py [OUT_DIR]
"""

from __future__ import annotations

import hdsl
from _common import out_dir

DRAFT = """\
# Fly at the nearest allocated attacker's predicted position.
heuristic lead_pursuit {
    param lead: float in 0.0..2.0 = 1.0

    let quarry = nearst(allocated, self.pos)
    let eta = dist(self.pos, quarry.pos) / max(self.max_speed, 1e-6)

    seek quarry.pos + quarry.vel * eta * lead
}
"""


def main() -> None:
    out = out_dir("01")
    # 1. A draft with a typo: the diagnostics say where, and what was meant.
    for d in hdsl.check(DRAFT, "lead.hdsl"):
        print(d.header())
        for note in d.notes:
            print(f"    note: {note}")
    # 2. Fixed, written to a file, loaded with the shipped library.
    path = out / "lead.hdsl"
    path.write_text(DRAFT.replace("nearst", "nearest"), encoding="utf-8")
    lib = hdsl.load([path], builtin=True)
    print(lib.report())
    assert lib.ok, lib.report()
    # 3. Compiled: the table the simulator runs, and its generated code.
    table = lib.compile()
    print(table, f"int genes: {table.n_int}, float genes: {table.n_float}")
    src = hdsl.source(table)
    start = src.index("def h_lead_pursuit")
    print(src[start: src.index("return", start)].rstrip() + "\n    return ...")
    (out / "table.py").write_text(src, encoding="utf-8")
    print(f"standalone module (needs only jax): {out / 'table.py'}")


if __name__ == "__main__":
    main()
