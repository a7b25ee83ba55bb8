"""06 — LLM round trip: prompt → answer → ingest → repair, against a local fake server.

Starts a scripted OpenAI-compatible chat server on 127.0.0.1 (it never
touches the network), then runs ``hdsl.generate`` against it: the prompt is
built from the language itself (``hdsl.prompt``), the "model" answers with one
good heuristic and one that names a parameter after a builtin (``rotate``),
the rejected one goes back with its diagnostics, and the repaired answer is
accepted. Accepted programs land in OUT_DIR with a provenance header; nothing
the model wrote is ever run as Python. Finally the accepted files are checked
and compiled with the shipped library.

    python examples/06_llm_roundtrip.py [OUT_DIR]
"""

from __future__ import annotations

import hdsl
from _common import out_dir
from hdsl.llm.fake_server import FakeChatServer, Reply

FIRST_ANSWER = """\
Here are two heuristics.

```hdsl
heuristic hover_ahead {
    param gap: float in 0.05..0.4 = 0.15
    let quarry = nearest(allocated, self.pos)
    seek target + unit(quarry.pos - target) * gap
}
```

```hdsl
heuristic swing_chase {
    param rotate: float in -1.0..1.0 = 0.3
    let quarry = nearest(allocated, self.pos)
    seek self.pos + rotate(quarry.pos - self.pos, rotate)
}
```
"""

REPAIRED = """\
```hdsl
heuristic swing_chase {
    param swing: float in -1.0..1.0 = 0.3
    let quarry = nearest(allocated, self.pos)
    seek self.pos + rotate(quarry.pos - self.pos, swing)
}
```
"""


def main() -> None:
    out = out_dir("06")
    prompt = hdsl.prompt(n=2)
    print(f"prompt: {len(prompt):,} characters; it states the reserved names: {'Reserved names' in prompt}")
    with FakeChatServer([Reply(FIRST_ANSWER), Reply(REPAIRED)]) as server:
        report = hdsl.generate(server.base_url, "fake-model", out, n=2, max_repairs=1)
        asked = len(server.requests)
    print(f"{asked} requests; outcomes:")
    for o in report.outcomes:
        print(f"  round {o.round}: {o.status:9s} {o.name or '?'}  {o.reason}")
        if o.status == "rejected":
            print("    " + o.rendered_local.splitlines()[0])
    accepted = [o.path for o in report.accepted]
    print(f"accepted files: {accepted}")
    lib = hdsl.load(accepted, builtin=True)
    assert lib.ok, lib.report()
    print(f"they check and compile with the shipped library: {lib.compile()}")


if __name__ == "__main__":
    main()
