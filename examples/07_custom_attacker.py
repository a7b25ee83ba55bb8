"""07 — A custom attacker: write one, compile it, pit the shipped defenders against it.

Attackers are ``.hdsl`` programs too (``attacker NAME { ... }``). This one
flies a dog-leg: it first heads for a point beside the target (a random
bearing offset drawn at launch), then turns in. The same team of defenders is
simulated against the shipped sinusoid attacker and against the dog-leg, on the
same episodes (the same launches), and the win rates are compared.

    python examples/07_custom_attacker.py [OUT_DIR]
"""

from __future__ import annotations

import hdsl
from _common import out_dir

DOGLEG = """\
# Fly at a point beside the target until close to it, then straight in.
attacker dogleg {
    draw side = uniform(-0.35, 0.35)
    draw axis = unit(self.spawn_pos - target)

    let offset = target + perp(axis) * side
    let close = dist(self.pos, target) < 0.3
    let aim = if close then target else offset

    move unit(aim - self.pos) * self.speed
}
"""

TEAM = "predictive_interception:0, predictive_interception:1, zone_defense:2, circle:3"


def main() -> None:
    out = out_dir("07")
    path = out / "dogleg.hdsl"
    path.write_text(DOGLEG, encoding="utf-8")
    dogleg = hdsl.compile([path], kind="attacker")
    print(dogleg)
    blue = hdsl.compile()
    team = hdsl.team(TEAM, blue, reds=3)
    for name, red in (("sinusoid (shipped)", hdsl.attacker("sinusoid")), ("dogleg (custom)", dogleg)):
        res = hdsl.simulate(team, blue, red=red, episodes=48, seed=5)
        print(f"{TEAM}\n  vs 3 x {name}: won {res.wins}/{res.episodes} ({res.win_rate:.0%}), "
              f"mean attackers destroyed {float(res.outcomes.reds_destroyed.mean()):.2f}")
    print(f"the attacker's source: {path} (hdsl.render(team, blue, OUT, red=dogleg) draws an episode)")


if __name__ == "__main__":
    main()
