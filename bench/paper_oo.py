"""A hand-written, paper-style object-oriented simulator: benchmark (a) `oo`.

This is the engagement of docs/simulator.md written the way a careful
researcher writes such a simulator by hand, as the paper's code was: a drone
class that owns its state, an abstract heuristic base class
(`BlueHeuristicAbstract`) with one subclass per heuristic, each with a
`get_action(agent, obs)` method called once per living agent per step, and a
loop over steps, one episode at a time. Plain Python (floats and the `math`
module, which is faster than NumPy on scalars) with NumPy only for the launch
draws. No interpreter, no DSL, no JAX: each of the 11 shipped heuristics
(heuristics/*.hdsl) and the sinusoid attacker is transcribed by hand.

The model is the one runtime/sim.py implements: the dot/cross controller
(SEEK / MOVE), the paper's dynamics (new heading and speed, then the position
with them), simultaneous symmetric blue-red collisions then target strikes
(`collision_order = "intercept_first"`, the default; a blue-red contact at the
end of the step, or with `collision_test = "swept"` at the pair's closest
approach during it), termination by priority
TARGET_HIT > REDS_DESTROYED > BLUES_DESTROYED > TIMEOUT, and the allocation
rule (reds sorted by bearing, cut into runs of the group sizes).

Numbers are Python floats (float64), where the compiled simulator uses
float32 and polynomial sin/cos/atan2 (errors < 3e-7): decisions agree step by
step from the same launch until rounding differences grow (the chaotic part
is a collision decided by a hair, or a tie in a rank or an argmin);
tests/reference/test_paper_oo.py holds the two to the same decisions over the
first steps and says how far they agree.

    python bench/paper_oo.py --scenario 10x15 --seconds 5     # agent-steps/s as JSON
"""

from __future__ import annotations

import argparse
import json
import math
import time
from dataclasses import dataclass

import numpy as np

TWO_PI = 2.0 * math.pi
SEEK, MOVE, STEER = 0, 1, 2  # intent kinds, as compiler.prelude
RUNNING, REDS_DESTROYED, TARGET_HIT, BLUES_DESTROYED, TIMEOUT = 0, 1, 2, 3, 4


def wrap(a: float) -> float:
    """An angle into [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


def unit(x: float, y: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    return (x / n, y / n) if n > 0 else (0.0, 0.0)


def div(a: float, b: float) -> float:
    return a / b if b != 0 else 0.0


# ---------------------------------------------------------------- agents


class Drone:
    """One agent: state, spawn pose, sub-team, limits."""

    __slots__ = ("index", "x", "y", "heading", "speed", "alive", "spawn_x", "spawn_y", "spawn_heading", "squad",
                 "slot", "squad_size", "min_speed", "max_speed", "turn_rate", "heuristic", "vx", "vy")

    def __init__(self, index, x, y, heading, speed, alive, squad, slot, squad_size, min_speed, max_speed, turn_rate):
        self.index = index
        self.x, self.y = float(x), float(y)
        self.heading, self.speed, self.alive = float(heading), float(speed), bool(alive)
        self.spawn_x, self.spawn_y, self.spawn_heading = self.x, self.y, self.heading
        self.squad, self.slot, self.squad_size = int(squad), int(slot), int(squad_size)
        self.min_speed, self.max_speed, self.turn_rate = float(min_speed), float(max_speed), float(turn_rate)
        self.heuristic = None
        self.update_velocity()

    def update_velocity(self):
        self.vx = self.speed * math.cos(self.heading)
        self.vy = self.speed * math.sin(self.heading)


@dataclass
class Observation:
    """What every agent sees this step (full observability, pre-move state)."""

    t: float  # seconds
    target: tuple[float, float]
    blues: list
    reds: list

    def allocated(self, agent: Drone) -> list:
        """The living reds allocated to the agent's sub-team."""
        return [r for r in self.reds if r.alive and r.squad == agent.squad]


def nearest_to(drones, x, y):
    """The first member nearest (x, y), or None."""
    best, best_d = None, math.inf
    for d in drones:
        dd = (d.x - x) ** 2 + (d.y - y) ** 2
        if dd < best_d:
            best, best_d = d, dd
    return best


def argmin(drones, key):
    best, best_k = None, math.inf
    for d in drones:
        k = key(d)
        if k < best_k:
            best, best_k = d, k
    return best


