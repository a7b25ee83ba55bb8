"""Plots and the report page. matplotlib (Agg) only; nothing here simulates."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from hdsl.runtime.storage import write_text, _write_bytes


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    _write_bytes(Path(path), buf.getvalue())
    _plt().close(fig)


def heatmap(ax, values, row_labels, col_labels, title, vmin=0.0, vmax=1.0, fmt="{:.2f}"):
    values = np.asarray(values, float)
    im = ax.imshow(values, origin="lower", cmap="viridis", vmin=vmin, vmax=vmax, aspect="auto")
    ax.set_xticks(range(len(col_labels)), [str(c) for c in col_labels])
    ax.set_yticks(range(len(row_labels)), [str(r) for r in row_labels])
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            if np.isfinite(values[i, j]):
                ax.text(j, i, fmt.format(values[i, j]), ha="center", va="center", fontsize=7,
                        color="white" if values[i, j] < 0.6 * vmax else "black")
    ax.set_title(title, fontsize=9)
    return im


def stage1_plots(cfg, result, out_dir: Path) -> list[Path]:
    """Figure 3: win rate over blues x reds, random population vs after the GA
    (top-10% mean and best), and a learning curve per cell."""
    plt = _plt()
    out_dir = Path(out_dir)
    r0, r1 = cfg.stage1.reds
    b0, b1 = cfg.stage1.blues
    reds, blues = list(range(r0, r1 + 1)), list(range(b0, b1 + 1))
    grids = {k: np.full((len(reds), len(blues)), np.nan) for k in ("rand_top", "rand_best", "ga_top", "ga_best")}
    for (r, b), res in result["results"].items():
        i, j = r - r0, b - b0
        grids["rand_top"][i, j] = res["random"]["top10_mean"]
        grids["rand_best"][i, j] = res["random"]["best"]
        grids["ga_top"][i, j] = res["final"]["top10_mean"]
        grids["ga_best"][i, j] = res["best"]["rate"]
    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8), constrained_layout=True)
    titles = ["random: top-10% mean", "random: best", "after GA: top-10% mean", "after GA: best (held-out)"]
    for ax, key, title in zip(axes, ("rand_top", "rand_best", "ga_top", "ga_best"), titles):
        im = heatmap(ax, grids[key], reds, blues, title)
        ax.set_xlabel("blues")
        ax.set_ylabel("reds")
    fig.colorbar(im, ax=axes, shrink=0.8, label="win rate")
    paths = [out_dir / "heatmaps.png"]
    _save(fig, paths[0])
    # learning curves
    n = len(result["results"])
    cols = min(8, len(blues))
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 1.8 * rows + 0.4), squeeze=False, sharey=True, constrained_layout=True)
    for ax in axes.flat:
        ax.set_visible(False)
    for k, ((r, b), res) in enumerate(sorted(result["results"].items())):
        ax = axes.flat[k]
        ax.set_visible(True)
        g = [c["generation"] for c in res["curve"]]
        ax.plot(g, [c["best"] for c in res["curve"]], label="best")
        ax.plot(g, [c["mean"] for c in res["curve"]], label="mean")
        ax.set_title(f"{r}R×{b}B", fontsize=8)
        ax.set_ylim(0, 1.05)
        ax.tick_params(labelsize=6)
    axes.flat[0].legend(fontsize=6)
    fig.suptitle("Stage 1 learning curves (GA fitness, training episodes)", fontsize=9)
    paths.append(out_dir / "learning_curves.png")
    _save(fig, paths[1])
    return paths


__all__ = ["heatmap", "stage1_plots", "write_text"]


# ---------------------------------------------------------------- the pipeline report


METHOD_LABELS = {"random": "random", "ga": "GA baseline", "ga_matched": "GA, matched budget",
                 "stage3": "Stage 3", "stage4": "Stage 4"}
FIG5_METHODS = ("ga", "stage3", "stage4")

# Every number the paper quotes for the large scenarios: (what, method, statistic, R, B/R or None = best over the row, value, relation).
PAPER_NUMBERS = (
    ("GA baseline, best", "ga", "best", 10, 1.5, 0.328, "="),
    ("Stage 3, best", "stage3", "best", 20, 1.5, 0.69, "="),
    ("GA baseline, best", "ga", "best", 20, 1.5, 0.13, "="),
    ("Stage 3, best", "stage3", "best", 30, 1.3, 0.17, "="),
    ("Stage 3, top-10% mean", "stage3", "top10_mean", 20, 1.3, 0.22, "="),
    ("Stage 4, top-10% mean", "stage4", "top10_mean", 20, 1.3, 0.45, "="),
    ("Stage 4, best", "stage4", "best", 10, 1.3, 0.80, ">"),
    ("Stage 4, best (best B/R at R = 30)", "stage4", "best", 30, None, 0.52, "="),
)


def _pick_scenario(results: dict, scenario: tuple[int, int]) -> dict | None:
    """The result of the (reds, blues) scenario, else the one with those reds and the most blues, else the most blues."""
    res = next((v for v in results.values() if (v["reds"], v["blues"]) == tuple(scenario)), None)
    if res is None and results:
        res = max(results.values(), key=lambda v: (v["reds"] == scenario[0], v["blues"]))
    return res


def pipeline_heatmaps(cfg, results: dict, out_dir: Path) -> Path:
    """Figure 5: rows = reds R, columns = B/R; top row of panels the top-10% mean,
    bottom row the best; GA baseline | Stage 3 | Stage 4; held-out win rates in the cells."""
    plt = _plt()
    reds, ratios = list(cfg.pipeline.reds), list(cfg.pipeline.ratios)
    w = max(3.0, 0.62 * len(ratios) + 1.2)
    h = max(1.8, 0.5 * len(reds) + 1.1)
    fig, axes = plt.subplots(2, 3, figsize=(3 * w + 1.2, 2 * h + 0.8), squeeze=False, constrained_layout=True)
    im = None
    for col, key in enumerate(FIG5_METHODS):
        for row, (stat, label) in enumerate((("top10_mean", "top-10% mean"), ("best", "best"))):
            grid = np.full((len(reds), len(ratios)), np.nan)
            for (r, x), res in results.items():
                grid[reds.index(r), ratios.index(x)] = res["methods"][key][stat]
            ax = axes[row, col]
            im = heatmap(ax, grid, reds, [f"{x:g}" for x in ratios], f"{METHOD_LABELS[key]}: {label}")
            ax.set_xlabel("B/R", fontsize=8)
            ax.set_ylabel("R (reds)", fontsize=8)
            ax.tick_params(labelsize=7)
    fig.colorbar(im, ax=axes, shrink=0.8, label="held-out win rate")
    path = Path(out_dir) / "fig5_heatmaps.png"
    _save(fig, path)
    return path


def _cooc_panel(ax, teams, names, title):
    n = len(names)
    freq = np.zeros(n)
    co = np.zeros((n, n))
    for team in teams:
        present = sorted(set(int(h) for h in team))
        for h in team:
            freq[int(h)] += 1
        for a in present:
            for b in present:
                if a < b:
                    co[a, b] += 1
    angles = np.pi / 2 - np.linspace(0, 2 * np.pi, n, endpoint=False)
    xy = np.stack([np.cos(angles), np.sin(angles)], 1)
    if co.max() > 0:
        for a in range(n):
            for b in range(a + 1, n):
                if co[a, b] > 0:
                    ax.plot(*xy[[a, b]].T, color="#555", lw=0.4 + 5 * co[a, b] / co.max(), alpha=0.55, zorder=1)
    size = 20 + 700 * freq / max(freq.max(), 1)
    ax.scatter(xy[:, 0], xy[:, 1], s=size, c=np.where(freq > 0, "#1f5fbf", "#dddddd"), zorder=2)
    for i in range(n):
        c = xy[i, 0]
        ha = "left" if c > 0.2 else "right" if c < -0.2 else "center"
        ax.text(*(xy[i] * 1.16), f"#{i}", ha=ha, va="center", fontsize=8, fontweight="bold" if freq[i] > 0 else "normal")
    ax.set_xlim(-1.45, 1.45)
    ax.set_ylim(-1.3, 1.3)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title, fontsize=9)


def figure6(run_dir: Path, results: dict, names, out_dir: Path, cell=(4, 7), scenario=(10, 15)) -> Path | None:
    """Figure 6: heuristic co-occurrence in the top-10% chromosomes (node size = how often a heuristic is used,
    edge width = how many teams use both), numbered from 0: (a) the Stage 1 GA's final population in one small
    cell, (b) the GA baseline and (c) Stage 4 in one large scenario."""
    from hdsl.runtime.storage import read_arrays

    plt = _plt()
    panels = []
    ckpt = Path(run_dir) / "stage1" / f"cell_r{cell[0]}b{cell[1]}" / "checkpoint.npz"
    if ckpt.exists():
        arrays, _ = read_arrays(ckpt)
        fit = np.asarray(arrays["fitness"])
        top = np.argsort(-fit, kind="stable")[: max(1, int(np.ceil(0.1 * len(fit))))]
        panels.append((arrays["pop_hid"][top].tolist(), f"(a) Stage 1 GA, {cell[0]}R v {cell[1]}B"))
    res = _pick_scenario(results, scenario)
    if res is not None:
        tag = f"{res['reds']}R v {res['blues']}B"
        panels.append((res["methods"]["ga"]["top_heuristics"], f"(b) GA baseline, {tag}"))
        panels.append((res["methods"]["stage4"]["top_heuristics"], f"(c) Stage 4, {tag}"))
    if not panels:
        return None
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.6), squeeze=False, constrained_layout=True)
    for ax, (teams, title) in zip(axes[0], panels):
        _cooc_panel(ax, teams, names, title)
    legend = "   ".join(f"#{i}\u00a0{n}" for i, n in enumerate(names))  # no-break space: an entry never splits
    fig.text(0.5, -0.02, "\n".join(_wrap(legend, 150)), ha="center", va="top", fontsize=7)
    path = Path(out_dir) / "fig6_cooccurrence.png"
    _save(fig, path)
    return path


def _wrap(text: str, width: int) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width, break_long_words=False, break_on_hyphens=False)


def learning_curve(results: dict, stage1_episodes: int, out_dir: Path, scenario=(10, 15)) -> Path | None:
    """The learning curve in one large scenario: the GA baseline alone against Stages 1-4, on training episodes,
    by simulated episodes, in two panels. Stage 1 is spent once for every scenario of the grid, so on the left,
    every episode counted, Stages 1-4 start at this scenario's share of it (shaded); that share is often many
    times the baselines' whole budget, which squeezes their curves against 0. The right panel counts only the
    episodes spent in this scenario (Stage 1's share left out), on which every curve can be read."""
    plt = _plt()
    from matplotlib.ticker import FuncFormatter

    res = _pick_scenario(results, scenario)
    if res is None:
        return None
    share = stage1_episodes / max(1, len(results))
    fig, (whole, own) = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True, constrained_layout=True,
                                     gridspec_kw={"width_ratios": [1, 1.25]})
    whole.axvspan(0, share, color="#e8eef8", zorder=0)
    whole.text(share / 2, 0.97, f"Stage 1\n(1/{len(results)} of {stage1_episodes:,})", ha="center", va="top", fontsize=7, color="#345")
    for ax, offset in ((whole, share), (own, 0.0)):
        xs = [offset + x["episodes"] for x in res["rounds"]]
        ax.plot(xs, [x["best"] for x in res["rounds"]], "o-", color="#1f5fbf", label="Stages 1-4: round's best")
        ax.plot(xs, [x["top10"] for x in res["rounds"]], "o--", color="#1f5fbf", label="Stages 1-4: round's top-10%")
        for key, label, color in (("ga_curve", "GA baseline", "#c0392b"), ("flat_ga_curve", "GA, matched budget", "#e69f00")):
            c = res.get(key) or []
            if c:
                ax.plot([x["episodes"] for x in c], [x["best"] for x in c], "-", color=color, label=f"{label}: best")
                ax.plot([x["episodes"] for x in c], [x["top10"] for x in c], "--", color=color, label=f"{label}: top-10%")
        ax.set_xlim(0, None)
        ax.set_ylim(0, 1.02)
        ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:,.0f}"))  # 48,000, as the page writes it
    whole.set_xlabel("simulated episodes, Stage 1's share included")
    own.set_xlabel("simulated episodes in this scenario (Stage 1's share left out)")
    whole.set_ylabel("training win rate")
    whole.set_title("(a) every episode counted", fontsize=9)
    own.set_title("(b) this scenario's episodes only", fontsize=9)
    fig.suptitle(f"Learning curve, {res['reds']}R v {res['blues']}B", fontsize=10)
    own.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    path = Path(out_dir) / "learning_curve.png"
    _save(fig, path)
    return path


