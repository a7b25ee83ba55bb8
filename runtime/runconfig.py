"""The configuration of a run: presets (TOML files shipped with the package),
an optional user file, and `--set KEY=VALUE` overrides, merged in that order
and validated as one pydantic model. Every error names its source and field.

    [sim]      the engagement model (runtime/config.py: SimConfig)
    [ga]       GA operators and budget (paper: 1024 x 128 generations x 128 episodes)
    [stage1]   which cells (reds x blues) to evolve, the library, re-evaluation
    [pipeline] Stages 2-4 and the baselines (runtime/pipeline.py; Stage 4's settings: runtime/stage4.py)
    [difficulty] the difficulty curve the report shows (runtime/difficulty.py)
"""

from __future__ import annotations

import copy
import math
import hashlib
import json
import tomllib
from importlib import resources
from typing import Any, Literal, Mapping, Sequence

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from hdsl.runtime.config import ConfigError, SimConfig, read_toml, reject_bools

PRESETS = ("quick", "grid", "paper")


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _no_bools(cls, data):
        return reject_bools(cls, data)  # `ga.population=true` is an error, not 1


def _check_axes(reds, ratios) -> None:
    """Every R a whole number >= 1 and every B/R a positive number (the pipeline's grid and the difficulty curve's)."""
    for r in reds:
        if r < 1:
            raise ValueError(f"reds: every R must be at least 1, got {r}")
    for x in ratios:
        if not (math.isfinite(x) and x > 0):
            raise ValueError(f"ratios: every B/R must be a positive number, got {x}")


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
    reds: tuple[int, ...] = Field((10,), min_length=1, description="large-scenario red counts R")
    ratios: tuple[float, ...] = Field((1.3, 1.5), min_length=1, description="blue/red ratios B/R (B = round(R * ratio))")
    k: int = Field(5, ge=1, description="largest red group (Stage 2)")
    allocations: int = Field(8, ge=1, description="best DP allocations M used by Stage 3")
    population: int = Field(64, ge=1, description="assembled chromosomes per round")
    episodes: int = Field(64, ge=1, description="episodes per assembled chromosome per round")
    rounds: int = Field(4, ge=1, description="Stage 3 (round 0) and the Stage 4 refinement rounds after it")
    prior_k: float = Field(200.0, gt=0, allow_inf_nan=False, description="K of the refinement w = K/(n+K) w1 + n/(n+K) w_obs")
    count: Literal["episodes", "evaluations"] = Field(
        "episodes", description="the unit of n in the refinement: full-scenario episodes, or chromosome evaluations (rounds)")
    refinement: Literal["accumulate", "per_round"] = Field(
        "accumulate", description="'accumulate': n and w_obs over every round so far, the Stage 1 estimate w1 as the prior "
                                  "(the paper); 'per_round': this round's evidence shrunk toward the previous estimate")
    attribution: Literal["full", "share"] = Field(
        "full", description="credit per group: 'full' = the full team's win rate (the paper); 'share' = win rate ** (1/G)")
    proposal: str = Field(
        "model", description="Stage 4's new chromosomes, a proposal registered in runtime/stage4.py (PROPOSALS): 'model' "
                             "(default) = half of them the best chromosomes so far with one group's sub-chromosome replaced "
                             "from its cell's refined weights, half fresh chromosomes whose members are chosen by Thompson "
                             "sampling from an additive model of member effects fitted to every team played; 'swap' = the "
                             "same swaps, half fresh samples from the refined weights; 'sample' = all fresh Stage 3 samples "
                             "from the refined weights (the paper); 'mutate' = a third swaps, a third the best chromosomes "
                             "with one group's genes mutated as the GA mutates, a third fresh")
    dp_input: Literal["heldout", "refined"] = Field(
        "heldout", description="the table Stage 4's DP reads: 'heldout' = Stage 1's held-out P(r, b) every round; "
                               "'refined' = each cell's best refined estimate (untried cells keep P)")
    sampling: Literal["sub", "gene"] = Field("sub", description="sample whole sub-chromosomes ('sub') or single genes ('gene')")
    validation_episodes: int = Field(64, ge=1, description="episodes (apart from the held-out ones) on which every method's shortlist is re-evaluated before its best is chosen")
    heldout_episodes: int = Field(512, ge=1, description="fresh episodes for every reported win rate")
    baseline_population: int = Field(64, ge=2, description="random and matched-budget GA baseline population on the large scenario")
    bootstrap: int = Field(2000, ge=100, description="paired bootstrap resamples for the intervals on differences between methods")

    @field_validator("proposal")
    @classmethod
    def _registered(cls, name: str) -> str:
        from hdsl.runtime.stage4 import PROPOSALS  # registers the built-in proposals; imported only to validate

        if name not in PROPOSALS:
            raise ValueError(f"unknown Stage 4 proposal {name!r}; registered: {', '.join(sorted(PROPOSALS))}")
        return name

    @model_validator(mode="after")
    def _scenarios(self):
        _check_axes(self.reds, self.ratios)
        return self