def ranked(drones, k, key):
    """The k-th member by ascending key, ties by index, k clipped to the members; None if empty."""
    if not drones:
        return None
    order = sorted(drones, key=lambda d: (key(d), d.index))
    return order[min(max(k, 0), len(order) - 1)]


def int_param(gene, lo, hi):
    return lo + abs(int(gene)) % (hi - lo + 1)


def float_param(gene, lo, hi):
    return lo + (hi - lo) * min(max(float(gene), 0.0), 1.0)


# ---------------------------------------------------------------- heuristics


class BlueHeuristicAbstract:
    """A defender's heuristic. Constructed once per agent per episode with its
    genes (int genes and float genes fill the declared params in order) and a
    random source for launch-time draws; get_action(agent, obs) -> (kind, (x, y))."""

    INT_PARAMS: tuple = ()  # (name, lo, hi) in slot order
    FLOAT_PARAMS: tuple = ()

    def __init__(self, igenes=(), fgenes=(), rng=None):
        for j, (name, lo, hi) in enumerate(self.INT_PARAMS):
            setattr(self, name, int_param(igenes[j], lo, hi))
        for j, (name, lo, hi) in enumerate(self.FLOAT_PARAMS):
            setattr(self, name, float_param(fgenes[j], lo, hi))
        self.draw(rng)

    def draw(self, rng):
        """Launch-time draws (most heuristics have none)."""

    def get_action(self, agent: Drone, obs: Observation):
        raise NotImplementedError


class Straight(BlueHeuristicAbstract):
    FLOAT_PARAMS = (("bend", -3.14159, 3.14159),)

    def get_action(self, agent, obs):
        a = agent.spawn_heading + self.bend
        return MOVE, (math.cos(a) * agent.max_speed, math.sin(a) * agent.max_speed)


class Chase(BlueHeuristicAbstract):
    INT_PARAMS = (("pick", 0, 4),)

    def get_action(self, agent, obs):
        q = ranked(obs.allocated(agent), self.pick, lambda r: math.hypot(agent.x - r.x, agent.y - r.y))
        return SEEK, ((q.x, q.y) if q else obs.target)


def orbit(agent, obs, radius, clockwise):
    """The velocity that keeps agent on a circle of `radius` about the target."""
    rx, ry = agent.x - obs.target[0], agent.y - obs.target[1]
    ux, uy = unit(rx, ry)
    sense = -1.0 if clockwise else 1.0
    tx, ty = -uy * sense, ux * sense
    corr = min(max((radius - math.hypot(rx, ry)) * 5.0, -1.0), 1.0)
    vx, vy = unit(tx + ux * corr, ty + uy * corr)
    return MOVE, (vx * agent.max_speed, vy * agent.max_speed)


class Circle(BlueHeuristicAbstract):
    INT_PARAMS = (("direction", 0, 1),)
    FLOAT_PARAMS = (("spread", 0.0, 0.25),)

    def draw(self, rng):
        self.radius = 0.35 + rng.uniform(-1.0, 1.0) * self.spread

    def get_action(self, agent, obs):
        return orbit(agent, obs, self.radius, self.direction != 0)


class PredictiveInterception(BlueHeuristicAbstract):
    INT_PARAMS = (("pick", 0, 4),)
    FLOAT_PARAMS = (("lead", 0.0, 2.0),)

    def get_action(self, agent, obs):
        q = ranked(obs.allocated(agent), self.pick, lambda r: math.hypot(agent.x - r.x, agent.y - r.y))
        if q is None:
            qx, qy, qvx, qvy = obs.target[0], obs.target[1], 0.0, 0.0
        else:
            qx, qy, qvx, qvy = q.x, q.y, q.vx, q.vy
        eta = math.hypot(agent.x - qx, agent.y - qy) / max(agent.max_speed, 1e-6)
        return SEEK, (qx + qvx * eta * self.lead, qy + qvy * eta * self.lead)


class RotationPatrol(BlueHeuristicAbstract):
    FLOAT_PARAMS = (("size", 0.1, 0.6), ("orientation", 0.0, 3.14159), ("phase", 0.0, 6.28318))

    def get_action(self, agent, obs):
        rate = 0.6 * agent.max_speed / self.size
        s = rate * obs.t + self.phase + 0.4
        lx, ly = math.sin(s) * self.size, math.sin(s) * math.cos(s) * self.size
        c, n = math.cos(self.orientation), math.sin(self.orientation)
        return SEEK, (obs.target[0] + c * lx - n * ly, obs.target[1] + n * lx + c * ly)


