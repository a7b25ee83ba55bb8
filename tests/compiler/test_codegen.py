"""The generated module: standalone (imports with jax alone), the same code the
table runs in-process, content-hashed, and safe whatever names a user picks."""

from __future__ import annotations

import ast as pyast
import keyword
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hdsl.compiler import codegen
from hdsl.compiler.certify import example_view
from hdsl.compiler.table import build_table
from hdsl.dsl.diagnostics import DiagnosticError
from hdsl.heuristics import attacker_path, library_paths


@pytest.fixture(scope="module")
def table():
    return build_table(paths=library_paths())


def _inputs(table, n=6, m=5, seed=3):
    rng = np.random.default_rng(seed)
    view = example_view(n, m, seed)
    hid = np.arange(n, dtype=np.int32) % len(table)
    ig = rng.integers(0, 9, (n, table.n_int)).astype(np.int32)
    fg = rng.uniform(0, 1, (n, table.n_float)).astype(np.float32)
    return view, hid, ig, fg


_RUNNER = textwrap.dedent("""
    import importlib.util, sys
    sys.modules["hdsl"] = None  # the generated module must not need hdsl (importing it now fails)
    import numpy as np
    import jax
    spec = importlib.util.spec_from_file_location("compiled_table", sys.argv[1])
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    data = np.load(sys.argv[2])
    fields = mod.TeamView._fields
    view = mod.TeamView(*[jax.numpy.asarray(data["view_" + f]) for f in fields])
    out = jax.jit(mod.act)(jax.random.key(int(data["key"])), jax.random.key(int(data["ekey"])), view,
                  data["hid"], data["ig"], data["fg"])
    np.savez(sys.argv[3], kind=np.asarray(out.kind), vec=np.asarray(out.vec))
    print(mod.TABLE_HASH, list(mod.NAMES), mod.N_INT, mod.N_FLOAT)
    print(sorted(m for m in sys.modules if m.split(".")[0] == "hdsl" and sys.modules[m] is not None))
""")


def _run_standalone(source: str, tmp_path: Path, view, hid, ig, fg, key=5, ekey=6):
    mod_path = tmp_path / "compiled_table.py"
    mod_path.write_text(source, encoding="utf-8")
    np.savez(tmp_path / "inputs.npz", key=key, ekey=ekey, hid=hid, ig=ig, fg=fg,
             **{"view_" + k: np.asarray(v) for k, v in view._asdict().items()})
    proc = subprocess.run([sys.executable, "-c", _RUNNER, str(mod_path), str(tmp_path / "inputs.npz"), str(tmp_path / "out.npz")],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path,
                          env={"PATH": "/usr/bin:/bin", "JAX_PLATFORMS": "cpu", "HOME": str(tmp_path)})
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = np.load(tmp_path / "out.npz")
    return out["kind"], out["vec"], proc.stdout.splitlines()


def test_generated_module_runs_standalone_and_matches(table, tmp_path):
    view, hid, ig, fg = _inputs(table)
    kind, vec, stdout = _run_standalone(table.source, tmp_path, view, hid, ig, fg)
    here = jax.jit(table.act)(jax.random.key(5), jax.random.key(6), view, jnp.asarray(hid), jnp.asarray(ig), jnp.asarray(fg))
    np.testing.assert_array_equal(kind, np.asarray(here.kind))
    np.testing.assert_allclose(vec, np.asarray(here.vec), rtol=1e-6, atol=1e-7)
    assert stdout[0] == f"{table.hash} {list(table.names)} {table.n_int} {table.n_float}"
    assert stdout[1] == "[]"  # nothing of hdsl was imported


def test_generated_attacker_module_runs_standalone(tmp_path):
    table = build_table(paths=[attacker_path()], kind="attacker")
    view, hid, ig, fg = _inputs(table, n=3, m=2)
    kind, vec, _ = _run_standalone(table.source, tmp_path, view, hid, ig, fg)
    here = jax.jit(table.act)(jax.random.key(5), jax.random.key(6), view, jnp.asarray(hid), jnp.asarray(ig), jnp.asarray(fg))
    np.testing.assert_allclose(vec, np.asarray(here.vec), rtol=1e-6, atol=1e-7)


