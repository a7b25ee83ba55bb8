"""Generate heuristics through a chat endpoint, repairing rejected ones.

One conversation: the system message and the prompt; the model's answer is
ingested (extracted, checked, deduplicated, the good programs written at
once). Each rejected candidate is then sent back, as a follow-up user message
in that conversation, with its rendered diagnostics, up to ``max_repairs``
rounds; each candidate's repair is its own branch of the conversation, so the
lineage of every accepted file is exact. A failed request (after the client's
retries) is recorded and ends only the branch it was on: files already
accepted stay accepted.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

from hdsl.llm.client import ChatClient, ChatError
from hdsl.llm.extract import Candidate
from hdsl.llm.ingest import ACCEPTED, DUPLICATE, IGNORED, REJECTED, Ingester, Outcome
from hdsl.llm.prompt import SYSTEM_MESSAGE


@dataclass
class Lineage:
    """One candidate of the first answer and what its repairs became."""

    first: Outcome
    repairs: list[list[Outcome]] = field(default_factory=list)  # outcomes of each repair reply
    errors: list[dict] = field(default_factory=list)

    @property
    def final(self) -> str:
        for round_ in self.repairs:
            if any(o.status == ACCEPTED for o in round_):
                return ACCEPTED
        if self.first.status != REJECTED:
            return self.first.status
        if self.repairs and any(o.status == DUPLICATE for o in self.repairs[-1]):
            return DUPLICATE
        return REJECTED

    @property
    def repaired_in(self) -> int | None:
        """The repair round that produced an accepted program (None: none did)."""
        for k, round_ in enumerate(self.repairs, start=1):
            if any(o.status == ACCEPTED for o in round_):
                return k
        return None

    def to_json(self) -> dict:
        return {
            "candidate": self.first.candidate.index,
            "name": self.first.name,
            "first": self.first.status,
            "final": self.final,
            "repaired_in": self.repaired_in,
            "rounds": len(self.repairs),
            "errors": self.errors,
        }


@dataclass
class GenerateReport:
    lineages: list[Lineage] = field(default_factory=list)
    outcomes: list[Outcome] = field(default_factory=list)  # every outcome, in the order they happened
    errors: list[dict] = field(default_factory=list)
    requests: int = 0
    no_code_rounds: int = 0  # follow-ups asking for code because an answer had none

    @property
    def accepted(self) -> list[Outcome]:
        return [o for o in self.outcomes if o.status == ACCEPTED]

    def summary(self) -> dict:
        first = [ln for ln in self.lineages if ln.first.status != IGNORED]
        ok_first = sum(ln.first.status == ACCEPTED for ln in first)
        repaired = sum(ln.first.status == REJECTED and ln.final == ACCEPTED for ln in first)
        return {
            "candidates": len(first),
            "accepted_first_time": ok_first,
            "accepted_after_repair": repaired,
            "duplicates": sum(ln.final == DUPLICATE for ln in first),
            "still_rejected": sum(ln.final == REJECTED for ln in first),
            "accepted_files": [o.path or o.name for o in self.accepted],
            "requests": self.requests,
            "errors": len(self.errors),
        }


def repair_message(o: Outcome) -> str:
    """The follow-up asking the model to fix one rejected candidate."""
    what = f"`{o.name}`" if o.name else "the code block"
    where = f"(candidate {o.candidate.index}, {o.candidate.where()})"
    if any(d.code == "not-hdsl" for d in o.diagnostics):
        return (
            f"The code block {where} is Python, not hdsl, so it cannot be used. Rewrite that strategy "
            "as one hdsl heuristic, `heuristic NAME { param ... let ... seek ... }`, using only the "
            "language reference above, and reply with it alone, in one ```hdsl block."
        )
    if o.round > 0:
        return (
            f"Your corrected {what} still does not pass the hdsl checker:\n\n"
            f"```text\n{o.rendered_local.strip()}\n```\n\n"
            "Fix every error (the lines are numbered from the first line of your block) and reply "
            "with the corrected heuristic alone, in one ```hdsl block."
        )
    return (
        f"The hdsl checker rejected {what} {where}:\n\n"
        f"```text\n{o.rendered_local.strip()}\n```\n\n"
        "Fix every error (the lines are numbered from the first line of that block) and reply "
        "with the corrected heuristic alone, in one ```hdsl block. Keep its name and its idea."
    )


def no_code_message(n: int | None) -> str:
    """The follow-up when an answer has no code; n None: the count is the task's."""
    many = f"{n} of them" if n is not None else "as many as the task asks for"
    return (
        "I found no hdsl code in your reply. Please write the heuristics now: "
        f"{many}, each in its own ```hdsl block starting with `heuristic NAME {{`."
    )


