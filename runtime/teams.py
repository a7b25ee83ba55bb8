"""Human-readable teams: 'chase:0, circle:2' or JSON, to and from chromosomes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hdsl.dsl.errors import UserError
from hdsl.runtime.chromosome import INT_GENE_SPAN, Chromosome


class TeamError(UserError, ValueError):
    """A team description that cannot be used."""


def gene_for(spec, value) -> tuple[int | None, float | None]:
    """The gene that decodes to `value` for a parameter spec."""
    if spec.type == "int":
        v = int(value)
        if not spec.lo <= v <= spec.hi:
            raise TeamError(f"param {spec.name}: {v} is outside {spec.lo}..{spec.hi}")
        return v - int(spec.lo), None
    v = float(value)
    if not spec.lo <= v <= spec.hi:
        raise TeamError(f"param {spec.name}: {v} is outside {spec.lo}..{spec.hi}")
    return None, (v - spec.lo) / (spec.hi - spec.lo)


def agent_genes(table, name: str, params: dict | None = None):
    if name not in table.names:
        from hdsl.dsl.diagnostics import did_you_mean

        s = did_you_mean(name, table.names)
        raise TeamError(f"unknown heuristic '{name}'" + (f"; did you mean '{s}'?" if s else f" (known: {', '.join(table.names)})"))
    h = table.index(name)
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


def from_json(data: dict, table, n_reds: int, n_warehouses: int) -> Chromosome:
    """{"agents": [{"heuristic", "warehouse", "params": {...}, "squad"}], "groups": [reds per squad]}"""
    import jax.numpy as jnp

    if not isinstance(data, dict) or not isinstance(data.get("agents"), list) or not data["agents"]:
        raise TeamError("a team file needs a non-empty 'agents' list")
    hid, wh, ig, fg, squad = [], [], [], [], []
    for k, a in enumerate(data["agents"]):
        if not isinstance(a, dict) or "heuristic" not in a:
            raise TeamError(f"agents[{k}]: needs a 'heuristic'")
        h, i, f = agent_genes(table, str(a["heuristic"]), a.get("params"))
        hid.append(h)
        ig.append(i)
        fg.append(f)
        w = int(a.get("warehouse", 0))
        if not 0 <= w < n_warehouses:
            raise TeamError(f"agents[{k}]: warehouse {w} does not exist (0..{n_warehouses - 1})")
        wh.append(w)
        squad.append(int(a.get("squad", 0)))
    groups = data.get("groups", [n_reds])
    if sum(groups) != n_reds or any(g < 0 for g in groups):
        raise TeamError(f"groups {groups} must be non-negative and sum to the {n_reds} reds")
    if max(squad) >= len(groups) or min(squad) < 0:
        raise TeamError(f"squads must lie in 0..{len(groups) - 1}")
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
