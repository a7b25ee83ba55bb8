"""The report page of an evolve run, ``RUN/index.html``: one self-contained HTML
file (its figures embedded as PNG data URIs, drawn with matplotlib's Agg).

It shows the library's growth per round, each screened candidate's lift with
its interval, each kept heuristic's source and provenance, every reject with
its reason, the rounds' budgets (requests, episodes) and the settings. Every
piece of text that came from a model or a server (names, sources, diagnostics,
error messages) is HTML-escaped: the page holds no markup but its own.
Imports matplotlib (on call) and nothing from the simulator.
"""

from __future__ import annotations

import base64
import html
import io
import json
import re
from pathlib import Path
from typing import Any

from hdsl.runtime.storage import write_text

_E = html.escape
_COLOURS = {"kept": "#2e7d32", "hurts": "#c62828", "no-lift": "#757575"}


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _figures(result, base_size: int) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    figs = []
    rounds = [r["round"] for r in result.rounds]
    sizes = [base_size]
    for r in result.rounds:
        sizes.append(sizes[-1] + r["kept"])
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.step([0] + rounds, sizes, where="post", color="#1565c0", lw=2)
    ax.plot([0] + rounds, sizes, "o", color="#1565c0")
    ax.set_xlabel("round (0: the base library)")
    ax.set_ylabel("heuristics in the library")
    ax.set_xticks([0] + rounds)
    ax.set_ylim(0, max(sizes) + 1)
    ax.grid(alpha=0.3)
    ax.set_title("The library's growth")
    figs.append((_png(fig), f"The library's size after each round: {base_size} base heuristics, then the kept ones."))
    plt.close(fig)

    lifted = [c for c in result.kept + result.rejected if "lift" in c and c.get("lift") == c.get("lift")]
    if lifted:
        fig, ax = plt.subplots(figsize=(7, 3.6))
        by_round: dict[int, list] = {}
        for c in lifted:
            by_round.setdefault(c["round"], []).append(c)
        for k, cs in by_round.items():
            for i, c in enumerate(cs):
                x = k + (i - (len(cs) - 1) / 2) * min(0.12, 0.6 / max(1, len(cs)))
                colour = _COLOURS.get(c["reason"], "#757575")
                lo, hi = c.get("lo", c["lift"]), c.get("hi", c["lift"])
                ax.errorbar([x], [c["lift"]], yerr=[[max(0.0, c["lift"] - lo)], [max(0.0, hi - c["lift"])]], fmt="o", color=colour,
                            capsize=3, label=c["reason"])
        ax.axhline(0, color="black", lw=0.8)
        handles, labels = ax.get_legend_handles_labels()
        uniq = dict(zip(labels, handles))
        ax.legend(uniq.values(), uniq.keys(), loc="best", fontsize=8)
        ax.set_xticks(sorted(by_round))
        ax.set_xlabel("round")
        ax.set_ylabel("lift in P (library + candidate − library)")
        ax.grid(alpha=0.3)
        ax.set_title("Each screened candidate's lift, with its paired interval")
        figs.append((_png(fig), "Each screened candidate's lift in the mean win rate P over the screened cells, with its paired "
                                "interval: kept (green) when the interval lies above 0, hurts (red) below 0, no lift (grey) otherwise."))
        plt.close(fig)
    return figs


