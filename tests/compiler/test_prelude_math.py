"""The prelude's arithmetic-only atan2 (and the controller's sincos) against float64."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdsl.compiler import prelude
from hdsl.runtime import controller

_atan2 = jax.jit(prelude._atan2)
# XLA's CPU code flushes subnormals to zero, so the inputs are zero or normal floats
finite = st.floats(allow_nan=False, allow_infinity=False, width=32, allow_subnormal=False)


def _exact(y, x):
    y, x = np.float64(y), np.float64(x)
    return np.where((x == 0) & (y == 0), 0.0, np.arctan2(y, x))


def test_atan2_is_within_3e7_over_every_magnitude():
    rng = np.random.default_rng(0)
    mag = 10.0 ** rng.uniform(-37, 38, (2, 400_000))
    y, x = (mag * rng.choice([-1.0, 1.0], mag.shape)).astype(np.float32)
    got = np.asarray(_atan2(jnp.asarray(y), jnp.asarray(x)))
    assert np.max(np.abs(got - _exact(y, x))) < 3e-7
    assert np.all(np.abs(got) <= np.float32(math.pi))


@pytest.mark.parametrize("y, x, want", [
    (0.0, 0.0, 0.0), (-0.0, 0.0, 0.0), (0.0, -1.0, math.pi), (-0.0, -1.0, -math.pi), (0.0, 1.0, 0.0),
    (1.0, 0.0, math.pi / 2), (-1.0, 0.0, -math.pi / 2), (1.0, 1.0, math.pi / 4), (-1.0, -1.0, -3 * math.pi / 4),
    (1e-30, -1.0, math.pi), (3e38, 1e-30, math.pi / 2),
])
def test_atan2_axes_diagonals_and_signed_zeros(y, x, want):
    assert float(_atan2(jnp.float32(y), jnp.float32(x))) == pytest.approx(want, abs=3e-7)


@settings(max_examples=300, deadline=None)
@given(finite, finite)
def test_atan2_matches_float64_anywhere(y, x):
    assert abs(float(_atan2(jnp.float32(y), jnp.float32(x))) - float(_exact(y, x))) < 3e-7


def test_sincos_is_within_1e7_where_the_dynamics_use_it():
    theta = np.linspace(-12000.0, 12000.0, 2_000_001, dtype=np.float32)
    s, c = (np.asarray(v) for v in jax.jit(controller.sincos)(jnp.asarray(theta)))
    exact = theta.astype(np.float64)
    assert np.max(np.abs(s - np.sin(exact))) < 1e-7 and np.max(np.abs(c - np.cos(exact))) < 1e-7
