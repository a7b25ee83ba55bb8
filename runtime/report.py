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
    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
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
    fig, axes = plt.subplots(rows, cols, figsize=(2.2 * cols, 1.8 * rows), squeeze=False, sharey=True)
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


METHODS = (("flat_ga", "GA baseline"), ("stage3", "Stage 3"), ("stage4", "Stage 4"))


def pipeline_heatmaps(cfg, results: dict, out_dir: Path) -> Path:
    """Figure 5: rows = reds, columns = B/R ratio; GA baseline | Stage 3 | Stage 4; top-10% mean and best."""
    plt = _plt()
    reds = list(cfg.pipeline.reds)
    ratios = list(cfg.pipeline.ratios)
    fig, axes = plt.subplots(2, 3, figsize=(3.2 * 3 + 1, 1.3 * len(reds) * 2 + 2), squeeze=False)
    for col, (key, title) in enumerate(METHODS):
        for row, (stat, label) in enumerate((("top10_mean", "top-10% mean"), ("best", "best"))):
            grid = np.full((len(reds), len(ratios)), np.nan)
            for (r, ratio), res in results.items():
                grid[reds.index(r), ratios.index(ratio)] = res["methods"][key][stat]
            im = heatmap(axes[row, col], grid, reds, ratios, f"{title}: {label}")
            axes[row, col].set_xlabel("B/R")
            axes[row, col].set_ylabel("reds")
    fig.colorbar(im, ax=axes, shrink=0.7, label="held-out win rate")
    path = Path(out_dir) / "heatmaps.png"
    _save(fig, path)
    return path


def cooccurrence(results: dict, names, out_dir: Path) -> list[Path]:
    """Figure 6: heuristic co-occurrence in the top-10% chromosomes of each method
    (node size = frequency, edge width = co-occurrence count), circle layout."""
    plt = _plt()
    paths = []
    for (r, ratio), res in results.items():
        fig, axes = plt.subplots(1, 2, figsize=(10, 5))
        for ax, key, title in ((axes[0], "stage3", "Stage 3"), (axes[1], "stage4", "Stage 4")):
            teams = res["methods"][key].get("top_heuristics", [])
            n = len(names)
            freq = np.zeros(n)
            co = np.zeros((n, n))
            for team in teams:
                present = sorted(set(team))
                for h in team:
                    freq[h] += 1
                for i in present:
                    for j in present:
                        if i < j:
                            co[i, j] += 1
            angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
            xy = np.stack([np.cos(angles), np.sin(angles)], 1)
            if co.max() > 0:
                for i in range(n):
                    for j in range(i + 1, n):
                        if co[i, j] > 0:
                            ax.plot(*xy[[i, j]].T, color="#555", lw=0.5 + 5 * co[i, j] / co.max(), alpha=0.6, zorder=1)
            size = 30 + 900 * freq / max(freq.max(), 1)
            ax.scatter(xy[:, 0], xy[:, 1], s=size, c=np.where(freq > 0, "#1f5fbf", "#dddddd"), zorder=2)
            for i, name in enumerate(names):
                ax.text(*(xy[i] * 1.22), f"#{i + 1} {name}", ha="center", va="center", fontsize=7)
            ax.set_xlim(-1.7, 1.7)
            ax.set_ylim(-1.5, 1.5)
            ax.set_aspect("equal")
            ax.axis("off")
            ax.set_title(f"{title}, {r}R vs {res['blues']}B: top-10% heuristics", fontsize=9)
        path = Path(out_dir) / f"cooccurrence_R{r}_B{res['blues']}.png"
        _save(fig, path)
        paths.append(path)
    return paths


def learning_curves(results: dict, out_dir: Path) -> Path:
    """Stage 3-4 rounds against the flat GA, by simulated episodes (training win rates)."""
    plt = _plt()
    n = len(results)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.2), squeeze=False)
    for ax, ((r, ratio), res) in zip(axes[0], results.items()):
        ax.plot([x["episodes"] for x in res["rounds"]], [x["best"] for x in res["rounds"]], "o-", label="Stages 3-4: best")
        ax.plot([x["episodes"] for x in res["rounds"]], [x["top10"] for x in res["rounds"]], "o--", label="Stages 3-4: top-10%")
        c = res["flat_ga_curve"]
        ax.plot([x["episodes"] for x in c], [x["best"] for x in c], "-", label="flat GA: best")
        ax.plot([x["episodes"] for x in c], [x["top10"] for x in c], "--", label="flat GA: top-10%")
        ax.set_title(f"{r}R vs {res['blues']}B", fontsize=9)
        ax.set_xlabel("simulated episodes")
        ax.set_ylabel("training win rate")
        ax.set_ylim(0, 1.02)
    axes[0, 0].legend(fontsize=7)
    path = Path(out_dir) / "learning_curves.png"
    _save(fig, path)
    return path


def index_html(cfg, results: dict, names, images: list[Path], out_dir: Path, summary_rows: list[dict], wall_s: float) -> Path:
    """A single page with every figure, the numbers and the resolved config."""
    import html
    import json as _json

    out_dir = Path(out_dir)
    rows = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(v))}</td>" for v in row.values()) + "</tr>" for row in summary_rows)
    head = "".join(f"<th>{html.escape(k)}</th>" for k in (summary_rows[0].keys() if summary_rows else []))
    figs = "".join(
        f'<figure><img src="{html.escape(str(p.relative_to(out_dir)))}" alt="{html.escape(p.stem)}"><figcaption>{html.escape(p.stem)}</figcaption></figure>'
        for p in images if p.exists())
    legend = "".join(f"<li>#{i + 1} {html.escape(n)}</li>" for i, n in enumerate(names))
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>hdsl run report</title>
<style>body{{font-family:system-ui,sans-serif;margin:2em;max-width:1200px}}table{{border-collapse:collapse}}
td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}}img{{max-width:100%}}figure{{margin:1em 0}}
pre{{background:#f6f6f6;padding:1em;overflow:auto}}</style></head><body>
<h1>hdsl run report</h1>
<p>Wall-clock: {wall_s:.0f} s. Every win rate is re-evaluated on {cfg.pipeline.heldout_episodes} fresh held-out episodes;
brackets are 95% Wilson intervals.</p>
<h2>Summary</h2><table><tr>{head}</tr>{rows}</table>
<h2>Figures</h2>{figs}
<h2>Heuristics</h2><ol>{legend}</ol>
<h2>Config</h2><pre>{html.escape(_json.dumps(cfg.to_dict(), indent=2))}</pre>
</body></html>"""
    path = out_dir / "index.html"
    write_text(path, page)
    return path