def in_sector(r, obs, middle, half, inclusive):
    off = abs(wrap(math.atan2(r.y - obs.target[1], r.x - obs.target[0]) - middle))
    return off <= half if inclusive else off < half


class ZoneDefense(BlueHeuristicAbstract):
    INT_PARAMS = (("zones", 2, 8), ("offset", 0, 7))
    FLOAT_PARAMS = (("radius", 0.2, 0.7),)

    def get_action(self, agent, obs):
        width = TWO_PI / self.zones
        zone = (agent.slot + self.offset) % self.zones
        middle = (zone + 0.5) * width
        tx, ty = obs.target
        inside = [r for r in obs.allocated(agent) if in_sector(r, obs, middle, width / 2.0, False)]
        threat = argmin(inside, lambda r: math.hypot(r.x - tx, r.y - ty))
        if threat is not None:
            return SEEK, (threat.x, threat.y)
        sweep = middle + math.sin(0.8 * obs.t) * width * 0.4
        return SEEK, (tx + math.cos(sweep) * self.radius, ty + math.sin(sweep) * self.radius)


class DefensivePerimeter(BlueHeuristicAbstract):
    INT_PARAMS = (("sides", 0, 6),)
    FLOAT_PARAMS = (("radius", 0.15, 0.7), ("breach", 0.0, 0.5))

    def get_action(self, agent, obs):
        tx, ty = obs.target
        n = max(self.sides, 3)
        a = TWO_PI * agent.slot / max(agent.squad_size, 1) + 0.3 * obs.t
        seg = TWO_PI / n
        if self.sides < 3:
            r = self.radius
        else:
            r = div(self.radius * math.cos(math.pi / n), math.cos(a % seg - seg / 2.0))
        reach = self.radius + self.breach
        breached = [f for f in obs.reds if f.alive and math.hypot(f.x - tx, f.y - ty) < reach]
        foe = nearest_to(breached, agent.x, agent.y)
        if foe is not None:
            return SEEK, (foe.x, foe.y)
        return SEEK, (tx + math.cos(a) * r, ty + math.sin(a) * r)


class DynamicPositioning(BlueHeuristicAbstract):
    FLOAT_PARAMS = (("depth", 0.1, 0.9), ("engage", 0.05, 0.5))

    def get_action(self, agent, obs):
        tx, ty = obs.target
        mine = obs.allocated(agent)
        wx = wy = w = 0.0
        for r in mine:
            d = max(math.hypot(r.x - tx, r.y - ty), 0.05)
            wx += r.x / d
            wy += r.y / d
            w += 1.0 / d
        cx, cy = (wx / w, wy / w) if w > 0.0 else (tx, ty)
        post = (tx + (cx - tx) * self.depth, ty + (cy - ty) * self.depth)
        foe = nearest_to(mine, agent.x, agent.y)
        if foe is not None and math.hypot(foe.x - agent.x, foe.y - agent.y) < self.engage:
            return SEEK, (foe.x, foe.y)
        return SEEK, post


def intercept_point(agent, q):
    """Where the agent, flying straight at its top speed, meets q if q keeps its velocity
    (the smallest t > 0 of |q.pos + q.vel t - agent.pos| = s t), else a lead by the time
    to q's current position."""
    dx, dy, vx, vy, s = q[0] - agent.x, q[1] - agent.y, q[2], q[3], agent.max_speed
    a = vx * vx + vy * vy - s * s
    b = 2.0 * (dx * vx + dy * vy)
    c = dx * dx + dy * dy
    t = math.inf
    if abs(a) < 1e-9:
        tl = div(-c, b)
        if tl > 0:
            t = tl
    else:
        disc = b * b - 4.0 * a * c
        if disc >= 0:
            sq = math.sqrt(disc)
            for root in ((-b - sq) / (2.0 * a), (-b + sq) / (2.0 * a)):
                if 0 < root < t:
                    t = root
    if t == math.inf:
        t = math.hypot(dx, dy) / max(s, 1e-6)
    return q[0] + vx * t, q[1] + vy * t


