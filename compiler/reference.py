"""The NumPy reference interpreter: walks a checked program eagerly, for one
agent at a time. It shares no code with the lowering; tests hold the compiled
JAX against it.

``run_program(cp, obs, ig, fg, key, ekey) -> (kind, vec)`` mirrors the compiled
function's signature; ``observe(view, i)`` builds the NumPy observation.
"""

from __future__ import annotations

import math

import numpy as np

from hdsl.compiler import refops
from hdsl.compiler.prelude import MOVE, SEEK, STEER, Agent, AgentSet, Me, Obs
from hdsl.dsl import ast as A
from hdsl.dsl.checker import CheckedProgram
from hdsl.dsl.ops import OPS
from hdsl.dsl.parser import deep_recursion
from hdsl.dsl.types import CONSTANTS, OBSERVATIONS, Each, T

f32 = np.float32


def observe(view, i: int) -> Obs:
    """The observation of agent i, from a TeamView of NumPy (or JAX) arrays."""
    v = {k: np.asarray(x) for k, x in view._asdict().items()}
    n, m = v["pos"].shape[0], v["foe_pos"].shape[0]
    me = Me(v["pos"][i], v["vel"][i], v["heading"][i], v["speed"][i], v["alive"][i], np.int32(i),
            f32(v["max_speed"]), f32(v["min_speed"]), f32(v["turn_rate"]), v["spawn_pos"][i],
            v["spawn_heading"][i], v["squad"][i], v["slot"][i], v["squad_size"][i])
    foes = AgentSet(v["foe_pos"], v["foe_vel"], v["foe_heading"], v["foe_speed"], v["foe_alive"].astype(bool),
                    np.arange(m, dtype=np.int32), np.full(m, v["foe_max_speed"], np.float32))
    team = AgentSet(v["pos"], v["vel"], v["heading"], v["speed"], v["alive"].astype(bool),
                    np.arange(n, dtype=np.int32), np.full(n, v["max_speed"], np.float32))
    allocated = foes._replace(alive=foes.alive & (v["foe_group"] == v["squad"][i]))
    mates = team._replace(alive=team.alive & (v["squad"] == v["squad"][i]) & (np.arange(n) != i))
    return Obs(me, v["target"], foes, allocated, mates, team, f32(v["t"]), f32(v["dt"]))


