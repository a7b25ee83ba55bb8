"""The table dispatch on a batch of episodes (batch-last, as the simulator's pool
calls it): both strategies, every-program-and-select and grouped-by-program,
give every episode exactly its own single-episode result."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdsl.compiler.certify import example_view
from hdsl.compiler.table import build_table
from hdsl.heuristics import attacker_path, library_paths


@pytest.fixture(scope="module")
def library():
    return build_table(paths=[str(p) for p in library_paths()])


def batch_last(views):
    """Views stacked with the episode axis last; per-episode scalars are shared."""
    return type(views[0])(*(x if jnp.ndim(x) == 0 else jnp.stack(xs, axis=-1)
                            for x, xs in zip(views[0], zip(*views))))


def episodes(table, n, m, s, seed, hid=None):
    rng = np.random.default_rng(seed)
    views = [example_view(n, m, seed + e) for e in range(s)]
    hids = rng.integers(-1, len(table) + 1, (n, s)) if hid is None else np.full((n, s), hid)
    igs = rng.integers(-3, 40, (n, table.n_int, s))
    fgs = rng.uniform(-0.2, 1.2, (n, table.n_float, s))
    keys = jax.vmap(jax.random.key)(jnp.arange(s) + seed)
    ekeys = jax.vmap(jax.random.key)(jnp.arange(s) + seed + 1000)
    return (views, keys, ekeys, jnp.asarray(hids, jnp.int32), jnp.asarray(igs, jnp.int32),
            jnp.asarray(fgs, jnp.float32))


def dispatch(table, keys, ekeys, view, hid, ig, fg, grouped):
    m = table._module
    return jax.jit(lambda *a: m._dispatch(table.functions, *a, m.USES_KEY, m.USES_EKEY, grouped=grouped))(
        keys, ekeys, view, hid, ig, fg)


def assert_each_episode(table, views, keys, ekeys, hid, ig, fg, out):
    for e, view in enumerate(views):
        one = table.act(keys[e], ekeys[e], view, hid[..., e], ig[..., e], fg[..., e])
        np.testing.assert_array_equal(np.asarray(out.kind[..., e]), np.asarray(one.kind), err_msg=f"episode {e}")
        np.testing.assert_allclose(np.asarray(out.vec[..., e]), np.asarray(one.vec), rtol=1e-5, atol=1e-6,
                                   err_msg=f"episode {e}")


@pytest.mark.parametrize("grouped", [False, True])
def test_a_batch_of_episodes_gives_each_its_own_intents(library, grouped):
    views, keys, ekeys, hid, ig, fg = episodes(library, 7, 4, 6, seed=3)  # hids include -1 and len(table)
    out = dispatch(library, keys, ekeys, batch_last(views), hid, ig, fg, grouped)
    assert out.kind.shape == (7, 6) and out.vec.shape == (7, 2, 6)
    assert_each_episode(library, views, keys, ekeys, hid, ig, fg, out)
    bad = (np.asarray(hid) < 0) | (np.asarray(hid) >= len(library))
    assert bad.any() and np.all(np.asarray(out.vec)[np.nonzero(bad)[0], :, np.nonzero(bad)[1]] == 0)


def test_grouped_dispatch_over_several_calls_of_one_program(library):
    # 8 x 10 = 80 agents all on one program: three calls of the 32-agent chunk, the last part padding
    assert library._module._chunk_size(80, len(library)) == 32
    views, keys, ekeys, hid, ig, fg = episodes(library, 8, 3, 10, seed=11, hid=library.index("zone_defense"))
    out = dispatch(library, keys, ekeys, batch_last(views), hid, ig, fg, grouped=True)
    assert_each_episode(library, views, keys, ekeys, hid, ig, fg, out)


def test_attacker_draws_are_per_episode_in_a_batch():
    table = build_table(paths=[str(attacker_path())], kind="attacker")
    views, keys, ekeys, hid, ig, fg = episodes(table, 5, 3, 4, seed=2, hid=0)
    out = dispatch(table, keys, ekeys, batch_last(views), hid, ig, fg, grouped=None)
    assert_each_episode(table, views, keys, ekeys, hid, ig, fg, out)


def test_chunk_size_is_a_bounded_power_of_two():
    from hdsl.compiler import prelude

    for rows in (1, 50, 15 * 1024, 45 * 4096):
        for programs in (2, 11, 40):
            c = prelude._chunk_size(rows, programs)
            assert 32 <= c <= 1024 and c & (c - 1) == 0
    assert prelude._chunk_size(15 * 1024, 11) == 512


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 12).flatmap(lambda p: st.tuples(st.just(p), st.lists(st.integers(-3, p + 2), min_size=1,
                                                                             max_size=300))))
def test_program_order_is_a_stable_sort_by_program(case):
    from hdsl.compiler import prelude

    p, h = case
    h = np.asarray(h, np.int32)
    order, starts, counts = (np.asarray(x) for x in prelude._program_order(jnp.asarray(h), p))
    named = np.where((h >= 0) & (h < p), h, -1)
    np.testing.assert_array_equal(order, np.argsort(named, kind="stable"))
    for k in range(p):
        np.testing.assert_array_equal(order[starts[k]:starts[k] + counts[k]], np.nonzero(h == k)[0])
