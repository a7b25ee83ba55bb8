"""03 — Render one engagement of a hand-picked team.

Builds a team of five defenders from shipped heuristics (``hdsl.team``: each
``heuristic:warehouse``, default parameters) facing three attackers, records
one episode and draws it: the launch, a later moment and an animated GIF
(``hdsl.render``, what ``hdslc sim`` writes). ``hdsl.simulate`` gives the win
rate over many episodes (examples 07 and 04).

    python examples/03_render_engagement.py [OUT_DIR]
"""

from __future__ import annotations

import hdsl
from _common import out_dir

TEAM = "predictive_interception:0, predictive_interception:1, threat_level_assessment:2, circle:3, chase:4"


def main() -> None:
    out = out_dir("03")
    blue = hdsl.compile()
    team = hdsl.team(TEAM, blue, reds=3)
    print(f"{TEAM}\n  vs 3 attackers (the shipped sinusoid attacker)")
    pic = hdsl.render(team, blue, out, seed=1)
    tr = pic.trace
    print(f"episode seed 1: {'WIN' if tr.win else 'LOSS'} after {tr.end_step * tr.dt:.1f} s, "
          f"{tr.reds_destroyed}/3 attackers destroyed, {tr.blues_lost} defenders lost")
    for p in pic.paths:
        print(f"wrote {p}")


if __name__ == "__main__":
    main()