def _table(head, rows, cls: str = "") -> str:
    h = "".join(f"<th>{_E(str(c))}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f'<table class="{cls}"><tr>{h}</tr>{body}</table>'


def _lift(c: dict) -> str:
    if "lift" not in c:
        return ""
    return _E(f"{c['lift']:+.3f} [{c.get('lo', float('nan')):+.3f}, {c.get('hi', float('nan')):+.3f}]")


def _fmt(c: dict, key: str, spec: str = ".3f") -> str:
    v = c.get(key)
    return format(v, spec) if isinstance(v, (int, float)) and not isinstance(v, bool) else ""


def _per_cell(per: Any) -> str:
    """A candidate's per-cell numbers (marginal.py's CandidateLift.per_cell) as a table."""
    if not isinstance(per, list) or not per:
        return ""
    rows = []
    for c in per:
        if not isinstance(c, dict):
            continue
        rows.append([_E(str(c.get("cell", ""))), _fmt(c, "without"), _fmt(c, "with"),
                     _E(f"{_fmt(c, 'lift', '+.3f')} [{_fmt(c, 'lo', '+.3f')}, {_fmt(c, 'hi', '+.3f')}]"), _fmt(c, "pick_rate")])
    return _table(("cell", "P without", "P with", "lift [interval]", "pick rate"), rows)


def _printable(text: str) -> str:
    """Control characters (a binary reply's) written as \\xNN."""
    return re.sub(r"[\x00-\x08\x0b-\x1f\x7f]", lambda m: f"\\x{ord(m.group()):02x}", text)


def _pre(text: Any) -> str:
    return f"<pre>{_E(str(text))}</pre>" if text else ""


def write_report(folder: Path, settings, result, base) -> Path:
    """Write ``folder/index.html`` from an ``EvolveResult`` (evolve.py); returns its path."""
    from hdsl.llm.evolve import REASONS

    folder = Path(folder)
    figs = _figures(result, len(base.names))
    rows = []
    for r in result.rounds:
        rej = ", ".join(f"{n} {why}" for why, n in sorted(r["rejected"].items()))
        best = r.get("best")
        rows.append([r["round"], r["asked"], r["answered"], r["accepted"], r["screened"], r["kept"], _E(rej or "—"),
                     _E(f"{best['name']} {best['lift']:+.3f} [{best['lo']:+.3f}, {best['hi']:+.3f}]") if best else "—",
                     r["requests"], f"{r['episodes']:,}", "cap reached" if r.get("cap_reached") else ""])
    rounds_table = _table(("round", "asked", "answered", "accepted", "screened", "kept", "rejected, by reason", "best lift",
                           "requests", "episodes", "note"), rows)
    kept = []
    for c in result.kept:
        per_text = _per_cell(c.get("per_cell"))
        kept.append(f"<h3>{_E(c['name'])} <small>round {c['round']}, lift {_lift(c)}, picked {c.get('pick_rate', 0):.0%}</small></h3>"
                    f"{per_text}<p>RUN/library/{_E(c['name'])}.hdsl:</p>{_pre(c.get('file_text'))}")
    rejected = []
    for c in result.rejected:
        more = _pre(c.get("diagnostics")) + _pre(c.get("text"))
        detail = _E(str(c.get("detail") or ""))
        if more:
            detail = f"<details><summary>{detail or 'source'}</summary>{more}</details>"
        rejected.append([c["round"], _E(str(c.get("name") or "—")), _E(c["reason"]), _lift(c), detail])
    reasons = _table(("reason", "what it means"), [[_E(k), _E(v)] for k, v in REASONS.items()])
    errors = []
    for k in range(1, len(result.rounds) + 1):
        d = json.loads((folder / f"round-{k:02d}" / "decisions.json").read_text(encoding="utf-8"))
        for e in d.get("errors", []):
            errors.append([k, _E(str(e.get("kind"))), _E(_printable(str(e.get("message")))[:300]), _E(_printable(str(e.get("body") or ""))[:200])])
    sc0 = folder / "round-00" / "screen.json"
    board = ""
    if sc0.exists():
        from hdsl.llm.evolve import base_cells, base_usage

        data = json.loads(sc0.read_text(encoding="utf-8"))
        use = base_usage(data.get("base") or {})
        board = _table(("heuristic", "share of the best teams' defenders"),
                       [[_E(n), f"{100 * use.get(n, 0.0):.0f}%"] for n in sorted(base.names, key=lambda n: -use.get(n, 0.0))])
        cells = base_cells(data.get("base") or {})
        if cells:
            board += _table(("cell", "P: held-out win rate of the top teams"), [[f"{r}x{b}", f"{p:.3f}"] for r, b, p in cells])
    s = settings
    shown = s.to_dict()
    shown["screen"]["cells"] = [f"{r}x{b}" for r, b in s.screen.cells]
    stopped = f" The loop stopped early: {_E(result.stopped)}." if result.stopped else ""
    fig_html = "".join(f'<figure><img src="{src}" alt="{_E(cap.split(":")[0])}"><figcaption>{_E(cap)}</figcaption></figure>' for src, cap in figs)
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>hdslc llm evolve report</title>
<style>body{{font-family:system-ui,sans-serif;margin:2em auto;max-width:1150px;padding:0 1em;color:#222}}
table{{border-collapse:collapse;margin:0.5em 0 1.5em}}td,th{{border:1px solid #ccc;padding:3px 8px;font-size:0.9em;vertical-align:top}}
th{{background:#f3f3f3}}img{{max-width:100%}}figure{{margin:1em 0;display:inline-block;vertical-align:top;max-width:48%}}
figcaption{{font-size:0.85em;color:#444}}pre{{background:#f6f6f6;padding:0.8em;overflow:auto;font-size:0.85em;white-space:pre-wrap}}
small{{color:#555;font-weight:normal}}summary{{cursor:pointer}}</style></head><body>
<h1>hdslc llm evolve</h1>
<p>Model <b>{_E(s.model)}</b>; base library {len(base.names)} heuristics ({_E(', '.join(base.names))}).
{len(result.rounds)} of {s.rounds} rounds, {s.candidates} candidates asked a round, up to {s.max_repairs} repairs each.
{result.requests} of at most {result.max_requests} HTTP requests sent; {result.episodes:,} episodes simulated by the screens.
Kept: <b>{len(result.kept)}</b>; rejected: {len(result.rejected)}.{stopped}</p>
<p>A candidate is screened by its marginal value to the library: a short Stage 1 GA ({s.screen.population} teams,
{s.screen.generations} generations, {s.screen.episodes} episodes, {s.screen.replicates} replicates) on the cells
{_E(', '.join(f'{r}x{b}' for r, b in s.screen.cells))}, with the library plus the candidate against the library alone on common
random numbers; the best teams are measured on {s.screen.heldout_episodes} held-out episodes, and the lift in P gets a
{s.screen.confidence:.0%} paired bootstrap interval. It is kept when that interval lies above 0.</p>
{fig_html}
<h2>Rounds</h2>{rounds_table}
<h2>Kept heuristics</h2>{''.join(kept) or '<p>None.</p>'}
<h2>Rejected candidates</h2>{_table(('round', 'name', 'reason', 'lift [interval]', 'detail'), rejected) if rejected else '<p>None.</p>'}
{reasons}
<h2>Failed requests</h2>{_table(('round', 'kind', 'message', 'reply (start)'), errors) if errors else '<p>None.</p>'}
<h2>The base library, measured alone before round 1</h2>{board or '<p>Not measured.</p>'}
<h2>Settings</h2>{_pre(json.dumps(shown, indent=2))}
</body></html>"""
    path = folder / "index.html"
    write_text(path, page)
    return path
