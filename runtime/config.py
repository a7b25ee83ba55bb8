"""The simulator's configuration: every constant the paper leaves open, in one place.

`SimConfig` is a frozen pydantic model, so it is hashable and can be a static
argument of a jitted function: changing any field recompiles, nothing else does.
Units: lengths in field units (the red spawn ring sits at radius 0.75-0.95 around
the target), time in seconds, speeds in units per second, turn rates in radians
per second. `t_max` is counted in *steps* (`t_max * dt` seconds).

The defaults are calibrated (see docs/simulator.md) so that a small engagement
is neither trivial nor hopeless and most episodes end well before `t_max`.

A TOML file holds the simulator's settings in a `[sim]` table::

    [sim]
    dt = 0.1
    t_max = 200
    warehouses = [[0.0, 0.0], [0.3, 0.0]]

`load_config(path)` reads it; every problem becomes a `ConfigError` whose message
names the file and the field, e.g. ``run.toml: sim.dt: must be greater than 0``.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping
from os import PathLike
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from hdsl.dsl.errors import UserError

Point = tuple[float, float]

# Four warehouses on a ring of radius 0.4 around the target (east, north, west,
# south), and one at the target itself.
_DEFAULT_WAREHOUSES: tuple[Point, ...] = (
    (0.0, 0.0),
    (0.4, 0.0),
    (0.0, 0.4),
    (-0.4, 0.0),
    (0.0, -0.4),
)


# Named sets of constants: each maps fields to the values that differ from the
# field defaults below (which are the "dense-ring" scenario's).
# * "paper-fit" (the default, docs/simulator.md "The refit"): wide-ring with the
#   reds 5% faster (speeds 0.084-0.126), the one of three probes whose GA
#   baseline best at R = 10, B/R 1.5 came nearest the paper's 0.328 (wide-ring:
#   0.592).
# * "wide-ring" (the default before the refit, "Calibration at scale"): the
#   paper's ring up to 10 reds, widening as sqrt(R / 10) beyond, so the swarm's
#   density at launch stays bounded; contact radii 0.006 tested over the whole
#   step (swept), and turn rates 3 rad/s so that a deliberate interception still
#   succeeds at that reach. Random and single-heuristic teams lose more, not
#   less, as R grows at a fixed B/R.
# * "dense-ring": the calibration before 2026-12, on cells up to 5 x 8 only
#   (every swarm on the fixed ring, contact radii 0.015 tested at the end of each
#   step). It gets easier as R grows beyond ~20 (random teams won 92% at R = 100,
#   B/R 1.5). It stays so that the runs made with it reproduce.
DEFAULT_SCENARIO = "paper-fit"
_WIDE_RING: dict[str, Any] = {
    "collision_test": "swept", "blue_radius": 0.006, "red_radius": 0.006, "blue_turn_rate": 3.0,
    "red_turn_rate": 3.0, "red_ring_reds": 10, "t_max": 800,
}
SCENARIOS: dict[str, dict[str, Any]] = {
    "paper-fit": {**_WIDE_RING, "red_min_speed": 0.084, "red_max_speed": 0.126},
    "wide-ring": _WIDE_RING,
    "dense-ring": {},
}
SCENARIO_NAMES = tuple(SCENARIOS)


def check_scenario(name: Any) -> str:
    """`name` if it names a scenario, else a ValueError that lists the known ones
    (SimConfig, the LLM loop's settings and `--scenario` flags all say it this way)."""
    if not isinstance(name, str) or name not in SCENARIOS:
        raise ValueError(f"no scenario {json.dumps(name)} (known: {', '.join(SCENARIO_NAMES)})")
    return name


class ConfigError(UserError, ValueError):
    """A configuration that cannot be used; the message names the file and the field."""


def _has_bool(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    return isinstance(value, (list, tuple)) and any(_has_bool(v) for v in value)


def reject_bools(model: type[BaseModel], data: Any) -> Any:
    """A model's "before" check: ``true`` / ``false`` given for (or inside) a field
    that holds no bool, which pydantic would quietly read as 1 / 0. The message
    names the field."""
    if isinstance(data, Mapping):
        for name, value in data.items():
            info = model.model_fields.get(name)
            if info is None or "bool" in str(info.annotation) or not _has_bool(value):
                continue
            ann = info.annotation
            kind = ("a table" if isinstance(ann, type) and issubclass(ann, BaseModel) else
                    "a list of numbers" if str(ann).startswith("tuple") else "a number" if ann in (int, float) else "a name")
            raise ValueError(f"{name}: must be {kind}, not {json.dumps(value)}")
    return data


class SimConfig(BaseModel):
    """Every constant of the engagement model (paper, supplementary "Formal Problem Definition").

    `scenario` names a set of constants (SCENARIOS); a field given explicitly
    overrides its scenario's value, e.g. ``SimConfig(scenario="dense-ring", dt=0.05)``."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)

    scenario: str = Field(
        DEFAULT_SCENARIO,
        description="The named set of constants the other fields start from (SCENARIOS): "
        f"{', '.join(repr(n) for n in SCENARIO_NAMES)}. A field set explicitly overrides it.",
    )

    # -------------------------------------------------------------- time
    dt: float = Field(
        0.1, gt=0, allow_inf_nan=False,
        description="Length of one simulation step, in seconds (the paper's Δt).",
    )
    t_max: int = Field(
        250, ge=1,
        description="Episode time limit T_max, counted in STEPS (t_max * dt seconds). "
        "An episode that reaches it ends with cause 'timeout' (a loss for blue).",
    )

    # -------------------------------------------------------------- target
    target: Point = Field(
        (0.0, 0.0), description="Position of the stationary target (the paper puts it at the origin).",
    )
    target_radius: float = Field(
        0.08, gt=0, allow_inf_nan=False,
        description="Physical radius of the target. A red within red_radius + target_radius "
        "of the target destroys it (and is destroyed).",
    )

    # -------------------------------------------------------------- blue (defenders)
    blue_min_speed: float = Field(
        0.05, ge=0, allow_inf_nan=False,
        description="Blue v_min (units/s). Blues launch at this speed and never fly slower.",
    )
    blue_max_speed: float = Field(
        0.11, gt=0, allow_inf_nan=False,
        description="Blue v_max (units/s). Below red_max_speed: a fast red cannot be caught from "
        "behind, so interception geometry matters.",
    )
    blue_turn_rate: float = Field(
        1.5, gt=0, allow_inf_nan=False,
        description="Blue ω_max (rad/s): heading changes by at most blue_turn_rate * dt per step.",
    )
    blue_radius: float = Field(
        0.015, gt=0, allow_inf_nan=False,
        description="Physical radius of a blue. A blue and a red collide within blue_radius + red_radius.",
    )

    # -------------------------------------------------------------- red (attackers)
    red_min_speed: float = Field(
        0.08, ge=0, allow_inf_nan=False,
        description="Red v_min (units/s); a red's launch speed is drawn from U[red_min_speed, red_max_speed].",
    )
    red_max_speed: float = Field(
        0.12, gt=0, allow_inf_nan=False, description="Red v_max (units/s).",
    )
    red_turn_rate: float = Field(
        1.5, gt=0, allow_inf_nan=False,
        description="Red ω_max (rad/s). Must exceed the sinusoid's peak heading rate "
        "(amplitude * frequency = 0.2 * 4 = 0.8 rad/s for the paper's law) for reds to follow it.",
    )
    red_radius: float = Field(0.015, gt=0, allow_inf_nan=False, description="Physical radius of a red.")
    red_spawn_radius: Point = Field(
        (0.75, 0.95),
        description="Reds launch at a distance from the target drawn from U[lo, hi] "
        "(the paper's [0.75, 0.95]), at a uniform random bearing, heading at the target.",
    )
    red_ring_reds: int | None = Field(
        None, ge=1,
        description="None: every swarm launches on the red_spawn_radius ring. A number N: up to N reds "
        "launch on it; a larger swarm of R reds launches on a ring whose radii are sqrt(R / N) times "
        "larger, so the reds' density at launch never exceeds that of N reds on the paper's ring "
        "(R counts the reds present, so a padded team of N or fewer is on the paper's ring).",
    )
    red_program: str | None = Field(
        None,
        description="The attacker program every red runs: its name in the red HeuristicTable "
        "(or an .hdsl path, matched by file stem, or the table's only program); "
        "None means the table's first program. (The sinusoid law itself -- amplitude U[-0.2, 0.2], "
        "frequency U[1, 4] -- lives in that attacker program, not here.)",
    )

    # -------------------------------------------------------------- spawning and rules
    warehouses: tuple[Point, ...] = Field(
        _DEFAULT_WAREHOUSES, min_length=1,
        description="Blue spawn points ('warehouses'). A blue launches at warehouses[g mod W], "
        "g its chromosome's warehouse gene, at blue_min_speed and a uniform random heading.",
    )
    collision_order: Literal["intercept_first", "target_first"] = Field(
        "intercept_first",
        description="Order of the collision checks within a step, after every living agent has "
        "moved. 'intercept_first': blue-red pairs are resolved first, then the surviving reds "
        "are checked against the target (a red touching a blue and the target in the same "
        "step dies without harming the target). 'target_first': the reverse.",
    )

    collision_test: Literal["sampled", "swept"] = Field(
        "sampled",
        description="How a blue-red contact is detected. 'sampled': within blue_radius + red_radius "
        "at the end of a step (so dt must be small enough that a head-on pair cannot jump through "
        "each other). 'swept': at any moment of the step, each agent moving in a straight line from "
        "its position before the move (its closest approach), so contact radii may be smaller than "
        "a step's travel.",
    )

    @model_validator(mode="before")
    @classmethod
    def _no_bools(cls, data: Any) -> Any:
        data = reject_bools(cls, data)
        if isinstance(data, Mapping):
            try:
                name = check_scenario(data.get("scenario", DEFAULT_SCENARIO))
            except ValueError as exc:
                raise ValueError(f"scenario: {exc}") from None
            data = {**SCENARIOS[name], **data}
        return data

    @model_validator(mode="after")
    def _check(self) -> SimConfig:
        def bad(field: str, msg: str) -> None:
            raise ValueError(f"{field}: {msg}")

        if self.blue_min_speed > self.blue_max_speed:
            bad("blue_min_speed", f"must be <= blue_max_speed ({self.blue_max_speed})")
        if self.red_min_speed > self.red_max_speed:
            bad("red_min_speed", f"must be <= red_max_speed ({self.red_max_speed})")
        lo, hi = self.red_spawn_radius
        if not (0 < lo <= hi) or not math.isfinite(hi):
            bad("red_spawn_radius", f"must be [lo, hi] with 0 < lo <= hi, got [{lo}, {hi}]")
        for i, (x, y) in enumerate(self.warehouses):
            if not (math.isfinite(x) and math.isfinite(y)):
                bad(f"warehouses.{i}", "must be finite")
        if not all(math.isfinite(c) for c in self.target):
            bad("target", "must be finite")
        # Collisions are checked at the sampled positions only. A head-on pair closing at
        # (v_b + v_r) per second moves (v_b + v_r) * dt per step; if that exceeds the
        # diameter of the collision disc, the pair can jump through each other unseen.
        reach = self.blue_radius + self.red_radius
        if self.collision_test == "sampled" and (self.blue_max_speed + self.red_max_speed) * self.dt > 2 * reach:
            bad("dt", f"too large: (blue_max_speed + red_max_speed) * dt = "
                f"{(self.blue_max_speed + self.red_max_speed) * self.dt:g} exceeds "
                f"2 * (blue_radius + red_radius) = {2 * reach:g}, so a head-on pair could pass "
                "through each other between steps")
        if self.red_max_speed * self.dt > 2 * (self.red_radius + self.target_radius):
            bad("dt", "too large: a red could pass through the target between steps "
                "(red_max_speed * dt > 2 * (red_radius + target_radius))")
        return self

    @property
    def n_warehouses(self) -> int:
        return len(self.warehouses)

    @property
    def episode_seconds(self) -> float:
        """The time limit in seconds."""
        return self.t_max * self.dt


# ---------------------------------------------------------------- loading


def _phrase(err: Mapping[str, Any]) -> str:
    """A pydantic error in a few plain words."""
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        return "unknown field"
    if kind == "missing":
        return "missing"
    msg = str(err.get("msg", "invalid"))
    msg = msg.removeprefix("Value error, ")
    if msg.startswith("Input should be"):
        msg = "must be" + msg[len("Input should be"):]
    return msg


def _location(section: str, loc: tuple) -> str:
    return ".".join([section, *(str(p) for p in loc)])


def config_from_mapping(data: Mapping[str, Any], *, source: str = "<config>", section: str = "sim") -> SimConfig:
    """Validate an already-parsed `[sim]` table (e.g. part of a larger run config).

    Errors become one ConfigError listing every problem as ``source: sim.FIELD: message``."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: {section}: must be a table")
    try:
        return SimConfig.model_validate(dict(data))
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            loc = tuple(err.get("loc", ()))
            msg = _phrase(err)
            # Errors raised by the model validator arrive as "FIELD: message" with no location.
            if not loc and ": " in msg:
                field, msg = msg.split(": ", 1)
                loc = (field,)
            lines.append(f"{source}: {_location(section, loc)}: {msg}")
        raise ConfigError("\n".join(lines)) from None


def read_toml(path: str | PathLike[str]) -> dict:
    """A TOML file as a dict; a missing, unreadable or invalid file raises ConfigError
    naming it. The one reader of config files (the run config uses it too)."""
    name = str(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{name}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{name}: is a directory, not a TOML file") from None
    except OSError as exc:
        raise ConfigError(f"{name}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{name}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{name}: invalid TOML: {exc}") from None


def load_config(path: str | PathLike[str], *, section: str = "sim") -> SimConfig:
    """Read the `[sim]` table of a TOML file into a SimConfig.

    A file with no `[sim]` table gives the defaults (other tables belong to other
    components), unless simulator fields sit at the top level by mistake, which is
    an error. Unreadable files, TOML syntax errors and invalid values raise ConfigError."""
    name = str(path)
    data = read_toml(path)
    if section not in data:
        stray = sorted(set(data) & set(SimConfig.model_fields))
        if stray:
            raise ConfigError(
                f"{name}: {stray[0]}: simulator settings belong in a [{section}] table"
            )
        return SimConfig()
    return config_from_mapping(data[section], source=name, section=section)
