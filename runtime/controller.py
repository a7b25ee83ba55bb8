"""The low-level controller: a steering intent -> an action (turn, accel) in [-1, 1]^2.

A heuristic says what it wants (`SEEK` a point at full speed, `MOVE` at a desired
velocity, or `STEER` with a raw action); the controller turns that into the
paper's action within the dynamics' limits (turn rate, speed limits).

Heading errors come from dot and cross products, not atan2 (atan2 is ~40x slower
than a sqrt on XLA CPU). With h the heading's unit vector and d the desired
direction, c = cross(h, d) = |d| sin(err) and k = dot(h, d) = |d| cos(err):

* k > 0 (error under 90 degrees): tan(err) = c / k and
  turn = clip(c / k / (omega_max * dt), -1, 1). An error that one step can
  correct is corrected in one step (tan(err) ~ err when small); larger ones
  saturate.
* k <= 0 (the goal is behind): turn = +1 or -1 by sign(c), with sign(0) = +1
  (dead astern turns left).
* d = 0 (no direction, e.g. seeking the point the agent is on): turn = 0.

accel = clip((desired_speed - speed) / dt, -1, 1): the most the paper's dynamics
allow toward the desired speed, reached exactly when one step suffices.

Every function is total: any finite input gives a finite action (infinite or
huge differences are clipped before use; divisions are guarded).
"""

from __future__ import annotations

import jax.numpy as jnp

from hdsl.compiler.prelude import MOVE, SEEK, STEER, Intent

_HUGE = 1e30  # differences are clipped to this box before use, so none is infinite

# sin and cos of a heading by quadrant reduction and polynomials on [-pi/4, pi/4]
# (minimax coefficients as in Cephes' sinf/cosf; error ~1 ulp): XLA's CPU sin and
# cos are per-element library calls, ~10 ns each, and every agent needs one pair
# per step. Valid for |x| < 12,000 (the products k * _PIO2_* stay exact); the
# dynamics only ever pass wrapped headings, |x| <= pi + one step's turn.
_PIO2_HI, _PIO2_MID, _PIO2_LO = 1.5703125, 4.837512969970703125e-4, 7.54978995489188216e-8
_S1, _S2, _S3 = -1.6666654611e-1, 8.3321608736e-3, -1.9515295891e-4
_C1, _C2, _C3 = 4.166664568298827e-2, -1.388731625493765e-3, 2.443315711809948e-5


def sincos(x):
    """(sin x, cos x), float32, for |x| < 12,000 (see above)."""
    x = jnp.asarray(x, jnp.float32)
    k = jnp.round(x * jnp.float32(2 / jnp.pi))
    r = ((x - k * _PIO2_HI) - k * _PIO2_MID) - k * _PIO2_LO
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * _S3))
    c = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * _C3))
    q = jnp.bitwise_and(k.astype(jnp.int32), 3)
    sin = jnp.where(q == 0, s, jnp.where(q == 1, c, jnp.where(q == 2, -s, -c)))
    cos = jnp.where(q == 0, c, jnp.where(q == 1, -s, jnp.where(q == 2, -c, s)))
    return sin, cos


def _xy(v):
    """The (x, y) components of a vec2 array: (2,), (N, 2) or batch-last (N, 2, S)."""
    axis = 0 if v.ndim == 1 else 1
    return jnp.take(v, 0, axis=axis), jnp.take(v, 1, axis=axis)


def _unit_turn(hx, hy, dx, dy, turn_limit):
    """The turn in [-1, 1] that aligns heading (hx, hy) with direction (dx, dy).

    turn_limit = omega_max * dt, the most heading one step can change."""
    dx = jnp.clip(dx, -_HUGE, _HUGE)
    dy = jnp.clip(dy, -_HUGE, _HUGE)
    # Scale d so its larger component is +-1: c and k are then O(1), and neither
    # overflows for huge d nor vanishes for tiny d.
    m = jnp.maximum(jnp.abs(dx), jnp.abs(dy))
    zero = m == 0
    m = jnp.where(zero, 1.0, m)
    dx = dx / m
    dy = dy / m
    c = hx * dy - hy * dx  # |d| sin(err)
    k = hx * dx + hy * dy  # |d| cos(err)
    denom = k * turn_limit
    ahead = (k > 0) & (denom > 0)
    proportional = jnp.clip(c / jnp.where(ahead, denom, 1.0), -1.0, 1.0)
    bang = jnp.where(c < 0, -1.0, 1.0)  # sign(c), sign(0) = +1
    return jnp.where(zero, 0.0, jnp.where(ahead, proportional, bang))


def _accel(desired_speed, speed, dt):
    gap = jnp.clip(desired_speed - speed, -_HUGE, _HUGE)
    ok = dt > 0
    return jnp.where(ok, jnp.clip(gap / jnp.where(ok, dt, 1.0), -1.0, 1.0), jnp.sign(gap))