class DifficultyConfig(_Section):
    """The difficulty curve the report shows (runtime/difficulty.py; `hdslc difficulty` measures any curve)."""

    reds: tuple[int, ...] = Field((5, 10, 20, 30, 50, 100), min_length=1, description="red counts R of the curve")
    ratios: tuple[float, ...] = Field((1.0, 1.3, 1.5), min_length=1, description="B/R ratios of the curve")
    population: int = Field(48, ge=1, description="random chromosomes per point")
    episodes: int = Field(64, ge=2, description="episodes per team per point (the random best is chosen on half, reported on the other)")
    enabled: bool = Field(True, description="measure it at the end of `hdslc run` (cached in the run folder)")

    @model_validator(mode="after")
    def _axes(self):
        _check_axes(self.reds, self.ratios)
        return self


class RunConfig(_Section):
    seed: int = Field(0, description="the seed: the same seed gives the same run")
    sim: SimConfig = Field(default_factory=SimConfig)
    ga: GAConfig = Field(default_factory=GAConfig)
    stage1: Stage1Config = Field(default_factory=Stage1Config)
    pipeline: PipelineConfig = Field(default_factory=PipelineConfig)
    difficulty: DifficultyConfig = Field(default_factory=DifficultyConfig)

    @model_validator(mode="after")
    def _feasible(self):
        """Every large scenario must be coverable by groups of the Stage 1 cells: checked now, not after Stage 1."""
        (r0, r1), (b0, b1) = self.stage1.reds, self.stage1.blues
        k = min(self.pipeline.k, r1)
        for R in self.pipeline.reds:
            for ratio in self.pipeline.ratios:
                B = int(round(R * ratio))
                if not coverable(R, B, (r0, k), (b0, b1)):
                    raise ValueError(
                        f"pipeline: R = {R} at B/R = {ratio} gives B = {B} blues, which no split into groups of "
                        f"{r0}..{k} reds with {b0}..{b1} blues each can use exactly (the Stage 1 cells, pipeline.k = "
                        f"{self.pipeline.k}); at least {math.ceil(R / k) * b0} and at most {(R // r0) * b1} blues fit")
        return self

    def to_dict(self) -> dict:
        return json.loads(self.model_dump_json())

    def digest(self, *sections: str) -> str:
        """A hash of the named sections (all when none), for checking a run directory's provenance."""
        data = self.to_dict()
        if sections:
            data = {k: data[k] for k in sections}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()

    def scenario_digest(self) -> str:
        """The digest of everything that shapes one large scenario's results: the whole config less the
        list of scenarios (pipeline.reds, pipeline.ratios), so a grid can grow or shrink and keep its finished scenarios."""
        data = self.to_dict()
        data.pop("difficulty", None)  # the curve the report shows shapes no scenario's result
        data["pipeline"] = {k: v for k, v in data["pipeline"].items() if k not in ("reds", "ratios")}
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()


def coverable(reds: int, blues: int, r_range: tuple[int, int], b_range: tuple[int, int]) -> bool:
    """Whether `reds` x `blues` splits exactly into groups with reds in r_range and blues in b_range."""
    (r0, r1), (b0, b1) = r_range, b_range
    if r0 > r1 or b0 > b1 or blues > reds * b1 or blues < 1:
        return False
    ok = [[False] * (blues + 1) for _ in range(reds + 1)]
    ok[0][0] = True
    for R in range(1, reds + 1):
        row = ok[R]
        for B in range(1, blues + 1):
            row[B] = any(ok[R - r][B - b] for r in range(r0, min(r1, R) + 1) for b in range(b0, min(b1, B) + 1))
    return ok[reds][blues]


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
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError as exc:
        if not _bare_word(raw):
            reason = str(exc).split(" (at ")[0]
            raise ConfigError(f"--set {item!r}: the value {raw!r} is not valid TOML ({reason}); write a list as [1, 3], "
                              f"a string as \"text\"") from None
        value = raw  # a bare word: a string
    return key.split("."), value


def _bare_word(raw: str) -> bool:
    """A value --set takes as a string without quotes: a word or a path, nothing TOML would parse as a list,
    a table, a quoted string or a number."""
    return bool(raw) and not any(c in raw for c in "[]{}\"',=#") and not (raw[0].isdigit() or raw[0] in "+-.")


def _apply(data: dict, path: list[str], value, item: str) -> None:
    node = data
    for part in path[:-1]:
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise ConfigError(f"--set {item}: {'.'.join(path[:-1])} is not a table")
        node = nxt
    node[path[-1]] = value


def _read_toml(path: str) -> dict:
    return read_toml(path)  # runtime/config.py: the one reader of TOML files, errors naming the file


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
            head, _, rest = msg.partition(": ")
            if rest and all(part.isidentifier() for part in head.split(".")):  # a validator naming its field
                loc, msg = (f"{loc}.{head}" if loc else head), rest
            where = next((f"--set {item}" for k, item in set_keys.items()
                          if loc == k or loc.startswith(k + ".") or k.startswith(loc + ".")), source)
            lines.append(f"{where}: {loc or '<top>'}: {msg}")
        raise ConfigError("\n".join(lines)) from None