class ThreatLevelAssessment(BlueHeuristicAbstract):
    INT_PARAMS = (("pick", 0, 4),)
    FLOAT_PARAMS = (("horizon", 0.0, 3.0),)

    def get_action(self, agent, obs):
        tx, ty = obs.target

        def threat(r):
            ux, uy = unit(tx - r.x, ty - r.y)
            return math.hypot(r.x - tx, r.y - ty) - self.horizon * (r.vx * ux + r.vy * uy)

        q = ranked(obs.allocated(agent), self.pick, threat)
        return SEEK, intercept_point(agent, (q.x, q.y, q.vx, q.vy) if q else (tx, ty, 0.0, 0.0))


class AdaptivePatrolRadius(BlueHeuristicAbstract):
    INT_PARAMS = (("direction", 0, 1),)
    FLOAT_PARAMS = (("margin", 0.0, 0.4), ("min_radius", 0.05, 0.4))

    def get_action(self, agent, obs):
        tx, ty = obs.target
        mine = obs.allocated(agent)
        if mine:
            closest = min(math.hypot(r.x - tx, r.y - ty) for r in mine)
            radius = max(closest - self.margin, self.min_radius)
        else:
            radius = self.min_radius
        return orbit(agent, obs, radius, self.direction != 0)


class ThreatWeightedPositioning(BlueHeuristicAbstract):
    INT_PARAMS = (("zones", 2, 8), ("zone", 0, 7))
    FLOAT_PARAMS = (("weight", 0.0, 1.0), ("radius", 0.2, 0.8))

    def get_action(self, agent, obs):
        tx, ty = obs.target
        width = TWO_PI / self.zones
        middle = ((self.zone + agent.slot) % self.zones + 0.5) * width
        cx, cy = tx + math.cos(middle) * self.radius, ty + math.sin(middle) * self.radius
        mine = [r for r in obs.allocated(agent) if in_sector(r, obs, middle, width / 2.0, True)]
        threat = argmin(mine, lambda r: math.hypot(r.x - tx, r.y - ty))
        if threat is None:
            return SEEK, (cx, cy)
        return SEEK, (cx + (threat.x - cx) * self.weight, cy + (threat.y - cy) * self.weight)


class Sinusoid:
    """The paper's attacker: toward the target along a tapering sinusoid about the launch line."""

    def __init__(self, rng):
        self.amp = rng.uniform(-0.2, 0.2)
        self.waves = rng.uniform(1.0, 4.0)
        self.ready = False

    def get_action(self, agent, obs):
        tx, ty = obs.target
        if not self.ready:  # spawn-time values, once
            hx, hy = agent.spawn_x - tx, agent.spawn_y - ty
            self.span = max(math.hypot(hx, hy), 0.001)
            self.ax, self.ay = unit(hx, hy)
            self.ready = True
        ahead = max((agent.x - tx) * self.ax + (agent.y - ty) * self.ay - 0.05, 0.0)
        taper = min(ahead / 0.2, 1.0)
        wave = self.amp * math.sin(TWO_PI * self.waves * ahead / self.span) * taper
        aim_x = tx + self.ax * ahead - self.ay * wave
        aim_y = ty + self.ay * ahead + self.ax * wave
        ux, uy = unit(aim_x - agent.x, aim_y - agent.y)
        return MOVE, (ux * agent.speed, uy * agent.speed)


# the table order of heuristics/__init__.py (PAPER_ORDER), checked by the differential test
HEURISTICS = {
    "straight": Straight, "chase": Chase, "circle": Circle, "predictive_interception": PredictiveInterception,
    "rotation_patrol": RotationPatrol, "zone_defense": ZoneDefense, "defensive_perimeter": DefensivePerimeter,
    "dynamic_positioning": DynamicPositioning, "threat_level_assessment": ThreatLevelAssessment,
    "adaptive_patrol_radius": AdaptivePatrolRadius, "threat_weighted_positioning": ThreatWeightedPositioning,
}


# ---------------------------------------------------------------- controller and dynamics


def control(agent: Drone, kind, vec, dt):
    """(turn, accel) in [-1, 1]^2: turn toward the goal by the dot/cross rule, accelerate toward the wanted speed."""
    if kind not in (SEEK, MOVE):
        return min(max(vec[0], -1.0), 1.0), min(max(vec[1], -1.0), 1.0)
    if kind == SEEK:
        dx, dy, wanted = vec[0] - agent.x, vec[1] - agent.y, agent.max_speed
    else:
        dx, dy = vec
        wanted = min(max(math.hypot(dx, dy), agent.min_speed), agent.max_speed)
    m = max(abs(dx), abs(dy))
    if m == 0:
        turn = 0.0
    else:
        dx, dy = dx / m, dy / m
        hx, hy = math.cos(agent.heading), math.sin(agent.heading)
        c = hx * dy - hy * dx
        k = hx * dx + hy * dy
        if k > 0:
            turn = min(max(c / (k * agent.turn_rate * dt), -1.0), 1.0)
        else:
            turn = -1.0 if c < 0 else 1.0
    accel = min(max((wanted - agent.speed) / dt, -1.0), 1.0)
    return turn, accel


