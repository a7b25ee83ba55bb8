"""02 — The compiled JAX table against the NumPy reference interpreter.

Every shipped heuristic is run two ways on the same random observations and
the same keys: the branch-free compiled dispatch (``table.act``) and the
reference interpreter, an eager tree walker that shares no code with the
lowering (``hdsl.reference_act``). The intents (kind and vector) must agree to
float32 rounding. Then the branch-free certificate of the table is printed.

    python examples/02_compiled_vs_reference.py
"""

from __future__ import annotations

import jax
import numpy as np

import hdsl


def main() -> None:
    table = hdsl.compile()  # the shipped library
    rng = np.random.default_rng(0)
    worst = 0.0
    for seed in range(3):
        n, m = 6, 5
        view = hdsl.example_view(n, m, seed)
        hid = np.arange(n) % len(table)  # agent i runs program i mod 11
        ig = rng.integers(0, 720720, (n, table.n_int)).astype(np.int32)
        fg = rng.uniform(0, 1, (n, table.n_float)).astype(np.float32)
        key, ekey = jax.random.key(seed), jax.random.key(100 + seed)
        intent = table.act(key, ekey, view, hid, ig, fg)
        kinds, vecs = hdsl.reference_act(table, view, hid, ig, fg, key, ekey)
        assert (np.asarray(intent.kind) == kinds).all(), "the two disagree on the kind of intent"
        err = float(np.abs(np.asarray(intent.vec) - vecs).max())
        worst = max(worst, err)
        print(f"view {seed}: {n} agents, programs {[table.names[h] for h in hid[:3]]}..., max |compiled - reference| = {err:.2e}")
    assert worst < 1e-4, worst
    certs = hdsl.certify(table)
    bad = [c for c in certs if not c.ok]
    print(f"certificate: {len(certs)} functions traced, {len(bad)} with a branch or a callback")
    assert not bad


if __name__ == "__main__":
    main()
