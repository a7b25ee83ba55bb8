"""Language-server latency, printed as JSON.

Starts `hdslc lsp` as a subprocess, opens the largest shipped heuristic and
makes N single-character edits (typing a character into a name, then deleting
it: the file alternates between an error and clean), each an incremental
textDocument/didChange. For each, the time from sending the change to
receiving the textDocument/publishDiagnostics for that document version, as
the test client sees it. The server waits DEBOUNCE_S after the last change
before it checks (so that a burst of keystrokes is checked once); that wait is
part of the latency and is reported alongside.

    python bench/lsp.py [--edits 100] [--file PATH]

Wrap it in `flock /tmp/hdsl-cpu.lock` on a shared machine.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--edits", type=int, default=100)
    ap.add_argument("--file", type=Path, default=None, help="default: the largest shipped heuristic")
    args = ap.parse_args()

    from hdsl.heuristics import attacker_paths, library_paths
    from hdsl.lsp import analysis
    from hdsl.lsp.client import LspClient
    from hdsl.lsp.server import DEBOUNCE_S

    path = args.file or max([*library_paths(), *attacker_paths()], key=lambda p: p.stat().st_size)
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")
    # the edit point: the end of the name after the last `let`
    line = max(i for i, l in enumerate(lines) if l.lstrip().startswith("let "))
    col = lines[line].index("=") - 1
    uri = path.resolve().as_uri()

    latencies = []
    codes = []
    with LspClient([sys.executable, "-m", "hdsl", "lsp"]) as c:
        t0 = time.perf_counter()
        c.initialize(path.parent)
        c.open(uri, text)
        first = c.diagnostics(uri, version=1)
        startup = time.perf_counter() - t0
        assert first == [], first
        for k in range(args.edits):
            version = k + 2
            if k % 2 == 0:  # type a character
                change = {"range": {"start": {"line": line, "character": col}, "end": {"line": line, "character": col}}, "text": "x"}
            else:  # and delete it
                change = {"range": {"start": {"line": line, "character": col}, "end": {"line": line, "character": col + 1}}, "text": ""}
            t = time.perf_counter()
            c.change(uri, version, edits=[change])
            diags = c.diagnostics(uri, version=version, timeout=60)
            latencies.append(time.perf_counter() - t)
            codes.append(len(diags))

    # what the check itself costs, in-process, on the same text
    check = []
    for _ in range(50):
        t = time.perf_counter()
        analysis.check_text(text, str(path))
        check.append(time.perf_counter() - t)

    ms = sorted(x * 1000 for x in latencies)
    print(json.dumps({
        "benchmark": "lsp diagnostics latency after a keystroke",
        "file": path.name,
        "file_bytes": len(text.encode("utf-8")),
        "edits": len(ms),
        "edits_with_diagnostics": sum(1 for n in codes if n),
        "debounce_ms": DEBOUNCE_S * 1000,
        "latency_ms": {
            "median": round(statistics.median(ms), 1),
            "p90": round(ms[int(0.9 * (len(ms) - 1))], 1),
            "worst": round(ms[-1], 1),
            "best": round(ms[0], 1),
        },
        "latency_minus_debounce_ms": {
            "median": round(statistics.median(ms) - DEBOUNCE_S * 1000, 1),
            "worst": round(ms[-1] - DEBOUNCE_S * 1000, 1),
        },
        "check_in_process_ms_median": round(statistics.median(check) * 1000, 2),
        "server_start_to_first_diagnostics_s": round(startup, 2),
        "python": platform.python_version(),
        "machine": platform.machine(),
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
