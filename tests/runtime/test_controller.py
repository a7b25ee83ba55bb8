"""The controller (intent -> (turn, accel)) and the paper's motion dynamics."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdsl.compiler.prelude import MOVE, SEEK, STEER, Intent
from hdsl.runtime.controller import apply_action, to_action

OMEGA, DT, VMIN, VMAX = 2.0, 0.1, 0.05, 0.15  # one step turns at most 0.2 rad

_to_action = jax.jit(to_action)


def act(kind, vec, pos=(0.0, 0.0), heading=0.0, speed=0.1, vmin=VMIN, vmax=VMAX, omega=OMEGA, dt=DT):
    """to_action for one agent; returns (turn, accel) as floats."""
    intent = Intent(jnp.array([kind], jnp.int32), jnp.array([vec], jnp.float32))
    turn, accel = _to_action(intent, jnp.array([pos], jnp.float32), jnp.array([heading], jnp.float32),
                             jnp.array([speed], jnp.float32), vmin, vmax, omega, dt)
    return float(turn[0]), float(accel[0])


def fly(turn, accel, heading=0.0, speed=0.1):
    pos, th, v = apply_action(jnp.array([turn]), jnp.array([accel]), jnp.zeros((1, 2)), jnp.array([heading]),
                              jnp.array([speed]), VMIN, VMAX, OMEGA, DT)
    return np.asarray(pos[0]), float(th[0]), float(v[0])


def point_at(angle, r=1.0):
    return (r * math.cos(angle), r * math.sin(angle))


class TestTurn:
    def test_turns_left_toward_a_point_on_the_left(self):
        turn, _ = act(SEEK, point_at(0.1))
        assert turn > 0

    def test_turns_right_toward_a_point_on_the_right(self):
        turn, _ = act(SEEK, point_at(-0.1))
        assert turn < 0

    def test_small_error_is_corrected_in_one_step(self):
        err = 0.12  # below omega * dt = 0.2
        turn, accel = act(SEEK, point_at(0.7 + err), heading=0.7)
        assert 0 < turn < 1
        _, new_heading, _ = fly(turn, accel, heading=0.7)
        assert new_heading == pytest.approx(0.7 + math.tan(err), abs=1e-5)  # tan(err) ~ err
        assert new_heading == pytest.approx(0.7 + err, abs=1e-3)

    def test_large_error_saturates(self):
        assert act(SEEK, point_at(1.0))[0] == 1.0
        assert act(SEEK, point_at(-1.0))[0] == -1.0

    @pytest.mark.parametrize("angle,expected", [(2.0, 1.0), (-2.0, -1.0), (math.pi / 2 + 1e-3, 1.0)])
    def test_goal_behind_turns_full_by_the_sign_of_the_cross_product(self, angle, expected):
        assert act(SEEK, point_at(angle))[0] == expected

    def test_dead_astern_turns_left(self):
        assert act(SEEK, (-1.0, 0.0))[0] == 1.0  # cross = 0, dot < 0: sign(0) -> +1

    def test_zero_direction_does_not_turn(self):
        assert act(SEEK, (0.3, 0.4), pos=(0.3, 0.4))[0] == 0.0
        assert act(MOVE, (0.0, 0.0))[0] == 0.0

    def test_move_turns_toward_the_velocity(self):
        assert act(MOVE, (0.0, 1.0), pos=(5.0, 5.0))[0] == 1.0  # position is irrelevant for MOVE
        assert 0 < act(MOVE, point_at(0.05, 0.1))[0] < 1

    def test_turn_rate_is_respected(self):
        for angle in np.linspace(-3, 3, 13):
            turn, accel = act(SEEK, point_at(angle))
            _, h, _ = fly(turn, accel)
            assert abs(h) <= OMEGA * DT + 1e-6


class TestSpeed:
    def test_seek_accelerates_toward_full_speed(self):
        assert act(SEEK, (1.0, 0.0), speed=0.1)[1] == pytest.approx(0.5)  # (0.15 - 0.1) / 0.1
        assert act(SEEK, (1.0, 0.0), speed=VMIN)[1] == 1.0  # saturates
        assert act(SEEK, (1.0, 0.0), speed=VMAX)[1] == 0.0

    def test_move_accelerates_toward_the_magnitude(self):
        _, accel = act(MOVE, (0.08, 0.0), speed=0.1)
        assert accel == pytest.approx(-0.2, abs=1e-6)
        _, _, v = fly(0.0, accel, speed=0.1)
        assert v == pytest.approx(0.08, abs=1e-6)  # reached in one step

    def test_move_magnitude_is_clipped_to_the_speed_limits(self):
        assert act(MOVE, (10.0, 0.0), speed=VMAX)[1] == 0.0
        assert act(MOVE, (1e-4, 0.0), speed=VMIN)[1] == 0.0
        assert act(MOVE, (0.0, 0.0), speed=VMIN)[1] == 0.0

    def test_speed_stays_within_limits(self):
        for accel in (-1.0, 1.0):
            for v0 in (VMIN, 0.1, VMAX):
                _, _, v = fly(0.0, accel, speed=v0)
                assert np.float32(VMIN) <= v <= np.float32(VMAX)  # the limits, in float32


class TestSteer:
    def test_passes_through(self):
        assert act(STEER, (0.3, -0.7)) == pytest.approx((0.3, -0.7))

    def test_clips(self):
        assert act(STEER, (4.0, -9.0)) == (1.0, -1.0)

    def test_unknown_kind_is_steer(self):
        assert act(7, (0.25, 0.5)) == pytest.approx((0.25, 0.5))


class TestDynamics:
    def test_paper_update_uses_new_speed_and_heading(self):
        pos, th, v = apply_action(jnp.array([0.5]), jnp.array([0.3]), jnp.array([[1.0, 2.0]]),
                                  jnp.array([0.4]), jnp.array([0.1]), VMIN, VMAX, OMEGA, DT)
        th_want = 0.4 + OMEGA * 0.5 * DT
        v_want = 0.1 + 0.3 * DT
        assert float(th[0]) == pytest.approx(th_want, abs=1e-6)
        assert float(v[0]) == pytest.approx(v_want, abs=1e-6)
        np.testing.assert_allclose(np.asarray(pos[0]),
                                   [1.0 + v_want * math.cos(th_want) * DT, 2.0 + v_want * math.sin(th_want) * DT],
                                   atol=1e-6)

    def test_heading_is_wrapped(self):
        _, th, _ = fly(1.0, 0.0, heading=math.pi - 0.05)
        assert -math.pi <= th < math.pi
        assert math.cos(th) == pytest.approx(math.cos(math.pi + 0.15), abs=1e-5)


finite = st.floats(allow_nan=False, allow_infinity=False, width=32)


@settings(deadline=None)  # example count from the hypothesis profile (tests/conftest.py)
@given(kind=st.integers(-1, 3), vx=finite, vy=finite, px=finite, py=finite, heading=finite, speed=finite,
       vmin=finite, vmax=finite, omega=finite, dt=finite)
def test_total_on_any_finite_input(kind, vx, vy, px, py, heading, speed, vmin, vmax, omega, dt):
    turn, accel = act(kind, (vx, vy), (px, py), heading, speed, vmin, vmax, omega, dt)
    assert math.isfinite(turn) and math.isfinite(accel)
    assert -1.0 <= turn <= 1.0 and -1.0 <= accel <= 1.0


def test_broadcasts_over_agents():
    n = 5
    intent = Intent(jnp.array([SEEK, MOVE, STEER, SEEK, MOVE], jnp.int32), jnp.ones((n, 2)))
    turn, accel = to_action(intent, jnp.zeros((n, 2)), jnp.zeros(n), jnp.full(n, 0.1), VMIN, VMAX, OMEGA, DT)
    assert turn.shape == accel.shape == (n,)
    assert turn.dtype == accel.dtype == jnp.float32