def engagement_figures(paths, tr, reds: int, blues: int) -> list[tuple[Path, str]]:
    """Captions for render.render_all's pictures of one episode of Stage 4's best team: the launch, a later
    moment and the animation, each its own (told apart by the names render_all gives them)."""
    from hdsl.runtime import render

    where = (f"Stage 4's best team at {reds}R v {blues}B (blue: defenders, red: attackers), on an episode outside "
             f"every training, validation and held-out set")
    t, last = render.later_step(tr), render.end_step(tr)
    out = []
    for p in paths:
        p = Path(p)
        if p.name.endswith("_launch.png"):
            cap = f"One engagement of {where}: the launch (t = 0), with each attacker's path over the episode dashed."
        elif p.name.endswith("_later.png"):
            cap = (f"The same engagement at t = {t * tr.dt:.1f} s (step {t} of {last}, 60% of the way through); "
                   f"destroyed drones are muted.")
        elif p.suffix == ".gif":
            end = render.CAUSES.get(int(tr.cause), "")
            cap = f"The same engagement animated, from the launch to its end at t = {last * tr.dt:.1f} s" + (f" ({end})." if end else ".")
        else:
            cap = f"One engagement of {where}."
        out.append((p, cap))
    return out


def paper_rows(results: dict) -> list[dict]:
    """The paper's quoted numbers beside this run's (held-out, 95% Wilson intervals); '—' where not run."""
    rows = []
    for what, key, stat, r, ratio, value, rel in PAPER_NUMBERS:
        cands = [(x, v) for (rr, x), v in results.items() if rr == r and (ratio is None or abs(x - ratio) < 1e-9)]
        ours, where = None, "—"
        if cands:
            x, v = max(cands, key=lambda kv: kv[1]["methods"][key][stat])
            m = v["methods"][key]
            ci = m["best_ci95"] if stat == "best" else m["top10_ci95"]
            ours = {"value": round(float(m[stat]), 3), "ci95": [round(float(c), 3) for c in ci]}
            where = f"R={r}, B/R={x:g}"
        rows.append({"what": what, "scenario": f"R={r}, B/R={ratio:g}" if ratio is not None else f"R={r}, best B/R",
                     "paper": f"{'> ' if rel == '>' else ''}{value:g}", "hdsl": ours, "hdsl_scenario": where})
    return rows


