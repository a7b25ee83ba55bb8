"""Measure the ingest / repair loop on recorded chat responses.

    python -m hdsl.llm.measure [--data tests/data/llm] [--max-repairs 2] [--json]

For each recorded response (``DATA/responses/*.md``), a fake OpenAI-compatible
server on 127.0.0.1 serves it as the model's first answer, and then serves
the scripted repair ``DATA/repairs/<response>/<candidate>-<round>.md`` for
each repair request (a reply without code when there is none). The real
``generate`` loop runs against it: extraction, checking, deduplication, the
repair messages with rendered diagnostics, the repair rounds.

What is measured, honestly: the first-time share is the share of candidates in
the recorded responses that pass the checker; the responses were written by
hand in the styles of several chat models, with their typical mistakes, not
sampled from those models. The repair share says how many rejected candidates
the loop turns into accepted files *given the scripted repairs*: it tests the
mechanics (every diagnostic reaches the model, a fix is picked up, a second
round happens when the first fix is wrong), not a model's ability to repair.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from hdsl.llm.client import ChatClient, RetryPolicy
from hdsl.llm.fake_server import FakeChatServer, Reply
from hdsl.llm.generate import generate
from hdsl.llm.ingest import ACCEPTED, DUPLICATE, IGNORED, Ingester, Provenance

NO_CODE_REPLY = "I'm sorry, I can't fix that one. Could you describe what you need differently?"


def default_data_dir() -> Path:
    return Path(__file__).resolve().parents[2] / "tests" / "data" / "llm"


@dataclass(frozen=True)
class Row:
    response: str
    candidates: int
    first_accepted: int
    first_duplicate: int
    repaired: tuple[int, ...]  # repaired[k-1]: accepted after exactly k repair rounds
    still_rejected: int
    requests: int

    def to_json(self) -> dict:
        return {"response": self.response, "candidates": self.candidates, "first_accepted": self.first_accepted,
                "first_duplicate": self.first_duplicate, "repaired_by_round": list(self.repaired),
                "still_rejected": self.still_rejected, "requests": self.requests}


def _script(response_text: str, repairs: Path):
    def script(body: dict, n: int) -> Reply:
        msgs = body.get("messages", []) if isinstance(body, dict) else []
        users = [m for m in msgs if m.get("role") == "user"]
        if len(users) <= 1:
            return Reply(response_text)
        m = re.search(r"\(candidate (\d+),", users[1]["content"])  # the first repair names the original candidate
        path = repairs / f"{m.group(1) if m else 0}-{len(users) - 1}.md"
        return Reply(path.read_text(encoding="utf-8") if path.is_file() else NO_CODE_REPLY)

    return script


def measure_one(response: Path, repairs_dir: Path, max_repairs: int) -> Row:
    text = response.read_text(encoding="utf-8")
    with FakeChatServer(_script(text, repairs_dir / response.stem)) as server:
        client = ChatClient(server.base_url, "recorded", timeout=10.0, retry=RetryPolicy(retries=0))
        ingester = Ingester(None, Provenance(str(response), "recorded"))
        report = generate(client, ingester, "(recorded)", n=5, max_repairs=max_repairs, source=response.name)
    lins = [ln for ln in report.lineages if ln.first.status != IGNORED]
    repaired = [0] * max_repairs
    for ln in lins:
        if ln.first.status not in (ACCEPTED, DUPLICATE) and ln.repaired_in:
            repaired[ln.repaired_in - 1] += 1
    return Row(
        response.stem,
        len(lins),
        sum(ln.first.status == ACCEPTED for ln in lins),
        sum(ln.first.status == DUPLICATE for ln in lins),
        tuple(repaired),
        sum(ln.final not in (ACCEPTED, DUPLICATE) for ln in lins),
        report.requests,
    )


def measure(data: Path, max_repairs: int = 2) -> list[Row]:
    responses = sorted((data / "responses").glob("*.md"))
    if not responses:
        raise FileNotFoundError(f"no recorded responses in {data / 'responses'}")
    return [measure_one(r, data / "repairs", max_repairs) for r in responses]


def _pct(a: int, b: int) -> str:
    return f"{100.0 * a / b:.0f}%" if b else "-"


def markdown(rows: list[Row]) -> str:
    """The results as a markdown table (docs/llm.md quotes it verbatim)."""
    k = len(rows[0].repaired) if rows else 0
    head = ["response", "candidates", "accepted 1st", "duplicate 1st"] + [f"+repair {i}" for i in range(1, k + 1)] + ["still rejected"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---"] + ["---:"] * (len(head) - 1)) + "|"]
    for r in rows:
        lines.append("| " + " | ".join([r.response, str(r.candidates), str(r.first_accepted), str(r.first_duplicate)]
                                       + [str(x) for x in r.repaired] + [str(r.still_rejected)]) + " |")
    c = sum(r.candidates for r in rows)
    a = sum(r.first_accepted for r in rows)
    d = sum(r.first_duplicate for r in rows)
    rep = [sum(r.repaired[i] for r in rows) for i in range(k)]
    s = sum(r.still_rejected for r in rows)
    lines.append("| " + " | ".join(["**total**", str(c), str(a), str(d)] + [str(x) for x in rep] + [str(s)]) + " |")
    cum = a + d
    shares = [f"passed the checker first time: {a + d}/{c} = {_pct(a + d, c)} ({a} new, {d} duplicates)"]
    for i, x in enumerate(rep, start=1):
        cum += x
        shares.append(f"after {i} scripted repair round{'s' * (i > 1)}: {cum}/{c} = {_pct(cum, c)}")
    return "\n".join(lines) + "\n\n" + "; ".join(shares) + "."


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hdsl.llm.measure", description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=default_data_dir(), help="folder with responses/ and repairs/ (default: the repo's tests/data/llm)")
    ap.add_argument("--max-repairs", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        rows = measure(args.data, args.max_repairs)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps([r.to_json() for r in rows], indent=2))
    else:
        print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