def move(agent: Drone, turn, accel, dt):
    """The paper's dynamics: new heading and speed, then the position with them."""
    agent.heading = wrap(agent.heading + agent.turn_rate * turn * dt)
    agent.speed = min(max(agent.speed + accel * dt, agent.min_speed), agent.max_speed)
    agent.update_velocity()
    agent.x += agent.vx * dt
    agent.y += agent.vy * dt


# ---------------------------------------------------------------- launch


class FixedUniforms:
    """A random source that replays given U[0, 1) values (a test feeds the JAX launch's draws)."""

    def __init__(self, values):
        self.values = list(values)

    def uniform(self, lo, hi):
        return lo + (hi - lo) * float(self.values.pop(0))


@dataclass
class Launch:
    """Everything random or chromosome-given at launch, one episode."""

    red_xy: np.ndarray  # (R, 2)
    red_heading: np.ndarray
    red_speed: np.ndarray
    red_alive: np.ndarray
    red_group: np.ndarray
    red_slot: np.ndarray
    red_size: np.ndarray
    blue_xy: np.ndarray  # (N, 2)
    blue_heading: np.ndarray
    blue_alive: np.ndarray
    squad: np.ndarray
    blue_slot: np.ndarray
    blue_size: np.ndarray
    hid: np.ndarray
    igenes: np.ndarray
    fgenes: np.ndarray
    red_rngs: list  # a random source per red (its draws)
    blue_rngs: list


def allocate(bearing, group_sizes):
    """(group, slot, size) per red: reds by bearing (ties by index), runs of group_sizes in squad order."""
    order = sorted(range(len(bearing)), key=lambda j: (bearing[j], j))
    group = np.zeros(len(bearing), np.int64)
    slot = np.zeros(len(bearing), np.int64)
    sizes = [max(int(s), 0) for s in group_sizes]
    g, used = 0, 0
    for j in order:
        while g < len(sizes) - 1 and used >= sizes[g]:
            g, used = g + 1, 0
        group[j], slot[j] = g, used
        used += 1
    size = np.array([np.sum(group == x) for x in group])
    return group, slot, size


def squad_slots(squad):
    slot = np.array([int(np.sum(squad[:i] == squad[i])) for i in range(len(squad))])
    size = np.array([int(np.sum(squad == s)) for s in squad])
    return slot, size


def random_launch(rng: np.random.Generator, chromosome, config) -> Launch:
    """A launch drawn with NumPy: the distributions of runtime/sim.py's reset."""
    c = {k: np.asarray(getattr(chromosome, k)) for k in ("hid", "warehouse", "igenes", "fgenes", "squad", "group_sizes")}
    n_reds = int(chromosome.n_reds)
    tx, ty = config.target
    bearing = rng.uniform(0.0, TWO_PI, n_reds)
    lo, hi = config.red_spawn_radius
    radius = rng.uniform(lo, hi, n_reds)
    if config.red_ring_reds is not None:  # the ring widens as sqrt(present / red_ring_reds) beyond that many reds
        n_present = float(np.sum(np.maximum(c["group_sizes"], 0)))
        radius = radius * math.sqrt(max(n_present / config.red_ring_reds, 1.0))
    red_xy = np.stack([tx + radius * np.cos(bearing), ty + radius * np.sin(bearing)], axis=1)
    present = np.arange(n_reds) < np.sum(np.maximum(c["group_sizes"], 0))
    group, slot, size = allocate(np.where(present, bearing, 4 * math.pi).tolist(), c["group_sizes"])
    houses = np.asarray(config.warehouses, float)
    slot_b, size_b = squad_slots(c["squad"])
    return Launch(
        red_xy=red_xy, red_heading=np.array([wrap(b + math.pi) for b in bearing]),
        red_speed=rng.uniform(config.red_min_speed, config.red_max_speed, n_reds), red_alive=present,
        red_group=group, red_slot=slot, red_size=size,
        blue_xy=houses[np.mod(c["warehouse"], len(houses))], blue_heading=np.array([wrap(h) for h in
                                                                                    rng.uniform(0, TWO_PI, len(c["hid"]))]),
        blue_alive=c["squad"] >= 0, squad=c["squad"], blue_slot=slot_b, blue_size=size_b,
        hid=c["hid"], igenes=c["igenes"], fgenes=c["fgenes"], red_rngs=[rng] * n_reds, blue_rngs=[rng] * len(c["hid"]))


