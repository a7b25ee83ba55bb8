"""The configuration of a run: presets (TOML files shipped with the package),
an optional user file, and `--set KEY=VALUE` overrides, merged in that order
and validated as one pydantic model. Every error names its source and field.

    [sim]      the engagement model (runtime/config.py: SimConfig)
    [ga]       GA operators and budget (paper: 1024 x 128 generations x 128 episodes)
    [stage1]   which cells (reds x blues) to evolve, the library, re-evaluation
    [pipeline] Stages 2-4 and the baselines (runtime/pipeline.py)
"""

from __future__ import annotations

import copy
import hashlib
import json
import tomllib
from importlib import resources
from typing import Any, Mapping, Sequence

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from hdsl.runtime.config import ConfigError, SimConfig

PRESETS = ("quick", "paper")


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class GAConfig(_Section):
    population: int = Field(1024, ge=2, description="chromosomes per generation")
    generations: int = Field(128, ge=1, description="populations evaluated (the first is the random one)")
    episodes: int = Field(128, ge=1, description="episodes per fitness evaluation (shared by every candidate of a generation)")
    elitism: float = Field(0.2, ge=0.0, lt=1.0, description="fraction copied unchanged into the next generation")
    tournament: int = Field(2, ge=1, description="tournament size")
    crossover: float = Field(0.7, ge=0.0, le=1.0, description="single-point crossover probability")
    mutation: float = Field(0.1, ge=0.0, le=1.0, description="per-gene-field resampling probability")


class Stage1Config(_Section):
    reds: tuple[int, int] = Field((1, 5), description="inclusive range of red counts r (rows of P)")
    blues: tuple[int, int] = Field((1, 8), description="inclusive range of blue counts b (columns of P)")
    library: int = Field(32, ge=1, description="top chromosomes per cell kept as the Stage 3 library")
    reeval_episodes: int = Field(256, ge=1, description="fresh episodes to re-evaluate each library member (its weight)")
    table_episodes: int = Field(512, ge=1, description="fresh held-out episodes for P(r, b), the win rate of the cell's best member")
    chunk: int = Field(65536, ge=1, description="episodes simulated at once (memory bound)")

    @model_validator(mode="after")
    def _ranges(self):
        for name in ("reds", "blues"):
            lo, hi = getattr(self, name)
            if not 1 <= lo <= hi:
                raise ValueError(f"{name}: must be [lo, hi] with 1 <= lo <= hi, got [{lo}, {hi}]")
        return self


class PipelineConfig(_Section):
    reds: tuple[int, ...] = Field((10,), description="large-scenario red counts R")
    ratios: tuple[float, ...] = Field((1.3, 1.5), description="blue/red ratios B/R")
    k: int = Field(5, ge=1, description="largest red group (Stage 2)")
    allocations: int = Field(8, ge=1, description="best DP allocations M used by Stage 3")
    population: int = Field(64, ge=1, description="assembled chromosomes per round")
    episodes: int = Field(64, ge=1, description="episodes per assembled chromosome per round")
    rounds: int = Field(4, ge=1, description="Stage 4 refinement rounds (round 0 is Stage 3)")
    prior_k: float = Field(200.0, gt=0, description="K of the refinement w = K/(n+K) w_old + n/(n+K) w_obs")
    sampling: str = Field("sub", pattern="^(sub|gene)$", description="sample whole sub-chromosomes ('sub') or single genes ('gene')")
    attribution: str = Field("share", pattern="^(share|full)$", description="credit per group: 'share' = full win rate ** (1/G); 'full' = the full win rate (the paper)")
    heldout_episodes: int = Field(512, ge=1, description="fresh episodes for every reported win rate")
    baseline_population: int = Field(64, ge=2, description="flat-GA baseline population on the large scenario")


class RunConfig(_Section):
    seed: int = Field(0, description="the seed: the same seed gives the same run")
    sim: SimConfig = Field(default_factory=SimConfig)
    ga: GAConfig = Field(default_factory=GAConfig)
    stage1: Stage1Config = Field(default_factory=Stage1Config)
    pipeline: PipelineConfig = Field(default_factory=PipelineConfig)

    def to_dict(self) -> dict:
        return json.loads(self.model_dump_json())

    def digest(self, *sections: str) -> str:
        """A hash of the named sections (all when none), for checking a run directory's provenance."""
        data = self.to_dict()
        if sections:
            data = {k: data[k] for k in sections}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def preset_text(name: str) -> str:
    if name not in PRESETS:
        raise ConfigError(f"unknown preset '{name}' (choose from {', '.join(PRESETS)})")
    return resources.files("hdsl.runtime").joinpath("presets", f"{name}.toml").read_text(encoding="utf-8")


def _merge(base: dict, extra: Mapping) -> dict:
    out = copy.deepcopy(base)
    for k, v in extra.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def parse_override(item: str) -> tuple[list[str], Any]:
    """`ga.generations=4` -> (['ga', 'generations'], 4). Values are TOML: 4, 0.5, true, [1, 3], "text"."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. --set ga.generations=4")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key or any(not part.isidentifier() for part in key.split(".")):
        raise ConfigError(f"--set {item!r}: the key must be dotted names, e.g. ga.population")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word: a string
    return key.split("."), value


def _apply(data: dict, path: list[str], value, item: str) -> None:
    node = data
    for part in path[:-1]:
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise ConfigError(f"--set {item}: {'.'.join(path[:-1])} is not a table")
        node = nxt
    node[path[-1]] = value


def _read_toml(path: str) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: invalid TOML: {exc}") from None


def load_run_config(preset: str | None = "quick", path: str | None = None, overrides: Sequence[str] = (), seed: int | None = None) -> RunConfig:
    """Preset, then file, then overrides, then --seed; validated once, with located errors."""
    data: dict = {}
    source = "defaults"
    if preset:
        data = tomllib.loads(preset_text(preset))
        source = f"preset '{preset}'"
    if path:
        data = _merge(data, _read_toml(path))
        source = path
    set_keys = {}
    for item in overrides:
        keys, value = parse_override(item)
        _apply(data, keys, value, item)
        set_keys[".".join(keys)] = item
    if seed is not None:
        data["seed"] = seed
    try:
        return RunConfig.model_validate(data)
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            loc = ".".join(str(p) for p in err.get("loc", ()))
            msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
            if err.get("type") == "extra_forbidden":
                msg = "unknown setting"
            where = next((f"--set {item}" for k, item in set_keys.items() if loc == k or loc.startswith(k + ".")), source)
            lines.append(f"{where}: {loc or '<top>'}: {msg}")
        raise ConfigError("\n".join(lines)) from None
