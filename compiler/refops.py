"""NumPy reference implementations of every builtin, one per op-table entry
(named by ``Op.ref``). Written independently of the JAX prelude: this is the
oracle the compiled code is tested against. float32 throughout, like the
compiled code. Agents and sets use the prelude's NamedTuples holding NumPy values.
"""

from __future__ import annotations

import math

import numpy as np

from hdsl.compiler.prelude import Agent, AgentSet

f32 = np.float32
BIG = f32(1e30)


def _f(x):
    return np.asarray(x, dtype=np.float32)


def _fin(x):
    return np.nan_to_num(_f(x), nan=0.0, posinf=BIG, neginf=-BIG)


def div(a, b):
    a, b = _f(a), _f(b)
    with np.errstate(all="ignore"):
        return _fin(np.where(b != 0, a / np.where(b != 0, b, f32(1)), f32(0)))


def vdiv(v, b):
    return div(_f(v), _f(b))


def mod(a, b):
    a, b = np.asarray(a), np.asarray(b)
    if a.dtype.kind == "i" and b.dtype.kind == "i":
        return np.int32(0) if b == 0 else np.int32(np.mod(a, b))
    a, b = _f(a), _f(b)
    with np.errstate(all="ignore"):
        return f32(0) if b == 0 else _f(np.mod(a, b))


sin = lambda x: _f(np.sin(_f(x)))  # noqa: E731
cos = lambda x: _f(np.cos(_f(x)))  # noqa: E731


def atan2(y, x):
    y, x = _f(y), _f(x)
    return f32(0) if (x == 0 and y == 0) else _f(np.arctan2(y, x))


def sqrt(x):
    return _f(np.sqrt(max(_f(x), f32(0))))


def exp(x):
    return _f(np.exp(min(_f(x), f32(60))))


def log(x):
    return _f(np.log(max(_f(x), f32(1e-30))))


def abs_(x):
    return np.abs(x)


def sign(x):
    return np.sign(x)


def _int(x):
    return np.int32(np.clip(x, -(2**31), 2**31 - 1))


def floor(x):
    return _int(np.floor(_f(x)))


def ceil(x):
    return _int(np.ceil(_f(x)))


def round_(x):
    return _int(np.round(_f(x)))


def float_(x):
    return _f(x)


def min_(a, b):
    return np.minimum(a, b)


def max_(a, b):
    return np.maximum(a, b)


def clip(x, lo, hi):
    return np.maximum(np.minimum(x, hi), lo)


def wrap_angle(a):
    return _f(np.mod(_f(a) + f32(math.pi), f32(2 * math.pi)) - f32(math.pi))


def lerp(a, b, t):
    return _f(_f(a) + (_f(b) - _f(a)) * _f(t))


def vec(x, y):
    return np.array([x, y], dtype=np.float32)


def norm(v):
    v = _f(v)
    with np.errstate(all="ignore"):
        return _f(np.sqrt(v[0] * v[0] + v[1] * v[1]))


def unit(v):
    n = norm(v)
    return _f(v) / n if n > 0 else np.zeros(2, np.float32)


def dot(a, b):
    a, b = _f(a), _f(b)
    with np.errstate(all="ignore"):
        return _f(a[0] * b[0] + a[1] * b[1])


def cross(a, b):
    a, b = _f(a), _f(b)
    with np.errstate(all="ignore"):
        return _f(a[0] * b[1] - a[1] * b[0])


def dist(a, b):
    return norm(_f(a) - _f(b))


def angle_of(v):
    v = _f(v)
    return atan2(v[1], v[0])


def from_angle(a):
    return np.array([np.cos(_f(a)), np.sin(_f(a))], np.float32)


def rotate(v, a):
    v = _f(v)
    c, s = np.cos(_f(a)), np.sin(_f(a))
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]], np.float32)


def perp(v):
    v = _f(v)
    return np.array([-v[1], v[0]], np.float32)


def limit(v, m):
    n = norm(v)
    m = max(_f(m), f32(0))
    return unit(v) * m if n > m else _f(v)


def null_agent(target) -> Agent:
    z = f32(0)
    return Agent(_f(target), np.zeros(2, np.float32), z, z, np.bool_(False), np.int32(-1), z)


def _member(s: AgentSet, j: int) -> Agent:
    return Agent(s.pos[j], s.vel[j], s.heading[j], s.speed[j], s.alive[j], s.index[j], s.max_speed[j])


def members(s: AgentSet) -> list[int]:
    return [j for j in range(len(s.alive)) if s.alive[j]]


def argmin(s, key, target):
    idx = members(s)
    if not idx:
        return null_agent(target)
    best = min(idx, key=lambda j: (float(key[j]), j))
    return _member(s, best)


def argmax(s, key, target):
    idx = members(s)
    if not idx:
        return null_agent(target)
    best = min(idx, key=lambda j: (-float(key[j]), j))
    return _member(s, best)


def nearest(s, p, target):
    d = _f(s.pos) - _f(p)
    return argmin(s, d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1], target)


def rank(s, k, key, target):
    idx = sorted(members(s), key=lambda j: (float(key[j]), j))
    if not idx:
        return null_agent(target)
    return _member(s, idx[int(np.clip(k, 0, len(idx) - 1))])


def count(s):
    return np.int32(len(members(s)))


def filter_(s, keep):
    return s._replace(alive=np.logical_and(s.alive, keep))


def any_(s, pred):
    return np.bool_(any(bool(pred[j]) for j in members(s)))


def all_(s, pred):
    return np.bool_(all(bool(pred[j]) for j in members(s)))


def sum_(s, vals):
    vals = _f(vals)
    total = np.zeros(vals.shape[1:], np.float32)
    for j in members(s):
        total = total + vals[j]
    return _fin(total)


def mean(s, vals):
    idx = members(s)
    total = sum_(s, vals)
    return total / f32(len(idx)) if idx else np.zeros_like(total)


def min_of(s, vals):
    idx = members(s)
    return _f(min(_f(vals[j]) for j in idx)) if idx else f32(0)


def max_of(s, vals):
    idx = members(s)
    return _f(max(_f(vals[j]) for j in idx)) if idx else f32(0)


def exists(a):
    return np.bool_(a.alive)


def intercept(p, r):
    d = _f(r.pos) - _f(p.pos)
    v = _f(r.vel)
    s = _f(p.max_speed)
    a = dot(v, v) - s * s
    b = f32(2) * dot(d, v)
    c = dot(d, d)
    t = None
    if abs(a) < 1e-9:
        tl = div(-c, b)
        if tl > 0:
            t = tl
    else:
        disc = b * b - f32(4) * a * c
        if disc >= 0:
            sq = _f(np.sqrt(disc))
            roots = [(-b - sq) / (f32(2) * a), (-b + sq) / (f32(2) * a)]
            pos = [x for x in roots if x > 0]
            if pos:
                t = min(pos)
    if t is None:
        t = norm(d) / max(s, f32(1e-6))
    return _fin(_f(r.pos) + v * _f(t))


def uniform(key, site, lo, hi):
    import jax  # the PRNG's definition is jax's; the oracle must draw the same numbers

    u = float(jax.random.uniform(jax.random.fold_in(key, site), (), "float32"))
    return _f(lo + (hi - lo) * f32(u))


# op-table names that clash with Python builtins
TABLE = {name: fn for name, fn in dict(globals()).items() if callable(fn) and not name.startswith("_")}
for _alias in ("abs", "round", "float", "min", "max", "filter", "any", "all", "sum"):
    TABLE[_alias] = globals()[_alias + "_"]


def lookup(name: str):
    return TABLE[name]