def launch_from_state(state, chromosome) -> Launch:
    """The launch of a runtime.sim.State of one episode (after sim.reset), its draws included
    (state.blue_draws / red_draws: the uniforms of each agent's draw sites 1, 2, ...)."""
    b, r = state.blue, state.red
    f = lambda x: np.asarray(x, float)  # noqa: E731
    i = lambda x: np.asarray(x)  # noqa: E731
    bd = np.zeros((len(i(b.alive)), 2)) if state.blue_draws is None else f(state.blue_draws)
    rd = np.zeros((len(i(r.alive)), 3)) if state.red_draws is None else f(state.red_draws)
    return Launch(
        red_xy=f(r.pos), red_heading=f(r.heading), red_speed=f(r.speed), red_alive=i(r.alive), red_group=i(r.squad),
        red_slot=i(r.slot), red_size=i(r.squad_size), blue_xy=f(b.pos), blue_heading=f(b.heading),
        blue_alive=i(b.alive), squad=i(b.squad), blue_slot=i(b.slot), blue_size=i(b.squad_size),
        hid=np.asarray(chromosome.hid), igenes=np.asarray(chromosome.igenes), fgenes=np.asarray(chromosome.fgenes),
        red_rngs=[FixedUniforms(row[1:]) for row in rd], blue_rngs=[FixedUniforms(row[1:]) for row in bd])


# ---------------------------------------------------------------- the engagement


class Engagement:
    """One episode: Engagement(launch, config, heuristic classes in table order), then step() until done."""

    def __init__(self, launch: Launch, config, classes):
        cfg = self.config = config
        self.target = (float(config.target[0]), float(config.target[1]))
        self.reds = []
        for j in range(len(launch.red_speed)):
            d = Drone(j, *launch.red_xy[j], launch.red_heading[j], launch.red_speed[j], launch.red_alive[j],
                      launch.red_group[j], launch.red_slot[j], launch.red_size[j], cfg.red_min_speed,
                      cfg.red_max_speed, cfg.red_turn_rate)
            d.heuristic = Sinusoid(launch.red_rngs[j])
            self.reds.append(d)
        self.blues = []
        for i in range(len(launch.hid)):
            d = Drone(i, *launch.blue_xy[i], launch.blue_heading[i], cfg.blue_min_speed, launch.blue_alive[i],
                      launch.squad[i], launch.blue_slot[i], launch.blue_size[i], cfg.blue_min_speed,
                      cfg.blue_max_speed, cfg.blue_turn_rate)
            d.heuristic = classes[int(launch.hid[i])](launch.igenes[i], launch.fgenes[i], launch.blue_rngs[i])
            self.blues.append(d)
        self.t, self.target_alive, self.done, self.cause, self.reds_destroyed = 0, True, False, RUNNING, 0
        self.last_intents: list = []

    def step(self):
        if self.done:
            return
        cfg, dt = self.config, self.config.dt
        obs = Observation(self.t * dt, self.target, self.blues, self.reds)
        actions = []
        intents = []
        for agent in self.blues + self.reds:  # everyone decides on the same pre-move state
            if agent.alive:
                kind, vec = agent.heuristic.get_action(agent, obs)
                intents.append((kind, vec))
                actions.append((agent, control(agent, kind, vec, dt)))
            else:
                intents.append(None)
        self.last_intents = intents
        swept = cfg.collision_test == "swept"
        # where every agent was before the move (the swept test's start)
        before = ([(b.x, b.y) for b in self.blues], [(r.x, r.y) for r in self.reds]) if swept else None
        for agent, (turn, accel) in actions:
            move(agent, turn, accel, dt)
        # collisions: simultaneous and symmetric, then strikes on the target
        hit_blues, hit_reds = self.contacts(before)
        for i in hit_blues:
            self.blues[i].alive = False
        for j in hit_reds:
            self.reds[j].alive = False
        self.reds_destroyed += len(hit_reds)
        strike2 = (cfg.red_radius + cfg.target_radius) ** 2
        tx, ty = self.target
        struck = False
        for r in self.reds:
            if r.alive and self.target_alive and (r.x - tx) ** 2 + (r.y - ty) ** 2 <= strike2:
                r.alive = False
                struck = True
        if struck:
            self.target_alive = False
        self.t += 1
        if not self.target_alive:
            self.cause = TARGET_HIT
        elif not any(r.alive for r in self.reds):
            self.cause = REDS_DESTROYED
        elif not any(b.alive for b in self.blues):
            self.cause = BLUES_DESTROYED
        elif self.t >= cfg.t_max:
            self.cause = TIMEOUT
        self.done = self.cause != RUNNING

    def contacts(self, before=None):
        """(indices of the blues hit, of the reds hit): every living blue-red pair within
        blue_radius + red_radius at the agents' positions now, or, with before = (blue
        (x, y) list, red (x, y) list) from before the move, at the pair's closest
        approach over the step, both flying straight (collision_test = "swept")."""
        cfg = self.config
        reach2 = (cfg.blue_radius + cfg.red_radius) ** 2
        hit_blues, hit_reds = set(), set()
        for b in self.blues:
            if not b.alive:
                continue
            for r in self.reds:
                if not r.alive:
                    continue
                dx, dy = b.x - r.x, b.y - r.y
                if before is not None:  # the pair's closest approach over the step
                    x0 = before[0][b.index][0] - before[1][r.index][0]
                    y0 = before[0][b.index][1] - before[1][r.index][1]
                    ex, ey = dx - x0, dy - y0
                    u = min(max(-(x0 * ex + y0 * ey) / max(ex * ex + ey * ey, 1e-12), 0.0), 1.0)
                    dx, dy = x0 + u * ex, y0 + u * ey
                if dx * dx + dy * dy <= reach2:
                    hit_blues.add(b.index)
                    hit_reds.add(r.index)
        return hit_blues, hit_reds

    def run(self):
        while not self.done:
            self.step()
        return self.outcome()

    def outcome(self) -> dict:
        return {"win": self.cause == REDS_DESTROYED, "steps": self.t, "cause": self.cause,
                "reds_destroyed": self.reds_destroyed, "blues_lost": sum(not b.alive for b in self.blues)}


