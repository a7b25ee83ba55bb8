"""The shipped .hdsl library (package data): the paper's 11 defender heuristics
and the default attacker."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

# The paper's order (supplementary Table 1), which is the table order.
PAPER_ORDER = (
    "straight",
    "chase",
    "circle",
    "predictive_interception",
    "rotation_patrol",
    "zone_defense",
    "defensive_perimeter",
    "dynamic_positioning",
    "threat_level_assessment",
    "adaptive_patrol_radius",
    "threat_weighted_positioning",
)

DEFAULT_ATTACKER = "sinusoid"


def _dir() -> Path:
    return Path(str(resources.files("hdsl.heuristics")))


def library_paths() -> list[Path]:
    """The shipped defender heuristics, in table order."""
    return [_dir() / f"{name}.hdsl" for name in PAPER_ORDER]


def attacker_path(name: str = DEFAULT_ATTACKER) -> Path:
    return _dir() / "attackers" / f"{name}.hdsl"


def attacker_paths() -> list[Path]:
    return sorted((_dir() / "attackers").glob("*.hdsl"))
