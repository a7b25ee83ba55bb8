"""Generated well-typed programs: formatter round trip, checker, compiler vs reference.

Programs are generated directly as ASTs (not text), from the op table's
signatures (OPS, BINARY_SIGS, UNARY_SIGS) and the observation names, so every
builtin, operator and observation is reachable and a new builtin is covered
the moment it is added to the table. Properties:

- format -> parse gives an equal AST, and formatting is idempotent;
- check() reports nothing;
- the program compiles, passes the branch-free certificate, and the compiled
  table agrees with the NumPy reference interpreter on random observations;
- jit and non-jit agree, and the same key gives the same result.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdsl.compiler import reference
from hdsl.compiler.certify import certify, example_view
from hdsl.compiler.prelude import observe as prelude_observe
from hdsl.compiler.table import build_table
from hdsl.dsl import ast as A
from hdsl.dsl.checker import check
from hdsl.dsl.formatter import format_module
from hdsl.dsl.ops import BINARY_SIGS, OPS, UNARY_SIGS
from hdsl.dsl.parser import _KEYWORDS, parse
from hdsl.dsl.types import CONSTANTS, OBSERVATIONS, SELF_FIELDS, SPAWN_FIELDS, Each, T, fields_of

F, I, B, V, AG, SELF, S = T.FLOAT, T.INT, T.BOOL, T.VEC2, T.AGENT, T.SELF, T.SET

# The expensive property (compile + certify + trace + reference) runs on fewer examples.
EXPENSIVE = settings(max_examples=max(4, settings.default.max_examples // 4))

RESERVED = set(_KEYWORDS) | set(OPS) | set(CONSTANTS) | {"it"} | {n for k in OBSERVATIONS.values() for n in k}


# ---------------------------------------------------------------- the generator


@dataclass
class Env:
    """What an expression may refer to at the point it is generated."""

    names: dict[str, T]  # visible bindings (observations, constants, params, draws, lets)
    it_depth: int = 0  # > 0 inside a per-element argument: `it` is an agent
    in_draw: bool = False  # a draw reads only params, earlier draws, constants, target and self's spawn fields
    random_ok: bool = True  # uniform() is allowed (not inside a per-element argument)

    def of(self, t: T) -> list[str]:
        return sorted(n for n, nt in self.names.items() if nt == t)

    def inner(self) -> "Env":
        return replace(self, it_depth=self.it_depth + 1, random_ok=False)

    def has_agents(self) -> bool:
        return not self.in_draw

    def has_sets(self) -> bool:
        return bool(self.of(S))


def _can(t: T, env: Env) -> bool:
    if t in (AG, SELF):
        return env.has_agents()
    if t == S:
        return env.has_sets()
    return True


def _arg_types(sig) -> list[T]:
    return [a.of if isinstance(a, Each) else a for a in sig.args]


def _sig_ok(sig, env: Env, op) -> bool:
    if op.random and not env.random_ok:
        return False
    for a in sig.args:
        if isinstance(a, Each):
            continue  # generated in the inner scope, where `it` is an agent
        if not _can(a, env):
            return False
    return True


# Per result type: the calls (op, sig) that produce it.
CALLS: dict[T, list] = {}
for _op in OPS.values():
    for _sig in _op.sigs:
        CALLS.setdefault(_sig.result, []).append((_op, _sig))
BINOPS: dict[T, list] = {}
for _sym, _sigs in BINARY_SIGS.items():
    for _l, _r, _res in _sigs:
        BINOPS.setdefault(_res, []).append((A.BinOp(_sym), _l, _r))
UNOPS: dict[T, list] = {}
for _sym, _sigs in UNARY_SIGS.items():
    for _o, _res in _sigs:
        UNOPS.setdefault(_res, []).append((A.UnOp(_sym), _o))

# Fields by the type they give, for each record type.
AGENT_OBJ_FIELDS = {t: [n for n, (ft, _) in fields_of(AG).items() if ft == t] for t in (F, I, B, V)}
SELF_ONLY_FIELDS = {t: [n for n, (ft, _) in SELF_FIELDS.items() if ft == t and n not in fields_of(AG)] for t in (F, I, B, V)}
SPAWN_BY_TYPE = {t: sorted(n for n in SPAWN_FIELDS if SELF_FIELDS[n][0] == t) for t in (F, I, B, V)}

floats = st.one_of(
    st.sampled_from([0.0, 0.5, 1.0, 2.0, 0.1, 3.0, 1e-3, 10.0]),
    st.floats(0.0, 20.0, allow_nan=False, allow_infinity=False).map(lambda x: float(np.float32(x))),
)
ints = st.integers(0, 12)


def num(value) -> A.Num:
    return A.Num(value, isinstance(value, int) and not isinstance(value, bool))


@st.composite
def leaf(draw, t: T, env: Env):
    """A depth-0 expression of type t (or one assignable to t)."""
    opts = []
    if t == F:
        opts += [lambda: num(draw(floats))]
        opts += [lambda n=n: A.Name(n) for n in env.of(F)]
        opts += [lambda: draw(leaf(I, env))]  # int where a float is expected
    elif t == I:
        opts += [lambda: num(draw(ints))]
        opts += [lambda n=n: A.Name(n) for n in env.of(I)]
    elif t == B:
        opts += [lambda: A.Bool(draw(st.booleans()))]
        opts += [lambda n=n: A.Name(n) for n in env.of(B)]
    elif t == V:
        opts += [lambda n=n: A.Name(n) for n in env.of(V)]
        opts += [lambda: A.Call("vec", (draw(leaf(F, env)), draw(leaf(F, env))))]
    elif t in (AG, SELF):
        if env.it_depth:
            opts += [lambda: A.Name("it")]
        opts += [lambda n=n: A.Name(n) for n in env.of(SELF) + env.of(AG)]
    elif t == S:
        opts += [lambda n=n: A.Name(n) for n in env.of(S)]
    if t in (F, I, B, V):
        opts += [lambda: draw(field_of(t, env, 0))] if _field_possible(t, env) else []
    assert opts, (t, env)
    return draw(st.sampled_from(opts))()


def _field_possible(t: T, env: Env) -> bool:
    if env.in_draw:
        return bool(SPAWN_BY_TYPE[t]) or (t == F and bool(env.of(V)))
    return True


@st.composite
def field_of(draw, t: T, env: Env, depth: int):
    """obj.FIELD of type t."""
    opts = []
    if env.in_draw:
        opts += [lambda n=n: A.Field(A.Name("self"), n) for n in SPAWN_BY_TYPE[t]]
        if t == F:
            opts += [lambda: A.Field(draw(expr(V, env, depth - 1)), draw(st.sampled_from(["x", "y"])))]
        return draw(st.sampled_from(opts))()
    if t == F:
        opts += [lambda: A.Field(draw(expr(V, env, depth - 1)), draw(st.sampled_from(["x", "y"])))]
    if AGENT_OBJ_FIELDS[t]:
        opts += [lambda: A.Field(draw(expr(AG, env, depth - 1)), draw(st.sampled_from(AGENT_OBJ_FIELDS[t])))]
    if SELF_ONLY_FIELDS[t]:
        opts += [lambda: A.Field(A.Name("self"), draw(st.sampled_from(SELF_ONLY_FIELDS[t])))]
    return draw(st.sampled_from(opts))()


@st.composite
def call_of(draw, t: T, env: Env, depth: int, pick=None):
    """A call whose result has type t; `pick` = (op, sig) forces the builtin."""
    cands = [(op, sig) for op, sig in CALLS.get(t, []) if _sig_ok(sig, env, op)]
    if t == F:  # int-valued calls are floats too
        cands += [(op, sig) for op, sig in CALLS.get(I, []) if _sig_ok(sig, env, op)]
    if t in (AG, SELF):
        cands = [(op, sig) for op, sig in CALLS.get(AG, []) if _sig_ok(sig, env, op)]
    op, sig = pick if pick is not None else draw(st.sampled_from(cands))
    args = []
    for a in sig.args:
        if isinstance(a, Each):
            args.append(draw(expr(a.of, env.inner(), depth - 1)))
        else:
            args.append(draw(expr(a, env, depth - 1)))
    return A.Call(op.name, tuple(args))


@st.composite
def expr(draw, t: T, env: Env, depth: int = 3):
    """A well-typed expression of type t (or assignable to t) in env."""
    if depth <= 0:
        return draw(leaf(t, env))
    kinds = ["leaf", "call", "if"]
    if t in BINOPS:
        kinds.append("binary")
    if t in UNOPS:
        kinds.append("unary")
    if t in (F, I, B, V) and _field_possible(t, env):
        kinds.append("field")
    kind = draw(st.sampled_from(kinds))
    if kind == "leaf" or (kind == "call" and not any(_sig_ok(s, env, o) for o, s in CALLS.get(AG if t == SELF else t, []))):
        return draw(leaf(t, env))
    if kind == "call":
        return draw(call_of(t, env, depth))
    if kind == "binary":
        op, l, r = draw(st.sampled_from(BINOPS[t]))
        return A.Binary(op, draw(expr(l, env, depth - 1)), draw(expr(r, env, depth - 1)))
    if kind == "unary":
        op, o = draw(st.sampled_from(UNOPS[t]))
        return A.Unary(op, draw(expr(o, env, depth - 1)))
    if kind == "field":
        return draw(field_of(t, env, depth))
    # if-then-else: both branches of the wanted type (self and an agent mix)
    return A.If(draw(expr(B, env, depth - 1)), draw(expr(t, env, depth - 1)), draw(expr(t, env, depth - 1)))


names = st.from_regex(r"[a-z][a-z0-9_]{0,7}", fullmatch=True).filter(lambda n: n not in RESERVED)


@st.composite
def param_decl(draw, name: str):
    if draw(st.booleans()):
        lo = draw(st.integers(-20, 20))
        hi = lo + draw(st.integers(1, 30))
        default = draw(st.integers(lo, hi))
        return A.Param(name, "int", num(lo), num(hi), num(default))
    lo = draw(st.one_of(st.integers(-10, 10), st.floats(-10, 10).map(lambda x: round(x, 3))))
    hi = lo + draw(st.one_of(st.integers(1, 10), st.floats(0.01, 10).map(lambda x: round(x, 3)).filter(lambda x: x > 0)))
    if hi <= lo:
        hi = lo + 1
    default = draw(st.floats(float(lo), float(hi)).map(lambda x: min(max(round(x, 4), lo), hi)))
    as_num = lambda v: num(v) if isinstance(v, int) else A.Num(float(v), False)  # noqa: E731
    return A.Param(name, "float", as_num(lo), as_num(hi), as_num(default))


@st.composite
def program(draw, name: str, kind: str = "heuristic", depth: int = 3):
    env = Env({n: t for n, (t, _a, _d) in OBSERVATIONS[kind].items()} | {n: t for n, (t, _v, _d) in CONSTANTS.items()})
    n_params, n_draws, n_lets = draw(st.integers(0, 3)), draw(st.integers(0, 2)), draw(st.integers(0, 4))
    binding_names = draw(st.lists(names, min_size=n_params + n_draws + n_lets, max_size=n_params + n_draws + n_lets, unique=True))
    decls: list = []
    for n in binding_names[:n_params]:
        p = draw(param_decl(n))
        decls.append(p)
        env.names[n] = I if p.type == "int" else F
    draw_env = Env({n: t for n, t in env.names.items() if t in (F, I) and (n in binding_names or n in CONSTANTS)} | {"target": V},
                   in_draw=True)
    for n in binding_names[n_params:n_params + n_draws]:
        t = draw(st.sampled_from([F, F, I, B, V]))
        e = draw(expr(t, draw_env, depth - 1))
        decls.append(A.Draw(n, e))
        draw_env.names[n] = t
        env.names[n] = t
    for n in binding_names[n_params + n_draws:]:
        t = draw(st.sampled_from([F, F, I, B, V, V, AG, S]))
        if not _can(t, env):
            t = F
        e = draw(expr(t, env, depth))
        if t == AG and isinstance(e, A.Name) and env.names.get(e.id) == SELF:
            t = SELF
        decls.append(A.Let(n, e))
        env.names[n] = t
    out_kind = draw(st.sampled_from(["seek", "move", "steer"]))
    if out_kind == "seek":
        out = A.Seek(draw(expr(V, env, depth)))
    elif out_kind == "move":
        out = A.Move(draw(expr(V, env, depth)))
    else:
        out = A.Steer(draw(expr(F, env, depth)), draw(expr(F, env, depth)))
    return A.Program(kind, name, tuple(decls), out)


comment_text = st.text(st.characters(codec="ascii", min_codepoint=32, max_codepoint=126), max_size=20).map(str.strip)


@st.composite
def with_comments(draw, prog: A.Program):
    """Attach random comments, the way the parser attaches them."""
    def deco(node):
        return replace(node, comments=tuple(draw(st.lists(comment_text, max_size=2))),
                       trailing=draw(st.none() | comment_text))

    decls = tuple(deco(d) for d in prog.decls)
    return replace(deco(prog), decls=decls, output=deco(prog.output),
                   closing_comments=tuple(draw(st.lists(comment_text, max_size=1))))


@st.composite
def modules(draw, max_programs: int = 1, comments: bool = False, kinds=("heuristic",)):
    kind = draw(st.sampled_from(kinds))
    n = draw(st.integers(1, max_programs))
    prog_names = draw(st.lists(names, min_size=n, max_size=n, unique=True))
    progs = []
    for pn in prog_names:
        p = draw(program(pn, kind))
        if comments:
            p = draw(with_comments(p))
        progs.append(p)
    end = tuple(draw(st.lists(comment_text, max_size=1))) if comments else ()
    return A.Module(tuple(progs), "<generated>", end)


# ---------------------------------------------------------------- cheap properties


def _checked(text: str):
    module, diags = parse(text, "gen.hdsl")
    assert not diags, "\n".join(d.header() for d in diags) + "\n" + text
    checked, diags = check(module)
    assert not diags, "\n".join(d.header() for d in diags) + "\n" + text
    return module, checked


@given(modules(max_programs=2, comments=True, kinds=("heuristic", "attacker")))
def test_format_parse_roundtrip(module):
    text = format_module(module)
    parsed, diags = parse(text, "gen.hdsl")
    assert not diags, "\n".join(d.header() for d in diags) + "\n" + text
    assert parsed == module, text
    assert format_module(parsed) == text  # idempotent


@given(modules(max_programs=2, kinds=("heuristic", "attacker")))
def test_generated_programs_check_clean(module):
    _, checked = _checked(format_module(module))
    for cp in checked.programs:
        for d in cp.program.decls:
            if isinstance(d, (A.Let, A.Draw)):
                assert cp.type_of(d.expr) != T.ERROR


def _heuristic_env() -> Env:
    return Env({n: t for n, (t, _a, _d) in OBSERVATIONS["heuristic"].items()} | {n: t for n, (t, _v, _d) in CONSTANTS.items()})


ALL_SIGS = [(op, sig) for op in OPS.values() for sig in op.sigs]
ALL_OPERATORS = [(op, sig) for res, sigs in BINOPS.items() for op, *sig in ((o, l, r, res) for o, l, r in sigs)] + \
                [(op, sig) for res, sigs in UNOPS.items() for op, *sig in ((o, x, res) for o, x in sigs)]
_USE = {F: "vec(r, r)", I: "vec(r, r)", B: "if r then self.pos else target", V: "r",
        AG: "r.pos + r.vel", S: "mean(r, it.pos) + vec(count(r), 0)"}


def _program_using_r(name: str, expr_: A.Expr, t: T) -> A.Program:
    out, _ = parse(f"heuristic x {{ seek {_USE[t]} }}")
    return A.Program("heuristic", name, (A.Let("r", expr_),), out.programs[0].output)


@st.composite
def every_builtin(draw):
    """One program per signature of every builtin and every operator: `let r = ...`, r used in the output."""
    env = _heuristic_env()
    progs = []
    for i, (op, sig) in enumerate(ALL_SIGS):
        progs.append(_program_using_r(f"b{i}_{op.name}", draw(call_of(sig.result, env, 2, pick=(op, sig))), sig.result))
    for i, (op, sig) in enumerate(ALL_OPERATORS):
        if isinstance(op, A.BinOp):
            l, r, res = sig
            e = A.Binary(op, draw(expr(l, env, 2)), draw(expr(r, env, 2)))
        else:
            x, res = sig
            e = A.Unary(op, draw(expr(x, env, 2)))
        progs.append(_program_using_r(f"o{i}", e, res))
    return A.Module(tuple(progs), "<every builtin>")


@settings(max_examples=2, derandomize=True, database=None)
@given(every_builtin())
def test_every_builtin_signature_checks_and_agrees_with_reference(module):
    """Deterministic reach: each signature of each builtin, generated in context,
    checks clean with that signature, compiles, and agrees with the reference."""
    text = format_module(module)
    _, checked = _checked(text)
    for cp, (op, sig) in zip(checked.programs, ALL_SIGS):
        call = cp.program.decls[0].expr
        # (an int argument where a float is wanted may pick the op's int overload instead)
        assert call.func == op.name and cp.sigs[id(call)] in op.sigs, (op.name, sig)
    for cp, (op, sig) in zip(checked.programs[len(ALL_SIGS):], ALL_OPERATORS):
        assert cp.program.decls[0].expr.op == op and cp.binding_types["r"] in (sig[-1], I), format_module(A.Module((cp.program,)))
    table = build_table(sources=[("every.hdsl", text)])
    view = example_view(3, 4, 11)
    key, ekey = jax.random.key(3), jax.random.key(4)
    for h in range(len(table)):
        hid = jnp.full((3,), h, jnp.int32)
        ig, fg = jnp.zeros((3, table.n_int), jnp.int32), jnp.zeros((3, table.n_float), jnp.float32)
        got = table.functions[h]  # each program on its own: cheaper to trace than the whole table
        obs = [prelude_observe(view, i) for i in range(3)]
        outs = [got(o, ig[i], fg[i], jax.random.fold_in(key, i), jax.random.fold_in(ekey, i)) for i, o in enumerate(obs)]
        kinds, vecs = reference.run_table(table.programs, view, np.asarray(hid), np.asarray(ig), np.asarray(fg), key, ekey)
        np.testing.assert_array_equal([int(k) for k, _ in outs], kinds)
        np.testing.assert_allclose(np.stack([np.asarray(v) for _, v in outs]), vecs, rtol=1e-5, atol=1e-5, err_msg=table.names[h])


def test_generator_reaches_every_observation():
    seen_names = set()

    def walk(e):
        if isinstance(e, A.Name):
            seen_names.add(e.id)
        for c in A.children(e):
            walk(c)

    @settings(max_examples=200, database=None, derandomize=True)
    @given(modules(max_programs=1))
    def collect(module):
        for p in module.programs:
            for d in p.decls:
                if not isinstance(d, A.Param):
                    walk(d.expr)
            for f in ("point", "velocity", "turn", "accel"):
                if hasattr(p.output, f):
                    walk(getattr(p.output, f))

    collect()
    assert set(OBSERVATIONS["heuristic"]) | {"it", "pi"} <= seen_names, set(OBSERVATIONS["heuristic"]) - seen_names


# ---------------------------------------------------------------- compiled vs reference


def _inputs(table, n: int, seed: int):
    rng = np.random.default_rng(seed)
    hid = jnp.asarray(rng.integers(0, len(table), n), jnp.int32)
    ig = jnp.asarray(rng.integers(-3, 40, (n, table.n_int)), jnp.int32)
    fg = jnp.asarray(rng.uniform(-0.2, 1.2, (n, table.n_float)), jnp.float32)
    return hid, ig, fg


def _assert_agree(table, view, hid, ig, fg, key, ekey, got, text):
    kinds, vecs = reference.run_table(table.programs, view, np.asarray(hid), np.asarray(ig), np.asarray(fg), key, ekey)
    np.testing.assert_array_equal(np.asarray(got.kind), kinds, err_msg=text)
    np.testing.assert_allclose(np.asarray(got.vec), vecs, rtol=1e-5, atol=1e-5, err_msg=text)
    assert np.all(np.isfinite(np.asarray(got.vec)))
    assert np.all(np.abs(np.asarray(got.vec)) <= 1e6)


@EXPENSIVE
@given(module=modules(max_programs=3, kinds=("heuristic", "attacker")), seed=st.integers(0, 2**16),
       n=st.integers(1, 5), m=st.integers(1, 6))
def test_compiled_agrees_with_reference(module, seed, n, m):
    text = format_module(module)
    _checked(text)
    kind = module.programs[0].kind
    table = build_table(sources=[("gen.hdsl", text)], kind=kind)
    certs = certify(table)
    assert all(c.ok for c in certs), [(c.name, c.forbidden) for c in certs]
    view = example_view(n, m, seed)
    hid, ig, fg = _inputs(table, n, seed)
    key, ekey = jax.random.key(seed), jax.random.key(seed + 1)
    jitted = jax.jit(table.act)
    got = jitted(key, ekey, view, hid, ig, fg)
    _assert_agree(table, view, hid, ig, fg, key, ekey, got, text)
    # jit and non-jit agree
    eager = table.act(key, ekey, view, hid, ig, fg)
    np.testing.assert_array_equal(np.asarray(eager.kind), np.asarray(got.kind))
    np.testing.assert_allclose(np.asarray(eager.vec), np.asarray(got.vec), rtol=1e-5, atol=1e-5, err_msg=text)
    # the same key gives the same result, bit for bit
    again = jitted(key, ekey, view, hid, ig, fg)
    np.testing.assert_array_equal(np.asarray(again.vec), np.asarray(got.vec))
    # a batch-last batch of episodes (both dispatch strategies) gives each episode's own result
    views = [view] + [example_view(n, m, seed + e) for e in (1, 2)]
    keys = jnp.stack([key, jax.random.key(seed + 7), jax.random.key(seed + 8)])
    ekeys = jnp.stack([ekey, jax.random.key(seed + 9), jax.random.key(seed + 10)])
    batch = batch_last(views)
    inputs = [_inputs(table, n, seed + e) for e in range(3)]
    hids, igs, fgs = (jnp.stack([x[j] for x in inputs], axis=-1) for j in range(3))
    for grouped in (False, True):
        out = table._module._dispatch(table.functions, keys, ekeys, batch, hids, igs, fgs, True, True, grouped=grouped)
        for e in range(3):
            one = table.act(keys[e], ekeys[e], views[e], *inputs[e])
            np.testing.assert_array_equal(np.asarray(out.kind[..., e]), np.asarray(one.kind), err_msg=text)
            np.testing.assert_allclose(np.asarray(out.vec[..., e]), np.asarray(one.vec), rtol=1e-5, atol=1e-5,
                                       err_msg=f"grouped={grouped} episode {e}\n{text}")


def batch_last(views):
    """Episode views stacked batch-last (the simulator pool's layout): per-episode
    scalars shared (equal in example_view), every other field gains a last axis."""
    return type(views[0])(*(x if jnp.ndim(x) == 0 else jnp.stack(xs, axis=-1)
                            for x, xs in zip(views[0], zip(*views))))


# ---------------------------------------------------------------- randomness and tracing

RANDOM = """
heuristic noisy {
    draw fixed = uniform(0.0, 1.0)
    let fresh = uniform(0.0, 1.0)
    seek vec(fixed, fresh)
}
"""


@pytest.fixture(scope="module")
def noisy():
    table = build_table(sources=[("noisy.hdsl", RANDOM)])
    return table, jax.jit(table.act)


def test_same_key_same_draws_and_keys_matter(noisy):
    table, act = noisy
    view = example_view(4, 3, 0)
    hid, ig, fg = _inputs(table, 4, 0)
    k1, k2, e1, e2 = (jax.random.key(i) for i in range(4))
    a = np.asarray(act(k1, e1, view, hid, ig, fg).vec)
    b = np.asarray(act(k1, e1, view, hid, ig, fg).vec)
    np.testing.assert_array_equal(a, b)
    c = np.asarray(act(k2, e1, view, hid, ig, fg).vec)  # new step key: fresh draws change, spawn draws do not
    np.testing.assert_array_equal(a[:, 0], c[:, 0])
    assert np.all(a[:, 1] != c[:, 1])
    d = np.asarray(act(k1, e2, view, hid, ig, fg).vec)  # new episode key: the spawn draw changes
    assert np.all(a[:, 0] != d[:, 0])
    np.testing.assert_array_equal(a[:, 1], d[:, 1])
    assert len(set(a[:, 0].tolist())) == 4, "each agent draws its own value"
    assert np.all((a >= 0) & (a < 1))
    kinds, vecs = reference.run_table(table.programs, view, np.asarray(hid), np.asarray(ig), np.asarray(fg), k1, e1)
    np.testing.assert_allclose(vecs, a, rtol=1e-6)


def test_jitted_table_traces_once_per_shape(noisy):
    table, _ = noisy
    traces = []

    def counted(key, ekey, view, hid, ig, fg):
        traces.append(1)  # a Python side effect: runs only while tracing
        return table.act(key, ekey, view, hid, ig, fg)

    act = jax.jit(counted)
    hid, ig, fg = _inputs(table, 4, 0)
    outs = [act(jax.random.key(s), jax.random.key(s + 7), example_view(4, 3, s), hid, ig, fg) for s in range(4)]
    assert len(traces) == 1
    assert len({tuple(np.asarray(o.vec).ravel().tolist()) for o in outs}) == 4
    hid5, ig5, fg5 = _inputs(table, 5, 0)
    act(jax.random.key(0), jax.random.key(1), example_view(5, 3, 0), hid5, ig5, fg5)
    assert len(traces) == 2  # a new shape traces again, once
    act(jax.random.key(2), jax.random.key(3), example_view(5, 3, 1), hid5, ig5, fg5)
    assert len(traces) == 2


# ---------------------------------------------------------------- regressions found by the generator

SELF_IN_IF = """
heuristic pick_self {
    let q = if t > 1.0 then self else nearest(reds, self.pos)
    let r = if t < 1.0 then nearest(reds, self.pos) else self
    seek q.pos + r.vel
}
"""


@pytest.mark.parametrize("t", [0.5, 1.5])
def test_if_mixing_self_and_an_agent_compiles(t):
    """`if c then self else AGENT` is well typed (agent); it used to crash the lowering and the reference."""
    table = build_table(sources=[("self_if.hdsl", SELF_IN_IF)])
    view = example_view(3, 4, 2)._replace(t=jnp.float32(t))
    hid, ig, fg = _inputs(table, 3, 0)
    key = jax.random.key(0)
    got = table.act(key, key, view, hid, ig, fg)
    _assert_agree(table, view, hid, ig, fg, key, key, got, SELF_IN_IF)
