"""Human-readable teams: 'chase:0, circle:2' or JSON, to and from chromosomes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from hdsl.dsl.errors import UserError
from hdsl.runtime.chromosome import INT_GENE_SPAN, Chromosome


class TeamError(UserError, ValueError):
    """A team description that cannot be used."""


def _number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def gene_for(spec, value) -> tuple[int | None, float | None]:
    """The gene that decodes to `value` for a parameter spec. Raises TeamError
    naming the parameter, the expected type and its range."""
    if spec.type == "int":
        expected = f"an integer in {int(spec.lo)}..{int(spec.hi)}"
        if not _number(value) or not math.isfinite(value) or value != int(value):
            raise TeamError(f"param {spec.name}: expected {expected}, got {value!r}")
        v = int(value)
        if not spec.lo <= v <= spec.hi:
            raise TeamError(f"param {spec.name}: expected {expected}, got {v}")
        return v - int(spec.lo), None
    expected = f"a number in {spec.lo:g}..{spec.hi:g}"
    if not _number(value) or not math.isfinite(value):
        raise TeamError(f"param {spec.name}: expected {expected}, got {value!r}")
    v = float(value)
    if not spec.lo <= v <= spec.hi:
        raise TeamError(f"param {spec.name}: expected {expected}, got {v:g}")
    return None, (v - spec.lo) / (spec.hi - spec.lo)


def _kind(value) -> str:
    """What a JSON value is, for messages."""
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean", type(None): "null"}.get(
        type(value), f"a {type(value).__name__}") + (f" ({value!r})" if isinstance(value, (str, int, float)) else "")


def check_reds(n_reds) -> int:
    """The number of attackers a team faces: an integer >= 1, else TeamError."""
    if isinstance(n_reds, (bool, np.bool_)) or not isinstance(n_reds, (int, np.integer)):
        raise TeamError(f"reds must be an integer >= 1, got {n_reds!r}")
    if n_reds < 1:
        raise TeamError(f"reds must be >= 1, got {n_reds}")
    return int(n_reds)


def _index(value, what: str, count: int, where: str) -> int:
    """An integer in 0..count-1 (a warehouse, a squad), else TeamError naming `where`."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TeamError(f"{where}: {what} must be an integer in 0..{count - 1}, got {_kind(value)}")
    if not 0 <= value < count:
        raise TeamError(f"{where}: {what} {value} does not exist (0..{count - 1})")
    return int(value)


def agent_genes(table, name: str, params: dict | None = None):
    if not isinstance(name, str):
        raise TeamError(f"a heuristic is named by a string, got {_kind(name)}")
    if name not in table.names:
        from hdsl.dsl.diagnostics import did_you_mean

        s = did_you_mean(name, table.names)
        raise TeamError(f"unknown heuristic '{name}'" + (f"; did you mean '{s}'?" if s else f" (known: {', '.join(table.names)})"))
    h = table.index(name)
    if params is not None and not isinstance(params, dict):
        raise TeamError(f"heuristic '{name}': 'params' must be an object of name: value, got {_kind(params)}")
    params = dict(params or {})
    ig = np.zeros(table.n_int, np.int32)
    fg = np.full(table.n_float, 0.5, np.float32)
    ni = nf = 0
    for spec in table.params[h]:
        value = params.pop(spec.name, spec.default)
        i, f = gene_for(spec, value)
        if spec.type == "int":
            ig[ni] = i
            ni += 1
        else:
            fg[nf] = f
            nf += 1
    if params:
        raise TeamError(f"heuristic '{name}' has no param {', '.join(sorted(params))}")
    return h, ig, fg


