"""04 — Stage 1 on one cell: a genetic algorithm evolves a small team.

Runs the Stage 1 GA (``hdsl.evolve``, what ``hdslc evolve`` runs) on the one
cell of 2 attackers against 3 defenders, with a small budget set through
``--set``-style overrides, then prints the learning curve, the best team in
words and its held-out win rate. The run directory is resumable: run the
example again with the same OUT_DIR and it returns at once.

    python examples/04_ga_one_cell.py [OUT_DIR]
"""

from __future__ import annotations

import hdsl
from _common import out_dir

OVERRIDES = [
    "ga.population=24", "ga.generations=4", "ga.episodes=16",
    "stage1.reds=[2, 2]", "stage1.blues=[3, 3]",
    "stage1.library=4", "stage1.reeval_episodes=32", "stage1.table_episodes=64",
    # the later stages are not run here, but the config must still describe a feasible
    # pipeline over these cells: 4 attackers as two 2-red groups with 3 defenders each
    "pipeline.reds=[4]", "pipeline.ratios=[1.5]",
]


def main() -> None:
    out = out_dir("04")
    cfg = hdsl.config("quick", overrides=OVERRIDES, seed=3)

    # Each generation is scored on its own fresh episodes (a new sample every generation), so
    # "best" is the best team on that generation's episodes: it can fall from one generation to
    # the next by sampling noise alone, without the GA having lost its best team.
    def progress(event, **info):
        if event == "generation":
            print(f"  generation {info['generation'] + 1}/{info['generations']}: best {info['best']:.2f}, "
                  f"mean {info['mean']:.2f} (on this generation's own {cfg.ga.episodes} episodes per team)")

    result = hdsl.evolve(cfg, out, progress=progress)
    cell = result["results"][(2, 3)]
    best = cell["best"]
    print(f"random population, top 10%: {cell['random']['top10_mean']:.2f}; after the GA: {cell['final']['top10_mean']:.2f}")
    print(f"best team, held-out win rate {best['rate']:.2f} = {best['wins']}/{best['episodes']} episodes none of the GA saw "
          f"(95% interval {best['ci95'][0]:.2f}-{best['ci95'][1]:.2f}):")
    for agent in best["heuristics"]:
        print(f"  {agent}")
    # Stage 2 reads the same held-out count smoothed, (wins + 1) / (episodes + 2): never exactly 0 or 1.
    print(f"P(2, 3) = {result['ptable']['p'][1][2]:.3f}, the same {best['wins']}/{best['episodes']} smoothed as "
          f"({best['wins']} + 1) / ({best['episodes']} + 2), the value Stage 2 uses; run directory: {out}")


if __name__ == "__main__":
    main()
