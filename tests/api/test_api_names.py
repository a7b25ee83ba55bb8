"""In a notebook: every name the reference and the examples use resolves on ``hdsl``,
the API's objects have short reprs, outcomes name their causes, and a file named
twice is loaded once."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

import hdsl

ROOT = Path(__file__).resolve().parents[2]
SUBPACKAGES = {"api", "cli", "compiler", "dsl", "runtime", "heuristics", "lsp", "llm", "docs_api"}


def _mentioned() -> set[str]:
    texts = [(ROOT / "docs" / "api.md").read_text(encoding="utf-8")]
    texts += [p.read_text(encoding="utf-8") for p in sorted((ROOT / "examples").glob("*.py"))]
    names = {m for t in texts for m in re.findall(r"\bhdsl\.([A-Za-z_]\w*)", t)} - SUBPACKAGES
    # the classes and exceptions the reference names in ``code``: hdsl.TeamError, hdsl.SimConfig, ...
    api = texts[0]
    names |= {m for m in re.findall(r"``([A-Z][a-z][A-Za-z]*)``", api) if m not in {"IntEnum", "ValueError"}}
    return names


def test_every_name_in_the_reference_and_the_examples_resolves():
    names = _mentioned()
    assert {"DiagnosticError", "TeamError", "ConfigError", "TableError", "SimConfig", "HeuristicTable", "Chromosome",
            "Cause", "simulate"} <= names
    missing = sorted(n for n in names if not hasattr(hdsl, n))
    assert not missing, f"named in docs/api.md or examples/ but not on hdsl: {missing}"
    from hdsl.dsl.diagnostics import DiagnosticError
    from hdsl.runtime.teams import TeamError

    assert hdsl.DiagnosticError is DiagnosticError and hdsl.TeamError is TeamError
    assert issubclass(hdsl.TeamError, hdsl.UserError) and "TeamError" in dir(hdsl)


def test_the_lazy_names_keep_import_hdsl_cheap():
    code = ("import sys, hdsl; assert 'TeamError' in hdsl.__all__; "
            "print(sorted(m for m in ('jax', 'lark', 'numpy', 'pydantic') if m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "[]"


def test_short_reprs():
    lib = hdsl.load(builtin=True)
    assert len(repr(lib)) < 300 and repr(lib).startswith("Library(11 files, programs [straight, chase")
    from hdsl.runtime.sim import Outcome

    n = 1000
    causes = np.array([1] * 600 + [2] * 300 + [4] * 100, np.int32)
    out = Outcome(win=causes == 1, steps=np.full(n, 50, np.int32), cause=causes, reds_destroyed=np.ones(n, np.int32),
                  blues_lost=np.zeros(n, np.int32))
    sim = hdsl.Simulation(0.6, 600, n, out)
    assert sim.causes == {"REDS_DESTROYED": 600, "TARGET_HIT": 300, "TIMEOUT": 100}
    assert repr(sim) == ("Simulation(win_rate=0.600, wins=600, episodes=1000, "
                         "causes={'REDS_DESTROYED': 600, 'TARGET_HIT': 300, 'TIMEOUT': 100})")
    from hdsl.runtime.render import Trace

    T, N, R = 400, 5, 7
    tr = Trace(np.zeros((T, N, 2)), np.ones((T, N), bool), np.zeros((T, R, 2)), np.ones((T, R), bool), np.ones(T, bool),
               120, hdsl.Cause.TARGET_HIT, 3, 1, False, 0.05, np.zeros(N), np.zeros(R), (0.0, 0.0), 0.05, np.zeros((3, 2)))
    r = repr(hdsl.Rendering(tr, (Path("out/episode_launch.png"),)))
    assert len(r) < 300 and "5 blues vs 7 reds, loss: TARGET_HIT at step 120 (6.0 s)" in r


def test_cause_is_an_int_enum():
    assert hdsl.Cause(2) is hdsl.Cause.TARGET_HIT and hdsl.Cause.TARGET_HIT == 2 and hdsl.Cause.TIMEOUT.name == "TIMEOUT"
    assert [c.name for c in hdsl.Cause] == ["RUNNING", "REDS_DESTROYED", "TARGET_HIT", "BLUES_DESTROYED", "TIMEOUT"]


def test_a_file_named_twice_is_loaded_once(tmp_path, capsys):
    lib = hdsl.load(ROOT / "heuristics", builtin=True)  # the library, by builtin=True and by its folder
    assert lib.ok, lib.report()
    assert lib.names.count("chase") == 1 and "sinusoid" in lib.names
    f = tmp_path / "a.hdsl"
    f.write_text("heuristic towards_target {\n    seek target\n}\n")
    (tmp_path / "link.hdsl").symlink_to(f)
    assert hdsl.load([f, str(f), tmp_path / "." / "a.hdsl", tmp_path / "link.hdsl"]).names == ("towards_target",)
    from hdsl.cli import main

    assert main(["check", "--builtin", str(ROOT / "heuristics")]) == 0
    assert "no issues found in 12 files" in capsys.readouterr().out