def to_action(intent: Intent, pos, heading, speed, min_speed, max_speed, turn_rate, dt, direction=None):
    """The action (turn, accel), each in [-1, 1], that carries out `intent`.

    Shapes broadcast: intent.kind (N,) int32, intent.vec (N, 2), pos (N, 2),
    heading (N,), speed (N,); min_speed, max_speed, turn_rate, dt are scalars
    (or (N,)). Returns (turn (N,), accel (N,)), float32. A batch-last pool
    passes (N, S), (N, 2, S) and gets (N, S) back.

    SEEK  vec = a point: turn toward it, accelerate toward max_speed.
    MOVE  vec = a velocity: turn toward its direction, accelerate toward its
          magnitude (clipped into [min_speed, max_speed]).
    STEER vec = (turn, accel): passed through, clipped to [-1, 1].
    An unknown kind is treated as STEER. `direction`, if given, is the heading's
    unit vector (cos, sin) in pos's layout, saving two transcendentals."""
    kind = jnp.asarray(intent.kind, jnp.int32)
    vec = jnp.clip(jnp.asarray(intent.vec, jnp.float32), -_HUGE, _HUGE)
    pos = jnp.asarray(pos, jnp.float32)
    heading = jnp.asarray(heading, jnp.float32)
    speed = jnp.asarray(speed, jnp.float32)
    min_speed = jnp.asarray(min_speed, jnp.float32)
    max_speed = jnp.asarray(max_speed, jnp.float32)
    dt = jnp.asarray(dt, jnp.float32)
    turn_limit = jnp.asarray(turn_rate, jnp.float32) * dt

    seek = kind == SEEK
    move = kind == MOVE
    vx, vy = _xy(vec)
    px, py = _xy(pos)
    # Desired direction: toward the point (SEEK) or along the velocity (MOVE).
    dx = jnp.where(seek, vx - px, vx)  # may overflow to +-inf: _unit_turn clips it
    dy = jnp.where(seek, vy - py, vy)
    hx, hy = (jnp.cos(heading), jnp.sin(heading)) if direction is None else _xy(direction)
    turn = _unit_turn(hx, hy, dx, dy, turn_limit)

    # |vec| without overflow: scale by the larger component first.
    m = jnp.maximum(jnp.abs(vx), jnp.abs(vy))
    ms = jnp.where(m > 0, m, 1.0)
    magnitude = m * jnp.sqrt((vx / ms) ** 2 + (vy / ms) ** 2)
    wanted = jnp.where(seek, max_speed, jnp.maximum(jnp.minimum(magnitude, max_speed), min_speed))
    accel = _accel(wanted, speed, dt)

    steer = jnp.logical_not(seek | move)
    turn = jnp.where(steer, jnp.clip(vx, -1.0, 1.0), turn)
    accel = jnp.where(steer, jnp.clip(vy, -1.0, 1.0), accel)
    return turn.astype(jnp.float32), accel.astype(jnp.float32)


def apply_action(turn, accel, pos, heading, speed, min_speed, max_speed, turn_rate, dt):
    """The paper's motion dynamics for one step; returns (pos, heading, speed).
    (`advance` also returns the new heading's unit vector.)"""
    return advance(turn, accel, pos, heading, speed, min_speed, max_speed, turn_rate, dt)[:3]


def advance(turn, accel, pos, heading, speed, min_speed, max_speed, turn_rate, dt):
    """The paper's motion dynamics for one step; returns (pos, heading, speed,
    direction), direction = (cos, sin) of the new heading in pos's layout.

        theta' = theta + omega_max * turn * dt
        v'     = clip(v + accel * dt, v_min, v_max)
        x'     = x + v' cos(theta') dt,   y' = y + v' sin(theta') dt

    The position update uses the NEW speed and heading, as in the paper. The
    heading is kept wrapped into [-pi, pi) (cos and sin are unchanged; it keeps
    float32 precision over long episodes)."""
    turn = jnp.clip(turn, -1.0, 1.0)
    accel = jnp.clip(accel, -1.0, 1.0)
    theta = heading + turn_rate * turn * dt
    theta = jnp.mod(theta + jnp.pi, 2 * jnp.pi) - jnp.pi
    v = jnp.maximum(jnp.minimum(speed + accel * dt, max_speed), min_speed)
    direction = heading_vector(theta)
    return pos + direction * jnp.expand_dims(v * dt, min(1, theta.ndim)), theta, v, direction


def heading_vector(theta):
    """(cos, sin) of headings in pos's layout: () -> (2,), (N,) -> (N, 2), (N, S) -> (N, 2, S)."""
    sin, cos = sincos(theta)
    return jnp.stack([cos, sin], axis=min(1, jnp.ndim(theta)))


__all__ = ["SEEK", "MOVE", "STEER", "to_action", "apply_action", "advance", "heading_vector", "sincos"]
