"""The scripted model of the evolve tests: a pure function of the request, so a
resumed run (another server, another port) gets the same replies as an
uninterrupted one.

Round 1's answer: a helpful heuristic (lead_nearest), a harmful one (run_away:
it flies away from the fight), one that does not check (ring_hold: an unknown
builtin; its repair checks), a duplicate of the base library (my_straight, the
shipped `straight` renamed) and a Python block, whose repair request is
answered with bytes that are not text at all.

Round 2's answer: a renamed copy of lead_nearest (a duplicate of the kept
heuristic), two identical new programs under two names (twin_a, twin_b: the
second a duplicate of the first), and one that never checks (broken_forever:
its first repair is still wrong, its second reply is JSON with no text).

The base library of these tests is `straight` and `circle`, which almost never
win on the tiny cells screened: a heuristic that intercepts helps there.
"""

from __future__ import annotations

import json

from hdsl.llm.fake_server import Reply

LEAD = """# Lead the nearest attacker: aim where it will be when I get there.
heuristic lead_nearest {
    param lead: float in 0.0..2.0 = 1.0

    let q = nearest(allocated, self.pos)
    let eta = dist(self.pos, q.pos) / max(self.max_speed, 1e-6)

    seek q.pos + q.vel * eta * lead
}"""

RUN_AWAY = """# Run away: fly far from the target, away from the fight.
heuristic run_away {
    param far: float in 1.0..3.0 = 2.0

    seek self.spawn_pos * far + vec(0.0, 3.0)
}"""

RING_BROKEN = """# Dive at the attacker closest to the target.
heuristic ring_hold {
    param gain: float in 0.5..1.5 = 1.0
    let q = closest(allocated, target)
    seek target + (q.pos - target) * gain
}"""

RING_FIXED = RING_BROKEN.replace("closest(allocated, target)", "argmin(allocated, dist(it.pos, target))")

MY_STRAIGHT = """# My own idea: fly straight on.
heuristic my_straight {
    param bend: float in -3.14159..3.14159 = 0.0
    move from_angle(self.spawn_heading + bend) * self.max_speed
}"""

PYTHON = """def interceptor(obs):
    import numpy as np
    return np.zeros(2)"""

GARBAGE = b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\x00\xff\xfe binary, not a chat completion"

LEAD_COPY = """# Intercept: a new idea (it is lead_nearest again).
heuristic lead_copy {
    param lead: float in 0.0..2.0 = 1.0
    let q = nearest(allocated, self.pos)
    let eta = dist(self.pos, q.pos) / max(self.max_speed, 1e-6)
    seek q.pos + q.vel * eta * lead
}"""

TWIN_A = """# Chase the nearest attacker.
heuristic twin_a {
    param gain: float in 0.5..1.5 = 1.0
    let q = nearest(allocated, self.pos)
    seek self.pos + (q.pos - self.pos) * gain
}"""

TWIN_B = TWIN_A.replace("twin_a", "twin_b").replace("# Chase the nearest attacker.", "# Go for the closest red.")

BROKEN = """# Guard my spawn point.
heuristic broken_forever {
    seek self.position
}"""

STILL_BROKEN = BROKEN.replace("self.position", "self.posn")

NO_TEXT = json.dumps({"id": "x", "object": "chat.completion",
                      "choices": [{"index": 0, "message": {"role": "assistant", "content": None}, "finish_reason": "stop"}]}).encode()


def block(text: str, lang: str = "hdsl") -> str:
    return f"```{lang}\n{text}\n```\n"


ROUND_1 = ("Here are five ideas.\n\n" + block(LEAD) + "\n" + block(RUN_AWAY) + "\n" + block(RING_BROKEN) + "\n"
           + block(MY_STRAIGHT) + "\nAnd one in Python:\n\n" + block(PYTHON, "python"))
ROUND_2 = "Round two.\n\n" + block(LEAD_COPY) + "\n" + block(TWIN_A) + "\n" + block(TWIN_B) + "\n" + block(BROKEN)


def reply(request: dict, n: int = 0) -> Reply:
    """The scripted reply to one chat request (n, the request count, is not used)."""
    msgs = (request or {}).get("messages") or []
    last = msgs[-1]["content"] if msgs else ""
    if len(msgs) == 2:  # a round's first request: the prompt
        if "This is round 1 of" in last:
            return Reply(ROUND_1)
        if "This is round 2 of" in last:
            return Reply(ROUND_2)
        return Reply("I have no more ideas.")
    if "Python, not hdsl" in last:
        return Reply(raw=GARBAGE)
    if "`ring_hold`" in last:
        return Reply("Fixed:\n\n" + block(RING_FIXED))
    if "`broken_forever`" in last:
        return Reply(raw=NO_TEXT) if "still does not pass" in last else Reply(block(STILL_BROKEN))
    return Reply(status=400, raw=b'{"error": {"message": "unexpected request"}}')


#: The verdicts of the stub screen (tests that check the loop, not the simulator).
STUB = {"lead_nearest": ("helps", 0.30), "ring_hold": ("helps", 0.20), "run_away": ("hurts", -0.10), "twin_a": ("no-lift", 0.01)}


class StubScreen:
    """A stand-in for marginal_screen: fixed verdicts by name, and a record of its calls."""

    def __init__(self, verdicts=None):
        self.verdicts = dict(STUB if verdicts is None else verdicts)
        self.calls: list[tuple[list[str], list[str]]] = []

    def __call__(self, table, base, candidates, sim, red_table, settings, progress=None):
        self.calls.append((list(base), list(candidates)))
        assert set(base) | set(candidates) <= set(table.names)
        cells = [{"cell": f"{r}x{b}", "reds": r, "blues": b, "top10": 0.1 * (i + 1), "usage": {}} for i, (r, b) in enumerate(settings.cells)]
        out = []
        for c in candidates:
            verdict, lift = self.verdicts.get(c, ("no-lift", 0.0))
            half = 0.05
            out.append({"name": c, "lift": lift, "lo": lift - half, "hi": lift + half, "pick_rate": 0.5 if verdict == "helps" else 0.1,
                        "verdict": verdict, "per_cell": [{"cell": x["cell"], "with": 0.2, "without": 0.1, "lift": lift} for x in cells]})
        usage = {n: round(1 / len(base), 6) for n in base}
        return {"base": {"names": list(base), "usage": usage, "cells": cells, "top10": 0.1}, "candidates": out, "episodes": 100 * (1 + len(candidates))}


if __name__ == "__main__":  # serve this script on 127.0.0.1 (docs/llm.md's measured run): python tests/llm/evolve_script.py PORT
    import sys
    import time

    from hdsl.llm.fake_server import FakeChatServer

    with FakeChatServer(reply, port=int(sys.argv[1]) if len(sys.argv) > 1 else 8765) as server:
        print(f"serving the scripted model at {server.base_url}", flush=True)
        while True:
            time.sleep(3600)
