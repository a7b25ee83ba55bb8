"""The extra heuristics of examples/heuristics/ (a folder for `hdslc run --heuristics`):
each file checks, is canonically formatted and documents its parameters; the folder
holds at least 24 heuristics, none named like a shipped one, no two the same
program under different names, and with the shipped library they compile into
one table whose actions are finite."""

from __future__ import annotations

import re
from pathlib import Path

import jax
import numpy as np
import pytest

from hdsl.compiler.certify import example_view
from hdsl.compiler.table import build_table
from hdsl.dsl.ast import Param
from hdsl.dsl.formatter import format_module
from hdsl.dsl.frontend import check_paths, check_text
from hdsl.dsl.parser import parse
from hdsl.heuristics import PAPER_ORDER, library_paths
from hdsl.llm.ingest import canonical_key, policy_diagnostics

FOLDER = Path(__file__).resolve().parents[2] / "examples" / "heuristics"
FILES = sorted(FOLDER.glob("*.hdsl"))
IDS = [f.stem for f in FILES]


def _program(path: Path):
    checked, diags = check_text(path.read_text(encoding="utf-8"), str(path))
    assert not diags, "\n".join(map(str, diags))
    (cp,) = checked.programs
    return cp


def test_the_folder_holds_at_least_24_heuristics():
    assert len(FILES) >= 24
    assert not list(FOLDER.rglob("*/*.hdsl")), "one flat folder: `--heuristics` reads subfolders too"


@pytest.mark.parametrize("path", FILES, ids=IDS)
def test_each_file_checks_and_holds_one_heuristic_named_after_it(path):
    cp = _program(path)
    assert cp.program.kind == "heuristic"
    assert cp.name == path.stem
    assert not policy_diagnostics(cp.program, str(path)), "a name `hdslc llm ingest` would refuse"


@pytest.mark.parametrize("path", FILES, ids=IDS)
def test_each_file_is_canonically_formatted(path):
    text = path.read_text(encoding="utf-8")
    module, diags = parse(text, str(path))
    assert not diags
    assert format_module(module) == text, f"run `hdslc fmt --write {path.relative_to(FOLDER.parents[1])}`"


@pytest.mark.parametrize("path", FILES, ids=IDS)
def test_each_file_opens_with_a_comment_naming_every_param(path):
    lines = path.read_text(encoding="utf-8").splitlines()
    head = []
    for line in lines:
        if not line.startswith("#"):
            break
        head.append(line)
    assert len(head) >= 2, "a comment saying what it does"
    cp = _program(path)
    params = [d.name for d in cp.program.decls if isinstance(d, Param)]
    assert params, "a heuristic the GA can tune"
    for name in params:
        assert any(re.match(rf"#\s+{name}\s", line) for line in head), f"param {name!r} is not described"


def test_no_name_clashes_with_the_shipped_library():
    assert not {f.stem for f in FILES} & set(PAPER_ORDER)


def test_no_two_heuristics_are_the_same_program():
    front = check_paths([*library_paths(), *FILES])
    assert front.ok, front.diagnostics
    seen: dict[str, str] = {}
    for cp in front.programs:
        key = canonical_key(cp.program)
        assert key not in seen, f"{cp.name} is {seen.get(key)} under another name"
        seen[key] = cp.name
    assert len(seen) == len(PAPER_ORDER) + len(FILES)


def test_the_readme_lists_every_heuristic():
    readme = (FOLDER / "README.md").read_text(encoding="utf-8")
    assert "--heuristics examples/heuristics" in readme
    for f in FILES:
        assert f"`{f.stem}`" in readme, f.stem


@pytest.fixture(scope="module")
def table():
    return build_table(paths=[*library_paths(), *FILES])


def test_shipped_and_extras_compile_into_one_table(table):
    assert table.names == (*PAPER_ORDER, *IDS)


@pytest.mark.parametrize("seed", [0, 1])
def test_every_extra_acts_finitely_on_a_random_observation(table, seed):
    n, m = len(IDS), 5
    view = example_view(n, m, seed)
    hid = np.arange(len(PAPER_ORDER), len(table.names), dtype=np.int32)
    rng = np.random.default_rng(seed)
    ig = rng.integers(0, 50, (n, table.n_int)).astype(np.int32)
    fg = rng.uniform(0, 1, (n, table.n_float)).astype(np.float32)
    out = jax.jit(table.act)(jax.random.key(seed), jax.random.key(seed + 7), view, hid, ig, fg)
    assert np.all(np.isfinite(np.asarray(out.vec)))
    assert set(np.asarray(out.kind).tolist()) <= {0, 1, 2}