def _fmt_ci(v, ci) -> str:
    return f"{float(v):.3f} [{float(ci[0]):.3f}, {float(ci[1]):.3f}]"


def comparison_matrix(results: dict) -> str:
    """The paired comparisons as one HTML table row per scenario and one column per pair of methods: each cell
    `+0.120 > / +0.250 >`, the difference in the top-10% mean and in the best with their verdicts, shaded
    green where both lie above 0, red where either lies below."""
    import html

    e = html.escape
    pairs = []
    for res in results.values():
        for pair in res["comparisons"]:
            if pair not in pairs:
                pairs.append(pair)

    def label(pair):
        a, b = pair.split("-")
        return f"{METHOD_LABELS[a]} − {METHOD_LABELS[b]}"

    head = "<tr><th>R</th><th>B</th><th>B/R</th>" + "".join(f"<th>{e(label(p))}</th>" for p in pairs) + "</tr>"
    body = []
    for (r, x), res in sorted(results.items()):
        cells = []
        for pair in pairs:
            c = res["comparisons"].get(pair)
            if c is None:
                cells.append("<td>—</td>")
                continue
            verdicts = (c["top10"]["verdict"], c["best"]["verdict"])
            cls = ' class="lt"' if "<" in verdicts else ' class="gt"' if verdicts == (">", ">") else ""
            text = f"{c['top10']['diff']:+.3f} {verdicts[0]} / {c['best']['diff']:+.3f} {verdicts[1]}"
            cells.append(f"<td{cls}>{e(text)}</td>")
        body.append(f"<tr><td>{r}</td><td>{res['blues']}</td><td>{x:g}</td>{''.join(cells)}</tr>")
    return f'<table class="matrix">{head}{"".join(body)}</table>'