class _Interp:
    def __init__(self, cp: CheckedProgram, obs: Obs, key, ekey):
        self.cp = cp
        self.obs = obs
        self.key = key
        self.ekey = ekey
        self.env: dict[str, object] = {}
        self.it: list[Agent] = []
        self.in_draw = False

    def run(self, ig, fg):
        ni = nf = 0
        for d in self.cp.program.decls:
            if isinstance(d, A.Param):
                if d.type == "int":
                    lo, hi = int(d.lo.value), int(d.hi.value)
                    self.env[d.name] = np.int32(lo + abs(int(ig[ni])) % (hi - lo + 1))
                    ni += 1
                else:
                    u = min(max(float(fg[nf]), 0.0), 1.0)
                    # as compiled: _param_float(gene, lo, hi) with Python-float bounds, so hi - lo is rounded once
                    self.env[d.name] = f32(f32(d.lo.value) + f32(float(d.hi.value) - float(d.lo.value)) * f32(u))
                    nf += 1
            elif isinstance(d, A.Draw):
                self.in_draw = True
                self.env[d.name] = self.eval(d.expr)
                self.in_draw = False
            else:
                self.env[d.name] = self.eval(d.expr)
        out = self.cp.program.output
        if isinstance(out, A.Seek):
            return _finish(SEEK, self.eval(out.point))
        if isinstance(out, A.Move):
            return _finish(MOVE, self.eval(out.velocity))
        turn, accel = self.eval(out.turn), self.eval(out.accel)
        return _finish(STEER, np.clip(np.nan_to_num(np.array([turn, accel], np.float32)), -1, 1))

    def eval(self, e):
        with np.errstate(all="ignore"):
            return self._eval(e)

    def _eval(self, e):
        if isinstance(e, A.Num):
            return np.int32(e.value) if e.is_int else f32(e.value)
        if isinstance(e, A.Bool):
            return np.bool_(e.value)
        if isinstance(e, A.Name):
            if e.id == "it":
                return self.it[-1]
            if e.id in self.env:
                return self.env[e.id]
            if e.id in CONSTANTS:
                return f32(CONSTANTS[e.id][1])
            return getattr(self.obs, OBSERVATIONS[self.cp.kind][e.id][1])
        if isinstance(e, A.Field):
            obj = self.eval(e.obj)
            if self.cp.type_of(e.obj) == T.VEC2:
                return f32(obj[0 if e.name == "x" else 1])
            return getattr(obj, e.name)
        if isinstance(e, A.Unary):
            x = self.eval(e.operand)
            return np.logical_not(x) if e.op is A.UnOp.NOT else -x
        if isinstance(e, A.Binary):
            return self.binary(e)
        if isinstance(e, A.If):
            c, a, b = self.eval(e.cond), self.eval(e.then), self.eval(e.else_)  # both sides, as compiled
            if self.cp.type_of(e) == T.AGENT:  # self in one branch: compare as plain agents
                a, b = (Agent(*x[:len(Agent._fields)]) if isinstance(x, Me) else x for x in (a, b))
            if isinstance(a, AgentSet) and len(a.alive) != len(b.alive):  # pad with non-members
                k = max(len(a.alive), len(b.alive))
                a, b = (AgentSet(*[np.concatenate([x, np.zeros((k - len(x),) + x.shape[1:], x.dtype)]) for x in s]) for s in (a, b))
            if isinstance(a, tuple):
                return type(a)(*[np.where(c, x, y) for x, y in zip(a, b)])
            result = a if bool(c) else b
            if self.cp.type_of(e) == T.FLOAT:
                return f32(result)
            return result
        if isinstance(e, A.Call):
            return self.call(e)
        raise TypeError(e)

    def binary(self, e: A.Binary):
        a, b = self.eval(e.left), self.eval(e.right)
        op = e.op
        if op is A.BinOp.AND:
            return np.logical_and(a, b)
        if op is A.BinOp.OR:
            return np.logical_or(a, b)
        if op is A.BinOp.DIV:
            return refops.div(a, b)
        if op is A.BinOp.MOD:
            return refops.mod(a, b)
        if self.cp.type_of(e) == T.FLOAT or self.cp.type_of(e) == T.VEC2:
            a = np.asarray(a, np.float32) if np.asarray(a).dtype.kind != "b" else a
            b = np.asarray(b, np.float32) if np.asarray(b).dtype.kind != "b" else b
        if op in (A.BinOp.LT, A.BinOp.LE, A.BinOp.GT, A.BinOp.GE, A.BinOp.EQ, A.BinOp.NE):
            if np.asarray(a).dtype.kind == "f" or np.asarray(b).dtype.kind == "f":
                a, b = f32(a), f32(b)
        fn = {
            A.BinOp.ADD: np.add, A.BinOp.SUB: np.subtract, A.BinOp.MUL: np.multiply,
            A.BinOp.LT: np.less, A.BinOp.LE: np.less_equal, A.BinOp.GT: np.greater,
            A.BinOp.GE: np.greater_equal, A.BinOp.EQ: np.equal, A.BinOp.NE: np.not_equal,
        }[op]
        out = fn(a, b)
        if isinstance(out, np.ndarray) and out.dtype == np.float64:
            out = out.astype(np.float32)
        return out

    def call(self, e: A.Call):
        op = OPS[e.func]
        sig = self.cp.sigs[id(e)]
        fn = refops.lookup(op.ref)
        args = []
        the_set = None
        for i, (a, want) in enumerate(zip(e.args, sig.args)):
            if isinstance(want, Each):
                vals = []
                for j in range(len(the_set.alive)):
                    self.it.append(Agent(the_set.pos[j], the_set.vel[j], the_set.heading[j], the_set.speed[j],
                                         the_set.alive[j], the_set.index[j], the_set.max_speed[j]))
                    vals.append(self.eval(a))
                    self.it.pop()
                if not vals:
                    shape = (0, 2) if want.of == T.VEC2 else (0,)
                    args.append(np.zeros(shape, np.float32 if want.of != T.BOOL else bool))
                else:
                    args.append(np.asarray(vals))
            else:
                v = self.eval(a)
                if i == 0 and want == T.SET:
                    the_set = v
                if want == T.FLOAT and not isinstance(v, tuple):
                    v = f32(v)
                args.append(v)
        if op.name in ("nearest", "argmin", "argmax", "rank"):
            args.append(self.obs.target)
        if op.random:
            key = self.ekey if self.in_draw else self.key
            return fn(key, self.cp.sites[id(e)], *args)
        return fn(*args)


def _finish(kind: int, v):
    v = np.asarray(v, np.float32)
    v = np.clip(np.nan_to_num(v, nan=0.0, posinf=1e6, neginf=-1e6), -1e6, 1e6).astype(np.float32)
    return kind, v


def run_program(cp: CheckedProgram, obs: Obs, ig, fg, key, ekey):
    """Evaluate one program for one agent: (kind, vec), as the compiled function returns."""
    with deep_recursion():
        return _Interp(cp, obs, key, ekey).run(np.asarray(ig), np.asarray(fg))


def run_table(programs, view, hid, ig, fg, key, ekey):
    """Every agent's intent, agent by agent, with the same key streams as the compiled dispatch."""
    import jax

    kinds, vecs = [], []
    for i in range(np.asarray(view.pos).shape[0]):
        k = jax.random.fold_in(key, i)
        ek = jax.random.fold_in(ekey, i)
        kind, vec = run_program(programs[int(hid[i])], observe(view, i), ig[i], fg[i], k, ek)
        kinds.append(kind)
        vecs.append(vec)
    return np.array(kinds, np.int32), np.stack(vecs)


del math