def test_generated_module_imports_only_jax_and_the_standard_library(table):
    tree = pyast.parse(table.source)
    imported = set()
    for node in pyast.walk(tree):
        if isinstance(node, pyast.Import):
            imported |= {a.name for a in node.names}
        elif isinstance(node, pyast.ImportFrom):
            imported.add(node.module)
    assert imported <= {"math", "typing", "jax", "jax.numpy"}, imported


def test_in_process_table_executes_the_same_text(table):
    assert table.source == codegen.module_source(list(table.programs))
    assert table.source.startswith('"""A compiled hdsl table of 11 heuristic program(s).')
    for name in table.names:
        assert f"\ndef h_{name}(obs, ig, fg, key, ekey):\n" in table.source


# ---------------------------------------------------------------- the content hash

CHASE = "heuristic chase {\n    param pick: int in 0..4 = 0\n\n    let quarry = rank(allocated, pick, dist(self.pos, it.pos))\n\n    seek quarry.pos\n}\n"


def test_table_hash_is_stable_across_builds(table):
    again = build_table(paths=library_paths())
    assert again.hash == table.hash and again.source == table.source
    assert re.fullmatch(r"[0-9a-f]{64}", table.hash)
    assert f"TABLE_HASH = {table.hash!r}" in table.source


def test_table_hash_follows_meaning_not_layout():
    base = build_table(sources=[("chase.hdsl", CHASE)]).hash
    squashed = "heuristic chase{param pick:int in 0..4=0 let quarry=rank(allocated,pick,dist(self.pos,it.pos)) seek quarry.pos}"
    assert build_table(sources=[("elsewhere/other_name.hdsl", squashed)]).hash == base  # layout and path do not count
    changed = CHASE.replace("0..4 = 0", "0..5 = 0")
    assert build_table(sources=[("chase.hdsl", changed)]).hash != base
    changed = CHASE.replace("seek quarry.pos", "seek quarry.pos + quarry.vel")
    assert build_table(sources=[("chase.hdsl", changed)]).hash != base


def test_table_hash_depends_on_order_and_members(table):
    names = list(table.names)
    assert table.subset(names[::-1]).hash != table.hash
    assert table.subset(names[:-1]).hash != table.hash
    assert table.subset(names).hash == table.hash


def test_changing_one_shipped_heuristic_changes_the_hash(table, tmp_path):
    paths = library_paths()
    edited = tmp_path / "circle.hdsl"
    edited.write_text(Path(paths[2]).read_text().replace("0.35 +", "0.36 +"))
    assert build_table(paths=paths[:2] + [edited] + paths[3:]).hash != table.hash


# ---------------------------------------------------------------- user names never become code

NASTY_NAMES = ["__import__", "lambda_", "exec", "eval", "__class__", "__builtins__", "import", "lambda", "def",
               "return", "class", "None", "True", "jnp", "jax", "obs", "key", "_seek", "act", "PROGRAMS",
               "it1", "_each1", "p_x", "__init__", "print", "open", "os", "sys", "globals"]


def _hostile_program(names) -> str:
    lets = "\n".join(f"    let {n} = {prev} + 1.0" for prev, n in zip(["1.0"] + names[:-1], names))
    params = "\n".join(f"    param q{n}: float in 0.0..1.0 = 0.5" for n in names[:3])
    return f"heuristic __import__ {{\n{params}\n    draw exec_ = uniform(0.0, 1.0)\n{lets}\n    seek vec({names[-1]}, exec_)\n}}\n"


GENERATOR_VOCABULARY = {"obs", "ig", "fg", "key", "ekey", "jnp", "jax"}  # the lowering's own identifiers
DERIVED = re.compile(r"(h_|a_|p_|d_|v_)[A-Za-z0-9_]+|it\d+|_each\d+|_s\d+")


def _program_part(source: str) -> str:
    return source.split("# " + "-" * 70 + " programs", 1)[1].split("# " + "-" * 70 + " table", 1)[0]