def parse_team(text: str, table, n_reds: int, n_warehouses: int) -> Chromosome:
    """'chase:0, predictive_interception:1' (heuristic[:warehouse], default params)."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise TeamError("empty team")
    agents = []
    for it in items:
        name, _, wh = it.partition(":")
        try:
            w = int(wh) if wh else 0
        except ValueError:
            raise TeamError(f"'{it}': the warehouse after ':' must be an integer") from None
        if not 0 <= w < n_warehouses:
            raise TeamError(f"'{it}': warehouse {w} does not exist (0..{n_warehouses - 1})")
        agents.append({"heuristic": name.strip(), "warehouse": w})
    return from_json({"agents": agents}, table, n_reds, n_warehouses)


AGENT_KEYS = ("heuristic", "warehouse", "params", "squad")


def from_json(data: dict, table, n_reds: int, n_warehouses: int) -> Chromosome:
    """{"agents": [{"heuristic", "warehouse", "params": {...}, "squad"}], "groups": [reds per squad]}"""
    import jax.numpy as jnp

    n_reds = check_reds(n_reds)
    if not isinstance(data, dict):
        raise TeamError(f"a team is an object {{\"agents\": [...], \"groups\": [...]}}, got {_kind(data)}")
    if not isinstance(data.get("agents"), list) or not data["agents"]:
        raise TeamError("a team file needs a non-empty 'agents' list")
    extra = sorted(set(data) - {"agents", "groups"})
    if extra:
        raise TeamError(f"unknown key{'s' * (len(extra) > 1)} {', '.join(map(repr, extra))} (a team has 'agents' and 'groups')")
    groups = data.get("groups", [n_reds])
    if not isinstance(groups, list) or not groups or any(
            isinstance(g, bool) or not isinstance(g, int) for g in groups):
        raise TeamError(f"groups: expected a non-empty list of integers (reds per squad), got {groups!r}")
    if sum(groups) != n_reds or any(g < 0 for g in groups):
        raise TeamError(f"groups {groups} must be non-negative and sum to the {n_reds} reds")
    hid, wh, ig, fg, squad = [], [], [], [], []
    for k, a in enumerate(data["agents"]):
        where = f"agents[{k}]"
        if not isinstance(a, dict) or "heuristic" not in a:
            raise TeamError(f"{where}: needs a 'heuristic'")
        extra = sorted(set(a) - set(AGENT_KEYS))
        if extra:
            raise TeamError(f"{where}: unknown key{'s' * (len(extra) > 1)} {', '.join(map(repr, extra))} "
                            f"(an agent has {', '.join(AGENT_KEYS)})")
        try:
            h, i, f = agent_genes(table, a["heuristic"], a.get("params"))
        except TeamError as exc:
            raise TeamError(f"{where}: {exc}") from None
        hid.append(h)
        ig.append(i)
        fg.append(f)
        wh.append(_index(a.get("warehouse", 0), "warehouse", n_warehouses, where))
        squad.append(_index(a.get("squad", 0), "squad", len(groups), where))
    return Chromosome(jnp.asarray(hid, jnp.int32), jnp.asarray(wh, jnp.int32), jnp.asarray(np.stack(ig)),
                      jnp.asarray(np.stack(fg)), jnp.asarray(squad, jnp.int32), jnp.asarray(groups, jnp.int32), n_reds=n_reds)


def load_team_file(path: str, table, n_reds: int, n_warehouses: int) -> Chromosome:
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError:
        raise TeamError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TeamError(f"{path}: cannot read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise TeamError(f"{path}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    try:
        return from_json(data, table, n_reds, n_warehouses)
    except TeamError as exc:
        raise TeamError(f"{path}: {exc}") from None


def describe(chrom: Chromosome, table) -> list[dict]:
    out = []
    for i in range(int(chrom.hid.shape[-1])):
        h = int(chrom.hid[i])
        out.append({"heuristic": table.names[h], "warehouse": int(chrom.warehouse[i]), "squad": int(chrom.squad[i]),
                    "params": table.decode_params(h, np.asarray(chrom.igenes[i]), np.asarray(chrom.fgenes[i]))})
    return out


del INT_GENE_SPAN