def _code(outcomes: list[Outcome]) -> list[Outcome]:
    return [o for o in outcomes if o.status != IGNORED]


def generate(
    client: ChatClient,
    ingester: Ingester,
    prompt: str,
    *,
    n: int | None,
    max_repairs: int,
    source: str,
    log: Callable[[dict], None] = lambda e: None,
    system: str = SYSTEM_MESSAGE,
) -> GenerateReport:
    """Ask, ingest, repair. Never raises ChatError: failures land in report.errors."""
    report = GenerateReport()
    messages = [{"role": "system", "content": system}, {"role": "user", "content": prompt}]

    def ask(conv: list[dict], context: dict) -> str | None:
        report.requests += 1
        try:
            return client.complete(conv).content
        except ChatError as exc:
            err = {**exc.to_json(), **context}
            report.errors.append(err)
            log({"event": "decision", "decision": "request failed", **err})
            return None

    def ingest(text: str, round_: int, context: dict, repair_of: int | None = None) -> list[Outcome]:
        outs = ingester.ingest_text(text, source, round_, repair_of)
        for o in outs:
            report.outcomes.append(o)
            log({"event": "candidate", **context, **o.to_json()})
        return outs

    # the first answer (re-asked when it holds no code at all)
    answer = ask(messages, {"round": 0})
    if answer is None:
        return report
    outs = ingest(answer, 0, {"branch": "first"})
    conv = messages + [{"role": "assistant", "content": answer}]
    k = 0
    while not _code(outs) and k < max_repairs:
        k += 1
        report.no_code_rounds += 1
        log({"event": "decision", "decision": "no code in the answer: asking again", "round": k})
        conv = conv + [{"role": "user", "content": no_code_message(n)}]
        answer = ask(conv, {"round": k, "branch": "no-code"})
        if answer is None:
            return report
        outs = ingest(answer, k, {"branch": "no-code"})
        conv = conv + [{"role": "assistant", "content": answer}]

    report.lineages = [Lineage(o) for o in outs]
    for lin in report.lineages:
        o = lin.first
        if o.status != REJECTED:
            continue
        branch = list(conv)
        current = o
        for r in range(1, max_repairs + 1):
            log({"event": "decision", "decision": "asking for a repair", "candidate": o.candidate.index, "name": o.name, "round": r})
            branch = branch + [{"role": "user", "content": repair_message(current)}]
            reply = ask(branch, {"round": r, "candidate": o.candidate.index})
            if reply is None:
                lin.errors.append(report.errors[-1])
                break
            branch = branch + [{"role": "assistant", "content": reply}]
            got = ingest(reply, r, {"branch": f"repair of candidate {o.candidate.index}"}, o.candidate.index)
            lin.repairs.append(got)
            code = _code(got)
            if any(g.status == ACCEPTED for g in code):
                log({"event": "decision", "decision": "repaired", "candidate": o.candidate.index, "round": r})
                break
            if code and all(g.status == DUPLICATE for g in code):
                log({"event": "decision", "decision": "the repair duplicates an existing heuristic: stopping", "candidate": o.candidate.index, "round": r})
                break
            rejected = [g for g in code if g.status == REJECTED]
            if rejected:
                current = rejected[0]
            else:  # no code at all in the reply: say so
                current = Outcome(Candidate(o.candidate.index, "", o.candidate.line), REJECTED, "no code in the reply", name=o.name,
                                  rendered_local="(your reply contained no ```hdsl block)")
        else:
            log({"event": "decision", "decision": "gave up: repairs exhausted", "candidate": o.candidate.index})
    return report