def test_hostile_names_are_prefixed_identifiers_only():
    from hdsl.compiler import prelude

    names = list(NASTY_NAMES)
    table = build_table(sources=[("evil.hdsl", _hostile_program(names))])
    program_src = _program_part(table.source)
    tree = pyast.parse(program_src)
    idents, strings = set(), []
    for node in pyast.walk(tree):
        if isinstance(node, pyast.Name):
            idents.add(node.id)
        elif isinstance(node, pyast.FunctionDef):
            idents.add(node.name)
        elif isinstance(node, pyast.arg):
            idents.add(node.arg)
        elif isinstance(node, pyast.Constant) and isinstance(node.value, str):
            strings.append(node.value)
    assert strings == [pyast.get_docstring(tree.body[0], clean=False)], "the only string is the docstring"
    # every identifier is the prelude's, the lowering's own, or derived with a prefix
    known = set(dir(prelude)) | GENERATOR_VOCABULARY
    assert all(i in known or DERIVED.fullmatch(i) for i in idents), sorted(i for i in idents if i not in known and not DERIVED.fullmatch(i))
    # a user name that is not also one of those never appears bare, only in the docstring
    for n in set(names) - known - {"def", "return"}:  # those two are the generated code's own keywords
        for found in re.finditer(rf"(?<![A-Za-z0-9_]){re.escape(n)}(?![A-Za-z0-9_])", program_src):
            line = program_src[: found.start()].rsplit("\n", 1)[-1]
            assert '"""' in line, f"{n!r} appears unprefixed in generated code: {line!r}"
    assert {"h___import__", "v___import__", "v_exec", "d_exec_", "v_obs", "v_key", "v_jnp", "v_it1", "v__each1"} <= idents
    # and the names mean what they say: no binding captured another (1.0, then +1 per let)
    view = example_view(2, 3, 0)
    out = table.act(jax.random.key(0), jax.random.key(1), view, jnp.zeros(2, jnp.int32), jnp.zeros((2, 0), jnp.int32),
                    jnp.full((2, 3), 0.5, jnp.float32))
    np.testing.assert_allclose(np.asarray(out.vec)[:, 0], 1.0 + len(names))


def test_no_call_of_anything_dangerous():
    table = build_table(sources=[("evil.hdsl", _hostile_program(NASTY_NAMES))])
    for node in pyast.walk(pyast.parse(_program_part(table.source))):
        if isinstance(node, pyast.Call) and isinstance(node.func, pyast.Name):
            assert node.func.id not in {"exec", "eval", "__import__", "open", "compile", "getattr", "globals", "print"}


@pytest.mark.parametrize("path", [
    'evil"""\nimport os\nos.system("echo pwned")\n"""',
    "evil'''\\\n\"\"\"; import os #",
    "line\nbreak\\\\ \x00 \u202e tricky",
])
def test_hostile_paths_stay_inside_the_docstring(path):
    table = build_table(sources=[(path, "heuristic h {\n    seek target\n}\n")])
    tree = pyast.parse(table.source)  # still valid Python
    assert not any(isinstance(n, (pyast.Import, pyast.ImportFrom)) and any(a.name == "os" for a in n.names) for n in pyast.walk(tree))
    fn = next(n for n in tree.body if isinstance(n, pyast.FunctionDef) and n.name == "h_h")
    doc = pyast.get_docstring(fn)
    assert doc.startswith("heuristic h (") and "\n" not in doc


@pytest.mark.parametrize("source", [
    "heuristic h { let __import__('os') = 1.0 seek target }",
    "heuristic h { let x = exec('import os') seek target }",
    "heuristic h { let x = obs.me seek target }",
    "heuristic h { let x = self.__class__ seek target }",
    "heuristic h { let x = (lambda: 1)() seek target }",
    "heuristic h { let x = 1.0; import os seek target }",
    "heuristic h { let x = jnp.zeros(2) seek x }",
    "heuristic h { seek target } \n__import__('os').system('echo pwned')",
])
def test_python_smuggled_in_is_rejected(source):
    with pytest.raises(DiagnosticError) as exc:
        build_table(sources=[("evil.hdsl", source)])
    assert exc.value.diagnostics


def test_keyword_names_are_valid_python_after_prefixing():
    for kw in keyword.kwlist + ["match", "case", "_", "type"]:
        text = f"heuristic {kw} {{\n    let {kw} = 1.0\n    seek vec({kw}, {kw})\n}}\n"
        try:
            table = build_table(sources=[("kw.hdsl", text)])
        except DiagnosticError:
            continue  # an hdsl keyword too (if, not, and, or, in, True ...): rejected up front
        pyast.parse(table.source)
        assert f"v_{kw} = 1.0" in table.source