def table_classes(names) -> list:
    """The hand-written classes in a table's order."""
    return [HEURISTICS[n] for n in names]


def run_episodes(chromosomes, config, names, seed: int = 0, max_seconds: float | None = None):
    """Episodes one after another (chromosomes[e] on a NumPy-drawn launch); stops between
    steps after max_seconds. Returns (outcomes, agent_steps, seconds)."""
    classes = table_classes(names)
    rng = np.random.default_rng(seed)
    outcomes, agent_steps = [], 0
    t0 = time.perf_counter()
    for chrom in chromosomes:
        ep = Engagement(random_launch(rng, chrom, config), config, classes)
        n_agents = len(ep.blues) + len(ep.reds)
        while not ep.done:
            ep.step()
            agent_steps += n_agents
            if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
                break
        if ep.done:
            outcomes.append(ep.outcome())
        if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
            break
    return outcomes, agent_steps, time.perf_counter() - t0


def main(argv=None) -> int:
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from random_teams import random_chromosomes, take  # bench/random_teams.py

    from hdsl.heuristics import PAPER_ORDER
    from hdsl.runtime.config import SimConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="10x15")
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args(argv)
    n_reds, n_blues = (int(x) for x in args.scenario.split("x"))
    config = SimConfig()

    class _T:  # random_chromosomes reads names, n_int, n_float
        names, n_int, n_float = tuple(PAPER_ORDER), 2, 3

    pop = random_chromosomes(_T, n_reds, n_blues, 64, 0, config.n_warehouses)
    chroms = [take(pop, i) for i in range(64)] * 100
    out, steps, wall = run_episodes(chroms, config, PAPER_ORDER, max_seconds=args.seconds)
    print(json.dumps({"scenario": args.scenario, "agent_steps_per_s": round(steps / wall, 1), "episodes": len(out),
                      "mean_steps": float(np.mean([o["steps"] for o in out])) if out else None,
                      "win_rate": float(np.mean([o["win"] for o in out])) if out else None}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