def index_html(cfg, results: dict, names, figures: list[tuple[Path, str]], out_dir: Path, summary_rows: list[dict],
               wall_s: float, budgets: dict) -> Path:
    """A single page: every figure with a caption, the held-out numbers, the paired comparisons, the paper's
    numbers beside ours, the budgets, and the resolved config. Every number is a plain decimal."""
    import html
    import json as _json

    e = html.escape
    out_dir = Path(out_dir)
    pc = cfg.pipeline

    def table(head, rows):
        h = "".join(f"<th>{e(str(c))}</th>" for c in head)
        body = "".join("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in row) + "</tr>" for row in rows)
        return f"<table><tr>{h}</tr>{body}</table>"

    summary = table(("R", "B", "B/R", "method", "top-10% mean [95% CI]", "best [95% CI]", "episodes spent"),
                    [(r["reds"], r["blues"], f"{r['B/R']:g}", r["method"], _fmt_ci(r["top10"], r["top10_ci95"]),
                      _fmt_ci(r["best"], r["best_ci95"]), f"{r['budget_episodes']:,}") for r in summary_rows])
    comp_rows = []
    for (r, x), res in results.items():
        for pair, c in res["comparisons"].items():
            a, b = pair.split("-")
            comp_rows.append((r, res["blues"], f"{x:g}", f"{METHOD_LABELS[a]} − {METHOD_LABELS[b]}",
                              f"{c['top10']['diff']:+.3f} [{c['top10']['ci95'][0]:+.3f}, {c['top10']['ci95'][1]:+.3f}] {c['top10']['verdict']}",
                              f"{c['best']['diff']:+.3f} [{c['best']['ci95'][0]:+.3f}, {c['best']['ci95'][1]:+.3f}] {c['best']['verdict']}"))
    comparisons = table(("R", "B", "B/R", "difference", "top-10% mean", "best"), comp_rows)
    matrix = comparison_matrix(results)
    held = sum(bool(res.get("ordering_holds")) for res in results.values())
    quoted = paper_rows(results)
    if any(p["hdsl"] for p in quoted):
        paper = table(("number", "paper's scenario", "paper", "hdsl [95% CI]", "hdsl's scenario"),
                      [(p["what"], p["scenario"], p["paper"], _fmt_ci(p["hdsl"]["value"], p["hdsl"]["ci95"]) if p["hdsl"] else "not run",
                        p["hdsl_scenario"]) for p in quoted])
    else:  # a table of "not run" rows would read as results; say which scenarios the paper quotes instead
        reds = sorted({n[3] for n in PAPER_NUMBERS})
        paper = (f"<p>This run has none of the scenarios the paper quotes numbers for (reds {', '.join(map(str, reds))}); "
                 "a run of the <code>grid</code> preset has them all.</p>")
    budget = table(("what", "simulated episodes"), [(k, f"{v:,}") for k, v in budgets.items()])
    figs = "".join(
        f'<figure><img src="{e(str(p.relative_to(out_dir)))}" alt="{e(cap.split(".")[0])}"><figcaption>{e(cap)}</figcaption></figure>'
        for p, cap in figures if p and Path(p).exists())
    legend = "".join(f"<li>#{i} {e(n)}</li>" for i, n in enumerate(names))  # the figures' numbers; the list adds none
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>hdsl run report</title>
<style>body{{font-family:system-ui,sans-serif;margin:2em auto;max-width:1200px;padding:0 1em;color:#222}}
table{{border-collapse:collapse;margin:0.5em 0 1.5em}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right;font-size:0.9em}}
th{{background:#f3f3f3}}img{{max-width:100%}}figure{{margin:1.5em 0}}figcaption{{font-size:0.9em;color:#444;max-width:60em}}
pre{{background:#f6f6f6;padding:1em;overflow:auto}}ul.h{{columns:3;list-style:none;padding-left:1em}}
td.gt{{background:#dff0d8}}td.lt{{background:#f8dcdc}}td.m{{text-align:left}}details{{margin:0 0 1.5em}}summary{{cursor:pointer}}</style></head><body>
<h1>hdsl run report</h1>
<p>Wall-clock {wall_s:.0f} s (this invocation's: a resumed run counts only its own time). Every win rate below is measured on {pc.heldout_episodes} held-out episodes per scenario,
the same episodes for every method. Each method's best and top-10% were chosen before that: shortlisted on the episodes it
was trained on, then raced on validation episodes shared by every method ({pc.validation_episodes} a pass, three passes),
so no number here is picked on the episodes that report it. Brackets are 95% Wilson intervals.</p>
<h2>Held-out win rates</h2>{summary}
<h2>Paired comparisons</h2>
<p>Differences between methods on the same held-out episodes, with 95% paired bootstrap intervals ({pc.bootstrap} resamples
of episodes): &gt; the interval lies above 0, &lt; below 0, ≈ it contains 0. The ordering Stage 4 ≥ Stage 3 &gt; GA baseline
≥ random holds, on both statistics, in {held} of {len(results)} scenarios. One row per scenario, each cell
the difference in win rate, top-10% mean / best, and its verdict; the intervals are in the full table below it.</p>{matrix}
<details><summary>All {len(comp_rows)} comparisons, with their 95% intervals</summary>{comparisons}</details>
<h2>The paper's numbers beside this run's</h2>
<p>The paper publishes no simulator constants, so absolute values can differ: this simulator's constants are calibrated so
that the small cells are neither trivial nor hopeless (docs/simulator.md). The shape of the result is what should match.</p>{paper}
<h2>Budgets</h2>{budget}
<h2>Figures</h2>{figs}
<h2>Heuristics (numbered from 0, as in the figures)</h2><ul class="h">{legend}</ul>
<h2>Config</h2><pre>{e(_json.dumps(cfg.to_dict(), indent=2))}</pre>
</body></html>"""
    path = out_dir / "index.html"
    write_text(path, page)
    return path


__all__ = ["METHOD_LABELS", "PAPER_NUMBERS", "comparison_matrix", "engagement_figures", "figure6", "heatmap", "index_html",
           "learning_curve", "paper_rows",
           "pipeline_heatmaps", "stage1_plots", "write_text"]
