"""Grow the heuristic library with a language model, keeping only what helps
(``hdslc llm evolve``, ``hdsl.evolve_library``): a loop in the manner of
FunSearch and EoH over an OpenAI-compatible endpoint.

Before the first round the base library is measured alone (its scoreboard).
Then each round:

1. builds the prompt (``prompt.build_prompt`` with a ``Scoreboard``): how often
   the best teams of the last measurement of the library use each heuristic,
   the cells where their win rate is lowest, the source of the most used;
2. asks for N heuristics and ingests / repairs them (``generate.generate`` and
   ``ingest.Ingester``; duplicates are found by canonical form against the
   library, the kept heuristics and every earlier candidate);
3. screens the first N accepted ones by their marginal value to the library
   (``hdsl.runtime.marginal.marginal_screen``: library = base + kept so far,
   candidates = this round's; episodes from ``screen.seed + round``);
4. keeps those whose verdict is "helps", writing ``RUN/library/<name>.hdsl``
   with a provenance header (model, round, prompt sha256, lift [lo, hi],
   cells, pick rate), and rejects the rest with the reason.

Everything goes to a resumable run folder (``RunFolder``)::

    RUN/evolve.json          format, the settings that shape results, the base library's hash, the budget
    RUN/settings.json        every setting of the last session
    RUN/requests.json        HTTP requests sent, updated before each one is sent (the cap's counter)
    RUN/log.jsonl            the run log (runlog.RunLog: API key redacted)
    RUN/round-00/screen.json the base library measured alone (round 1's scoreboard)
    RUN/round-KK/round.json  the round's start: date, library, the scoreboard it was shown
    RUN/round-KK/prompt.md   the prompt, as sent
    RUN/round-KK/responses/NNNN.json  each request's reply (or failure), stored as soon as it arrives
    RUN/round-KK/generate.json        the ingest / repair outcome: every lineage, every accepted program's text
    RUN/round-KK/candidates/*.hdsl    the accepted programs (rewritten from generate.json when missing)
    RUN/round-KK/screen.json          the marginal screen's result
    RUN/round-KK/decisions.json       kept and rejected, with reasons (the round is done)
    RUN/library/<name>.hdsl  the kept heuristics
    RUN/index.html           the report (evolve_report.py)

Killed at any point and run again with the same settings, the loop ends with
the kept set of an uninterrupted run: a stored reply is replayed, never asked
again (its request's hash must match, or the folder is refused); a round with
a screen.json is not screened again. A setting that shapes results may not
change in an existing folder (``RunFolder.open`` says which); the endpoint's
settings may; ``rounds`` and ``max_requests`` may be raised to extend a run.

Nothing a model or a server sends is run: replies are only extracted, checked
and compiled as hdsl (as in ``ingest``), and a bad reply (not JSON, no text,
binary, a 4xx, a timeout) is logged, stored and survived. No simulator code
lives here: the screen is ``marginal_screen`` (or the ``screen`` argument).
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from hdsl.dsl.errors import UserError
from hdsl.llm.client import DEFAULT_BASE_URL, ChatClient, ChatError, RetryPolicy, check_base_url
from hdsl.llm.generate import GenerateReport, Lineage, generate
from hdsl.llm.ingest import ACCEPTED, DUPLICATE, IGNORED, REJECTED, DedupIndex, Ingester, Provenance, _guess_name
from hdsl.llm.prompt import Scoreboard, ScoreRow, build_prompt, load_examples
from hdsl.llm.runlog import RunLog
from hdsl.runtime.config import DEFAULT_SCENARIO
from hdsl.runtime.storage import StorageError, read_json, write_json, write_text

FORMAT = "hdsl-evolve/1"
LOCK = ".lock"  # held by the session using the folder (filelock: released when the process dies)
MAX_SCREEN_CELL = 16  # hdsl/runtime/marginal.py's MAX_REDS, MAX_BLUES
Progress = Callable[..., None]  # progress(event: str, **info)

# Why a candidate was not kept (decisions.json "reason"), and what each means.
REASONS = {
    "kept": "its lift is significant: the library's best teams do better with it",
    "no-lift": "no significant lift: the interval on the lift contains 0",
    "hurts": "the library does significantly worse with it",
    "duplicate": "the same program (canonical form) as a library heuristic or an earlier candidate",
    "did-not-check": "still rejected by the checker after the repair rounds",
    "request-failed": "a request it needed failed (after the client's retries)",
    "request-cap": "not asked: the cap on requests was reached",
    "name-clash": "its name is defined twice among the programs screened",
    "over-limit": "the round had already accepted its N candidates (only the first N are screened)",
    "compile-failed": "it checked but could not be compiled with the library",
}


# ------------------------------------------------------------------ settings


class _Settings(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    @model_validator(mode="before")
    @classmethod
    def _no_bools(cls, data):
        from hdsl.runtime.config import reject_bools

        return reject_bools(cls, data)  # `rounds = true` is an error, not 1


class EndpointSettings(_Settings):
    """How to reach the model. May change between sessions of one run folder (a
    stored reply is replayed whatever the endpoint)."""

    base_url: str | None = Field(None, description="the OpenAI-compatible base URL (default: $OPENAI_BASE_URL, else https://api.openai.com/v1)")
    api_key_env: str = Field("OPENAI_API_KEY", min_length=1, max_length=200, description="the environment variable holding the API key (optional for local servers)")
    timeout: float = Field(120.0, gt=0, le=86400, allow_inf_nan=False, description="seconds per HTTP request")
    retries: int = Field(4, ge=0, le=100, description="retries per request on timeouts, 429, 5xx and connection errors")
    retry_delay: float = Field(1.0, ge=0, le=3600, allow_inf_nan=False, description="first backoff delay in seconds, doubled each retry (at most 30 s)")

    @field_validator("base_url")
    @classmethod
    def _url(cls, v):
        return None if v is None else check_base_url(v)


class ScreenSettings(_Settings):
    """The marginal screen (hdsl/runtime/marginal.py: MarginalSettings): a short Stage 1
    GA on these cells, with the library alone and with each candidate."""

    cells: tuple[tuple[int, int], ...] = Field(((2, 3), (3, 4), (4, 6)), min_length=1, description="the cells (reds, blues) screened; \"2x3\" strings too")
    population: int = Field(32, ge=2, le=100_000, description="GA population per cell")
    generations: int = Field(6, ge=1, le=10_000, description="GA generations per cell")
    episodes: int = Field(16, ge=1, le=100_000, description="episodes per fitness evaluation")
    heldout_episodes: int = Field(128, ge=1, le=1_000_000, description="fresh episodes the best teams are measured on")
    replicates: int = Field(2, ge=2, le=100, description="independent GA runs per arm and cell (at least 2: the interval needs the GA's run-to-run variation)")
    seed: int = Field(0, ge=0, lt=2**31, description="round k's episodes come from seed + k")
    confidence: float = Field(0.95, gt=0.5, lt=1.0, allow_inf_nan=False, description="the confidence of the paired interval on the lift")
    bootstrap: int = Field(2000, ge=100, le=1_000_000, description="paired bootstrap resamples for the interval")
    scenario: str = Field(DEFAULT_SCENARIO, description="the simulator's named set of constants (SimConfig.scenario)")

    @field_validator("cells", mode="before")
    @classmethod
    def _cells(cls, v):
        if isinstance(v, str):
            v = [c for c in v.split(",")]
        if isinstance(v, (list, tuple)):
            return tuple(_cell(c) if isinstance(c, str) else c for c in v)
        return v

    @field_validator("cells")
    @classmethod
    def _cell_range(cls, v):
        for r, b in v:
            if not (1 <= r <= MAX_SCREEN_CELL and 1 <= b <= MAX_SCREEN_CELL):
                raise ValueError(f"cell {r}x{b}: reds and blues must be between 1 and {MAX_SCREEN_CELL} (a screen's cells are small)")
        if len(set(v)) != len(v):
            raise ValueError("a cell is listed twice")
        return v

    @field_validator("scenario")
    @classmethod
    def _scenario(cls, v):
        from hdsl.runtime.config import check_scenario

        return check_scenario(v)


def _cell(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", text)
    if m is None:
        raise ValueError(f"expected cells like 2x3,3x4 (REDSxBLUES), got {text.strip()!r}")
    return int(m.group(1)), int(m.group(2))


class EvolveSettings(_Settings):
    """Every setting of ``hdslc llm evolve``: the loop's budget, the model, the
    base library, the endpoint and the screen."""

    model: str = Field(..., min_length=1, max_length=200, description="the model name the endpoint expects")
    rounds: int = Field(3, ge=1, le=1000, description="rounds of prompt, generate, screen, keep")
    candidates: int = Field(5, ge=1, le=50, description="new heuristics asked for (and screened at most) per round")
    max_repairs: int = Field(2, ge=0, le=10, description="repair rounds per rejected candidate")
    max_requests: int = Field(100, ge=1, le=1_000_000, description="hard cap on HTTP requests sent (repairs and retries included, across sessions)")
    temperature: float = Field(0.7, ge=0, le=2, allow_inf_nan=False, description="sampling temperature")
    base: tuple[str, ...] = Field(("shipped",), min_length=1, description="the base library: 'shipped', shipped heuristic names, and/or folders of .hdsl files")
    top: int = Field(3, ge=0, le=20, description="how many of the most used heuristics the prompt quotes in full")
    endpoint: EndpointSettings = Field(default_factory=EndpointSettings)
    screen: ScreenSettings = Field(default_factory=ScreenSettings)

    @field_validator("base", mode="before")
    @classmethod
    def _base(cls, v):
        if isinstance(v, str):
            return tuple(x.strip() for x in v.split(",") if x.strip())
        return v

    def to_dict(self) -> dict:
        return json.loads(self.model_dump_json())

    def fixed(self) -> dict:
        """The settings that shape results: they may not change in an existing run folder."""
        data = self.to_dict()
        for k in ("endpoint", *BUDGET):
            data.pop(k)
        return data

    def budget(self) -> dict:
        return {k: getattr(self, k) for k in BUDGET}


BUDGET = ("rounds", "max_requests")  # may be raised in an existing folder, to extend the run


def load_settings(config: str | os.PathLike | None = None, overrides: Mapping[str, Any] | None = None) -> EvolveSettings:
    """Settings from an optional TOML file (top-level loop settings, ``[endpoint]``,
    ``[screen]``), then ``overrides`` (dotted keys, e.g. ``{"screen.population": 16}``:
    the CLI's flags); validated once. Raises ``ConfigError`` naming the source and
    the setting."""
    from hdsl.runtime.config import ConfigError, read_toml

    data: dict = read_toml(config) if config is not None else {}
    source = str(config) if config is not None else "settings"
    flagged: dict[str, str] = {}
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        node = data
        *heads, last = key.split(".")
        for h in heads:
            nxt = node.setdefault(h, {})
            if not isinstance(nxt, dict):
                raise ConfigError(f"{source}: {h} must be a table")
            node = nxt
        node[last] = value
        flagged[key] = key
    try:
        return EvolveSettings.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_validation_message(exc, source, flagged)) from None


def _validation_message(exc: ValidationError, source: str, flagged: Mapping[str, str]) -> str:
    lines = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err.get("loc", ()) if not isinstance(p, int))
        msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
        if err.get("type") == "extra_forbidden":
            msg = "unknown setting"
        elif err.get("type") == "missing":
            msg = "required (give --model, or model = \"...\" in the config file)" if loc == "model" else "required"
        head, _, rest = msg.partition(": ")
        if rest and all(part.isidentifier() for part in head.split(".")):  # a validator naming its field
            loc, msg = (f"{loc}.{head}" if loc else head), rest
        where = f"--{FLAGS.get(loc, loc)}: " if loc in flagged else "" if source == "settings" else f"{source}: "
        lines.append(f"{where}{loc or '<top>'}: {msg}")
    return "\n".join(lines)


# The CLI flag of each setting (hdsl/cli/llm_cmd.py), for messages.
FLAGS = {
    "model": "model", "rounds": "rounds", "candidates": "candidates", "max_repairs": "max-repairs", "max_requests": "max-requests",
    "temperature": "temperature", "base": "base", "top": "top", "endpoint.base_url": "base-url", "endpoint.api_key_env": "api-key-env",
    "endpoint.timeout": "timeout", "endpoint.retries": "retries", "endpoint.retry_delay": "retry-delay", "screen.cells": "cells",
    "screen.population": "population", "screen.generations": "generations", "screen.episodes": "episodes",
    "screen.heldout_episodes": "heldout", "screen.replicates": "replicates", "screen.seed": "seed",
    "screen.confidence": "confidence", "screen.bootstrap": "bootstrap", "screen.scenario": "scenario",
}


# ------------------------------------------------------------------ the base library


@dataclass(frozen=True)
class BaseLibrary:
    """The heuristics every round starts from: their files, names and a hash of their text."""

    paths: tuple[str, ...]
    names: tuple[str, ...]
    sha256: str
    origin: Mapping[str, str]  # name -> "shipped" | the folder


def resolve_base(items: Sequence[str]) -> BaseLibrary:
    """'shipped' (the whole shipped library), a shipped heuristic's name, or a folder
    (its ``*.hdsl``), in order; checked. Raises UserError naming the bad item."""
    from hdsl.dsl.diagnostics import render_all
    from hdsl.dsl.frontend import check_paths
    from hdsl.heuristics import PAPER_ORDER, library_paths

    shipped = {p.stem: p for p in library_paths()}
    paths: list[str] = []
    origin: dict[str, str] = {}
    for item in items:
        path = Path(item)
        if item == "shipped":
            found = [(str(shipped[n]), "shipped") for n in PAPER_ORDER]
        elif item in shipped and not ("/" in item or path.is_dir()):
            found = [(str(shipped[item]), "shipped")]
        elif path.is_dir():
            files = sorted(path.glob("*.hdsl"))
            if not files:
                raise UserError(f"base: the folder {item} holds no .hdsl file")
            found = [(str(f), item) for f in files]
        else:
            raise UserError(f"base: {item!r} is neither 'shipped', a shipped heuristic ({', '.join(PAPER_ORDER)}) nor a folder")
        for p, o in found:
            if p not in paths:
                paths.append(p)
                origin[p] = o
    front = check_paths(paths)
    if front.diagnostics:
        raise UserError("base: the base library does not check:\n" + render_all(front.diagnostics, dict(front.sources)))
    heur = [cp for cp in front.programs if cp.kind == "heuristic"]
    if not heur:
        raise UserError("base: the base library holds no defender heuristic")
    digest = hashlib.sha256()
    for cp in heur:
        digest.update(cp.name.encode() + b"\0" + front.sources[cp.path].encode() + b"\0")
    return BaseLibrary(tuple(dict.fromkeys(cp.path for cp in heur)), tuple(cp.name for cp in heur), digest.hexdigest(),
                       {cp.name: origin[cp.path] for cp in heur})


# ------------------------------------------------------------------ the run folder


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")


def _sha(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _diff(have: Any, want: Any, prefix: str = "") -> list[str]:
    """The dotted keys where two settings dicts differ."""
    if isinstance(have, dict) and isinstance(want, dict):
        out = []
        for k in sorted(set(have) | set(want)):
            out += _diff(have.get(k), want.get(k), f"{prefix}{k}.")
        return out
    return [] if have == want else [f"{prefix[:-1]} is {json.dumps(have)} in the folder, {json.dumps(want)} now"]


class RunFolder:
    """The run folder of one evolve run: created, or checked against the settings."""

    def __init__(self, path: Path):
        self.path = Path(path)

    @classmethod
    def open(cls, path: str | os.PathLike, settings: EvolveSettings, base: BaseLibrary) -> "RunFolder":
        """Create the folder, or check an existing one was made with the same
        settings and base library (``rounds`` and ``max_requests`` may be raised).
        Raises StorageError (a UserError) saying what differs."""
        from hdsl.runtime.storage import check_folder

        d = Path(path)
        check_folder(d)
        mf = d / "evolve.json"
        want = {"format": FORMAT, "settings": settings.fixed(), "base": {"names": list(base.names), "sha256": base.sha256},
                "budget": settings.budget()}
        if mf.exists():
            have = read_json(mf)
            if not isinstance(have, dict) or have.get("format") != FORMAT:
                raise StorageError(f"{mf}: not an hdslc llm evolve run folder (format {have.get('format') if isinstance(have, dict) else '?'})")
            if have.get("base") != want["base"]:
                raise StorageError(f"{d}: this run folder was made with another base library ({', '.join(have.get('base', {}).get('names', [])) or '?'}, "
                                   "or their text changed); use another --out, or restore it")
            diffs = _diff(have.get("settings"), want["settings"])
            if diffs:
                raise StorageError(f"{d}: this run folder was made with other settings: " + "; ".join(diffs) +
                                   ". Run with the folder's settings (settings.json), or use another --out "
                                   "(only the endpoint's settings may change, and rounds and max_requests be raised)")
            budget = have.get("budget") if isinstance(have.get("budget"), dict) else {}
            for k in BUDGET:
                if not isinstance(budget.get(k), int):
                    raise StorageError(f"{mf}: corrupt (budget.{k} missing)")
                if want["budget"][k] < budget[k]:
                    raise StorageError(f"{d}: {k} is {budget[k]} in this run folder; it may be raised to extend the run, "
                                       f"not lowered to {want['budget'][k]}")
            if want["budget"] != budget:
                write_json(mf, {**have, "budget": want["budget"]})
        else:
            if d.exists() and any(p.name != LOCK for p in d.iterdir()):
                raise StorageError(f"{d}: exists and is not an hdslc llm evolve run folder; refusing to write into it")
            write_json(mf, {**want, "created": _now()})
        folder = cls(d)
        write_json(d / "settings.json", settings.to_dict())
        return folder

    # -- the request counter
    @property
    def sent(self) -> int:
        f = self.path / "requests.json"
        if not f.exists():
            return 0
        data = read_json(f)
        if not isinstance(data, dict) or not isinstance(data.get("sent"), int) or data["sent"] < 0:
            raise StorageError(f"{f}: corrupt request counter (expected {{\"sent\": N}})")
        return data["sent"]

    def count_request(self) -> int:
        n = self.sent + 1
        write_json(self.path / "requests.json", {"sent": n})
        return n

    # -- rounds
    def round_dir(self, k: int) -> Path:
        return self.path / f"round-{k:02d}"

    def read(self, path: Path, what: str) -> Any:
        """A JSON file of the folder, or None when absent; corrupt: StorageError saying how to recover."""
        if not path.exists():
            return None
        try:
            data = read_json(path)
        except StorageError as exc:
            raise StorageError(f"{exc} ({what}; delete it to redo that step: a stored reply is never asked again)") from None
        if not isinstance(data, dict):
            raise StorageError(f"{path}: corrupt {what} (not a JSON object); delete it to redo that step")
        return data


# ------------------------------------------------------------------ the recording client


@dataclass
class _Reply:
    content: str


class RecordingClient:
    """What ``generate`` talks to: each request's reply (or failure) is stored in the
    round's ``responses/`` as soon as it arrives, and replayed from there on a resumed
    run, never asked again. Every HTTP request is counted (``requests.json``, before
    it is sent); at the cap a request is refused with a ``ChatError`` of kind "cap"
    (not stored, so a raised cap asks it)."""

    def __init__(self, folder: RunFolder, round_: int, settings: EvolveSettings, make_client: Callable[..., ChatClient],
                 log: RunLog, progress: Progress):
        self.folder, self.round, self.settings = folder, round_, settings
        self.dir = folder.round_dir(round_) / "responses"
        self._make, self._client = make_client, None
        self.log, self.progress = log, progress
        self.seq = 0
        self.cap_hit = False
        self.replayed = 0
        self.asked = 0

    def _body(self, messages: list[dict]) -> dict:
        return {"model": self.settings.model, "messages": messages, "temperature": self.settings.temperature}

    def _on_event(self, e: dict) -> None:
        if e.get("event") == "request":
            if self.folder.sent >= self.settings.max_requests:
                self.cap_hit = True
                raise ChatError("cap", f"the cap of {self.settings.max_requests} requests is reached: not sent")
            n = self.folder.count_request()
            e = {**e, "sent": n}
            e.pop("body", None)  # the body is in the stored record's hash and the round's prompt
        self.log({**e, "round": self.round, "seq": self.seq})
        self.progress(e["event"], round=self.round, seq=self.seq, **{k: v for k, v in e.items() if k in ("attempt", "kind", "message", "sent", "seconds", "delay_s")})

    def complete(self, messages: list[dict]) -> _Reply:
        self.seq += 1
        body = self._body(messages)
        sha = _sha(json.dumps(body, sort_keys=True, ensure_ascii=False))
        path = self.dir / f"{self.seq:04d}.json"
        stored = self.folder.read(path, "stored reply")
        if stored is not None:
            if stored.get("request_sha256") != sha:
                raise StorageError(f"{path}: this stored reply answered another request than the one this run makes now "
                                   "(the prompt, the conversation or a setting differs: made by another hdsl version, or edited?); "
                                   "use another --out")
            self.replayed += 1
            self.log({"event": "replay", "round": self.round, "seq": self.seq, "status": stored.get("status")})
            self.progress("replay", round=self.round, seq=self.seq, status=stored.get("status"))
            return self._result(stored, path)
        if self.folder.sent >= self.settings.max_requests:
            self.cap_hit = True
            self.log({"event": "cap", "round": self.round, "seq": self.seq, "sent": self.folder.sent})
            raise ChatError("cap", f"the cap of {self.settings.max_requests} requests is reached: not sent", attempts=0)
        if self._client is None:
            self._client = self._make(self._on_event)
        asked = {"request_sha256": sha, "seq": self.seq, "messages": len(messages), "asked": self.log.redact(messages[-1]["content"][:4000])}
        self.asked += 1
        try:
            reply = self._client.complete(messages)
        except ChatError as exc:
            if exc.kind == "cap":  # never stored: a raised cap asks it again
                raise
            record = {**asked, "status": "error", "error": self.log.redact(exc.to_json()), "attempts": exc.attempts, "received": _now()}
        else:
            record = {**asked, "status": "ok", "content": self.log.redact(reply.content), "model": reply.model,
                      "finish_reason": reply.finish_reason, "usage": reply.usage, "attempts": reply.attempts,
                      "seconds": round(reply.seconds, 3), "received": _now(), "raw": self.log.redact(reply.raw)}
        write_json(path, record)
        return self._result(record, path)

    @staticmethod
    def _result(record: dict, path: Path) -> _Reply:
        if record.get("status") == "ok":
            content = record.get("content")
            if not isinstance(content, str):
                raise StorageError(f"{path}: corrupt stored reply (no content); delete it to ask again")
            return _Reply(content)
        err = record.get("error")
        if record.get("status") != "error" or not isinstance(err, dict):
            raise StorageError(f"{path}: corrupt stored reply (status {record.get('status')!r}); delete it to ask again")
        raise ChatError(str(err.get("kind", "error")), str(err.get("message", "failed")), err.get("status"), int(err.get("attempts") or 1),
                        err.get("body"))


# ------------------------------------------------------------------ one round's generation


def _lineage_record(lin: Lineage, max_repairs: int, staged: Path, round_: int) -> dict:
    """What became of one candidate of the first answer, before screening."""
    outs = [lin.first] + [o for round_ in lin.repairs for o in round_]
    accepted = [o for o in outs if o.status == ACCEPTED]
    name = lin.first.name or _guess_name(lin.first.candidate.text)  # a Python block: its def's name
    rec = {"candidate": lin.first.candidate.index, "name": name, "first": lin.first.status, "final": lin.final,
           "repaired_in": lin.repaired_in, "repairs": len(lin.repairs), "accepted": [o.name for o in accepted]}
    if accepted:
        return rec
    errors = [e for e in lin.errors]
    if lin.final == DUPLICATE:
        dup = next(o for o in reversed(outs) if o.status == DUPLICATE)
        what = str(dup.duplicate_of)
        if Path(what).parent == staged:  # the ingester names an earlier candidate of this round by its file
            what = f"round {round_}'s candidate '{Path(what).stem}'"
        rec.update(reason="duplicate", detail=f"the same program as {what}", name=dup.name or name)
    elif errors and errors[-1].get("kind") == "cap":
        rec.update(reason="request-cap", detail="the repair was not asked: " + str(errors[-1].get("message")))
    elif errors:
        rec.update(reason="request-failed", detail=f"{errors[-1].get('kind')}: {errors[-1].get('message')}")
    else:
        bad = next((o for o in reversed(outs) if o.status == REJECTED), lin.first)
        rec.update(reason="did-not-check", detail=f"{bad.reason} (after {len(lin.repairs)} of {max_repairs} repairs)",
                   diagnostics=bad.rendered_local or bad.rendered, text=bad.candidate.text[:8000])
    return rec


def _generation_record(report: GenerateReport, client: RecordingClient, settings: EvolveSettings, staged: Path) -> dict:
    lineages = [_lineage_record(ln, settings.max_repairs, staged, client.round) for ln in report.lineages if ln.first.status != IGNORED]
    programs = []
    for o in report.accepted:
        text = Path(o.path).read_text(encoding="utf-8") if o.path else ""
        programs.append({"name": o.name, "sha256": o.sha256, "text": text, "round": o.round, "repair_of": o.repair_of,
                         "candidate": o.repair_of if o.repair_of is not None else o.candidate.index, "renamed_from": o.renamed_from})
    return {"lineages": lineages, "programs": programs, "errors": report.errors, "requests": report.requests,
            "asked": client.asked, "replayed": client.replayed, "cap_hit": client.cap_hit, "no_code_rounds": report.no_code_rounds,
            "outcomes": [o.to_json() for o in report.outcomes]}


# ------------------------------------------------------------------ screening


ScreenFn = Callable[..., Any]  # marginal_screen(table, base, candidates, sim, red_table, settings, progress=None)


def _as_dict(obj: Any) -> Any:
    if hasattr(obj, "to_json"):
        return obj.to_json()
    if isinstance(obj, Mapping):
        return {str(k): _as_dict(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_as_dict(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return obj.item()
    return obj


def screen_record(result: Any) -> dict:
    """A MarginalResult (or its JSON) as stored: the base arm, each candidate's lift, the episodes."""
    data = _as_dict(result)
    if not isinstance(data, Mapping):
        raise TypeError(f"the screen returned {type(result).__name__}, not a MarginalResult")
    return {"base": data.get("base") or {}, "candidates": list(data.get("candidates") or []),
            "episodes": int(data.get("episodes") or 0), "settings": data.get("settings")}


def _default_screen() -> ScreenFn:
    from hdsl.runtime.marginal import marginal_screen

    return marginal_screen


def _marginal_settings(s: ScreenSettings, round_: int) -> Any:
    from hdsl.runtime.marginal import MarginalSettings

    return MarginalSettings(cells=tuple(s.cells), population=s.population, generations=s.generations, episodes=s.episodes,
                            heldout_episodes=s.heldout_episodes, replicates=s.replicates, seed=s.seed + round_,
                            confidence=s.confidence, bootstrap=s.bootstrap)


def _build_table(paths: Sequence[str], candidate_files: Mapping[str, str]):
    """The table of every path (base, kept, candidates); a candidate file that fails
    (a name clash, a compile failure) is left out, with its reason."""
    from hdsl.compiler.table import HeuristicTable
    from hdsl.dsl.frontend import check_paths

    dropped: dict[str, tuple[str, str]] = {}  # candidate name -> (reason, detail)
    by_path = {p: n for n, p in candidate_files.items()}
    while True:
        use = [p for p in paths if by_path.get(p) not in dropped]
        front = check_paths(use)
        bad = [d for d in front.diagnostics if d.path in by_path and by_path[d.path] not in dropped]
        if front.diagnostics and not bad:
            raise UserError("the library does not check any more:\n" + "\n".join(d.header() for d in front.diagnostics))
        for d in bad:
            dropped[by_path[d.path]] = ("name-clash" if d.code == "redefinition" else "did-not-check", d.message)
        if bad:
            continue
        programs = [cp for cp in front.programs if cp.kind == "heuristic"]
        try:
            return HeuristicTable(programs), dropped
        except Exception as exc:  # noqa: BLE001 - a program the compiler cannot take is a candidate's failure, not the loop's
            culprit = None
            for cp in programs:
                name = by_path.get(cp.path)
                if name is None or name in dropped:
                    continue
                try:
                    HeuristicTable([cp])
                except Exception:  # noqa: BLE001
                    culprit = name
                    break
            if culprit is None:
                raise
            dropped[culprit] = ("compile-failed", f"{type(exc).__name__}: {exc}"[:300])


# ------------------------------------------------------------------ the scoreboard


def _num(x: Any, default: float = float("nan")) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return default


def base_usage(base: Mapping) -> dict[str, float]:
    """How often the library-alone arm's top teams use each heuristic (share of their defenders)."""
    use = base.get("usage") or {}
    return {str(k): _num(v, 0.0) for k, v in use.items()} if isinstance(use, Mapping) else {}


def base_cells(base: Mapping) -> list[tuple[int, int, float]]:
    """(reds, blues, P) of each screened cell of the library-alone arm (P: the held-out
    win rate of its top teams)."""
    out = []
    for c in base.get("cells") or []:
        if isinstance(c, Mapping) and isinstance(c.get("reds"), int) and isinstance(c.get("blues"), int):
            out.append((c["reds"], c["blues"], _num(c.get("top10"))))
    return out


def _program_text(text: str) -> str:
    """A kept file's program without its provenance header (the model's own comment stays)."""
    lines = text.splitlines()
    out, in_header = [], False
    for line in lines:
        if line.startswith("# provenance:"):
            in_header = True
            continue
        if in_header and line.startswith("#   "):
            continue
        in_header = False
        out.append(line)
    return "\n".join(out).strip("\n") + "\n"


# ------------------------------------------------------------------ the loop


@dataclass
class EvolveResult:
    """What ``evolve_library`` did, over every session of the run folder."""

    out: Path
    rounds: list[dict] = field(default_factory=list)  # one summary per finished round
    kept: list[dict] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)
    requests: int = 0  # HTTP requests sent (every session)
    max_requests: int = 0
    stopped: str | None = None  # why the loop stopped before its last round ("request cap reached")
    episodes: int = 0  # simulated by the screens (every session)
    report: Path | None = None

    def to_json(self) -> dict:
        return {"out": str(self.out), "rounds": self.rounds, "kept": self.kept, "rejected": self.rejected,
                "requests": self.requests, "max_requests": self.max_requests, "stopped": self.stopped,
                "episodes": self.episodes, "report": None if self.report is None else str(self.report)}


class _Loop:
    def __init__(self, settings: EvolveSettings, folder: RunFolder, base: BaseLibrary, api_key: str | None,
                 screen: ScreenFn | None, progress: Progress, log: RunLog):
        self.s, self.folder, self.base, self.api_key = settings, folder, base, api_key
        self._screen = screen
        self.progress, self.log = progress, log
        self.library_dir = folder.path / "library"

    # -- the endpoint
    def make_client(self, on_event) -> ChatClient:
        e = self.s.endpoint
        return ChatClient(e.base_url or os.environ.get("OPENAI_BASE_URL") or DEFAULT_BASE_URL, self.s.model, api_key=self.api_key,
                          timeout=e.timeout, temperature=self.s.temperature,
                          retry=RetryPolicy(retries=e.retries, base_delay=e.retry_delay), on_event=on_event)

    @property
    def screen_fn(self) -> ScreenFn:
        if self._screen is None:
            self._screen = _default_screen()
        return self._screen

    # -- state read back from finished rounds
    def decisions(self, k: int) -> dict | None:
        return self.folder.read(self.folder.round_dir(k) / "decisions.json", f"round {k}'s decisions")

    def kept_before(self, k: int) -> list[dict]:
        kept = []
        for j in range(1, k):
            d = self.decisions(j)
            if d is None:
                break
            kept += d.get("kept", [])
        return kept

    def library_names(self, k: int) -> list[str]:
        return list(self.base.names) + [c["name"] for c in self.kept_before(k)]

    def library_paths(self, k: int) -> list[str]:
        return list(self.base.paths) + [str(self.library_dir / f"{c['name']}.hdsl") for c in self.kept_before(k)]

    def _check_kept_files(self, k: int) -> None:
        """The kept files of rounds before k, as kept: rewritten when missing, refused when edited."""
        for c in self.kept_before(k):
            path = self.library_dir / f"{c['name']}.hdsl"
            want = c.get("file_text", "")
            if not path.exists():
                write_text(path, want)
                self.progress("warning", message=f"{path} was missing: rewritten from round {c['round']}'s decisions")
            elif path.read_text(encoding="utf-8") != want:
                raise StorageError(f"{path}: changed since round {c['round']} kept it; restore it (its text is in "
                                   f"round-{c['round']:02d}/decisions.json), or start a new run with another --out")

    # -- the scoreboard
    def latest_screen(self, k: int) -> tuple[int, dict] | None:
        for j in range(k - 1, -1, -1):
            sc = self.folder.read(self.folder.round_dir(j) / "screen.json", f"round {j}'s screen")
            if sc is not None and sc.get("base"):
                return j, sc
        return None

    def scoreboard(self, k: int) -> Scoreboard:
        names = self.library_names(k)
        kept = {c["name"]: c for c in self.kept_before(k)}
        latest = self.latest_screen(k)
        use: dict[str, float] = {}
        weakest: tuple = ()
        measured = "The library has not been measured yet."
        if latest is not None:
            j, sc = latest
            use = base_usage(sc["base"])
            weakest = tuple(sorted((c for c in base_cells(sc["base"]) if c[2] == c[2]), key=lambda c: c[2])[:3])
            s = self.s.screen
            measured = (f"Measured {'before round 1' if j == 0 else f'in round {j}'}: a short genetic algorithm ({s.population} teams, "
                        f"{s.generations} generations, {s.episodes} episodes each) built teams from the library on the cells "
                        f"{', '.join(f'{r}x{b}' for r, b in s.cells)} (reds x blues); the share is how often the defenders of its "
                        "best teams run each heuristic.")
        rows = []
        for n in names:
            if n in kept:
                c = kept[n]
                share = use.get(n, _num(c.get("pick_rate"), 0.0))
                origin = f"added in round {c['round']} (lift {_num(c.get('lift')):+.3f})"
            else:
                share = use.get(n, 0.0)
                origin = "shipped" if self.base.origin.get(n) == "shipped" else "base library"
            rows.append(ScoreRow(n, share, origin))
        rows.sort(key=lambda r: -r.use)
        sources = []
        paths = dict(zip(names, self.library_paths(k)))
        for row in rows[: self.s.top]:
            if row.use <= 0:
                break
            try:
                sources.append((row.name, _program_text(Path(paths[row.name]).read_text(encoding="utf-8"))))
            except OSError:
                pass
        return Scoreboard(k, self.s.rounds, measured, tuple(rows), weakest, tuple(sources), tuple(names))

    # -- one step each
    def screen(self, k: int, table, base_names: Sequence[str], candidates: Sequence[str]) -> dict:
        from hdsl.api import attacker
        from hdsl.runtime.config import SimConfig

        sim = SimConfig(scenario=self.s.screen.scenario)
        self.progress("screen", round=k, candidates=list(candidates), library=len(base_names))
        self.log({"event": "screen-start", "round": k, "library": list(base_names), "candidates": list(candidates)})

        def prog(*args, **info):
            self.progress("screen-progress", round=k, args=[str(a) for a in args], **{kk: v for kk, v in info.items() if kk != "round"})

        import time

        t0 = time.monotonic()
        result = self.screen_fn(table, list(base_names), list(candidates), sim, attacker(), _marginal_settings(self.s.screen, k), progress=prog)
        rec = {"round": k, "seed": self.s.screen.seed + k, **screen_record(result), "seconds": round(time.monotonic() - t0, 1),
               "library": list(base_names)}
        self.log({"event": "screen-end", "round": k, "episodes": rec["episodes"], "seconds": rec["seconds"]})
        return rec

    def round0(self) -> None:
        path = self.folder.round_dir(0) / "screen.json"
        if self.folder.read(path, "the base library's screen") is not None:
            return
        from hdsl.compiler.table import HeuristicTable
        from hdsl.dsl.frontend import check_paths

        front = check_paths(list(self.base.paths))
        table = HeuristicTable([cp for cp in front.programs if cp.kind == "heuristic"])
        write_json(path, self.screen(0, table, self.base.names, []))

    def run_round(self, k: int) -> dict:
        rd = self.folder.round_dir(k)
        self._check_kept_files(k)
        meta = self.folder.read(rd / "round.json", f"round {k}'s start")
        if meta is None:
            board = self.scoreboard(k)
            meta = {"round": k, "started": _now(), "library": self.library_names(k),
                    "scoreboard": {"measured": board.measured, "rows": [[r.name, r.use, r.origin] for r in board.rows],
                                   "weakest": [list(c) for c in board.weakest], "quoted": [n for n, _ in board.sources]}}
            prompt = build_prompt(n=self.s.candidates, examples=load_examples(), scoreboard=board)
            write_text(rd / "prompt.md", prompt)
            write_json(rd / "round.json", meta)
        try:
            prompt = (rd / "prompt.md").read_text(encoding="utf-8")
        except OSError as exc:
            raise StorageError(f"{rd / 'prompt.md'}: cannot read ({exc.strerror or exc}); the round's replies were asked with it: "
                               "restore it, or use another --out") from None
        prompt_sha = _sha(prompt)
        self.progress("round", round=k, rounds=self.s.rounds, library=len(meta.get("library", [])), prompt_sha256=prompt_sha)
        self.log({"event": "round-start", "round": k, "prompt_sha256": prompt_sha, "library": meta.get("library")})

        staged = rd / "candidates"
        gen = self.folder.read(rd / "generate.json", f"round {k}'s generation")
        cap_hit = False
        if gen is None:
            for f in sorted(staged.glob("*.hdsl")) if staged.is_dir() else []:
                f.unlink()  # made by an interrupted generation; remade from the stored replies now
            ing = Ingester(staged, Provenance(f"hdslc llm evolve, round {k}", self.s.model, date=meta.get("started"),
                                              extra=(("round", str(k)), ("prompt sha256", prompt_sha))),
                           self.index(k))
            client = RecordingClient(self.folder, k, self.s, self.make_client, self.log, self.progress)

            def glog(e: dict) -> None:
                self.log({**e, "round": k})
                if e.get("event") == "candidate":
                    self.progress("candidate", round=k, name=e.get("name") or f"({e.get('where')})", status=e.get("status"),
                                  reason=e.get("reason"), repair=e.get("round"))

            report = generate(client, ing, prompt, n=self.s.candidates, max_repairs=self.s.max_repairs,
                              source=f"hdslc llm evolve round {k}", log=glog)
            gen = _generation_record(report, client, self.s, staged)
            write_json(rd / "generate.json", gen)
        cap_hit = bool(gen.get("cap_hit"))
        programs = gen.get("programs") or []
        screened, surplus = programs[: self.s.candidates], programs[self.s.candidates:]
        files = {}
        for p in screened:
            f = staged / f"{p['name']}.hdsl"
            if not f.exists() or f.read_text(encoding="utf-8") != p["text"]:
                write_text(f, p["text"])
            files[p["name"]] = str(f)

        sc = self.folder.read(rd / "screen.json", f"round {k}'s screen")
        if sc is None:
            if files:
                table, dropped = _build_table(self.library_paths(k) + list(files.values()), files)
                names = [n for n in files if n not in dropped]
                if names:
                    sc = self.screen(k, table, self.library_names(k), names)
                else:
                    sc = {"round": k, "skipped": "no candidate left to screen", "candidates": [], "episodes": 0}
                sc["dropped"] = {n: list(v) for n, v in dropped.items()}
            else:
                sc = {"round": k, "skipped": "no candidate passed the checker", "candidates": [], "episodes": 0, "dropped": {}}
            write_json(rd / "screen.json", sc)

        dec = self.decisions(k)
        if dec is None:
            dec = self.decide(k, gen, sc, screened, surplus, prompt_sha, cap_hit)
            for c in dec["kept"]:
                write_text(self.library_dir / f"{c['name']}.hdsl", c["file_text"])
            write_json(rd / "decisions.json", dec)
        self.log({"event": "round-end", "round": k, "summary": dec["summary"]})
        self.progress("round-done", round=k, summary=dec["summary"], kept=dec["kept"], rejected=dec["rejected"])
        return dec

    def index(self, k: int) -> DedupIndex:
        """The dedup index of round k: the library, the kept heuristics and every earlier
        round's candidates by canonical form; every shipped name reserved."""
        from hdsl.dsl.parser import parse
        from hdsl.heuristics import PAPER_ORDER

        idx = DedupIndex()
        for p in self.base.paths:
            idx.add_file(Path(p), f"base heuristic '{Path(p).stem}'")
        for c in self.kept_before(k):
            idx.add_file(self.library_dir / f"{c['name']}.hdsl", f"'{c['name']}', kept in round {c['round']}")
        for j in range(1, k):
            gen = self.folder.read(self.folder.round_dir(j) / "generate.json", f"round {j}'s generation") or {}
            dec = self.decisions(j) or {}
            why = {c["name"]: c["reason"] for c in dec.get("rejected", []) if c.get("name")}
            for p in gen.get("programs") or []:
                module, diags = parse(p.get("text", ""), f"round-{j:02d}/{p.get('name')}.hdsl")
                if module is not None and not diags:
                    for prog in module.programs:
                        idx.add_program(prog, f"round {j}'s candidate '{p['name']}'" + (f" ({why[p['name']]})" if p["name"] in why else ""))
        idx.names.update(PAPER_ORDER)
        return idx

    def decide(self, k: int, gen: dict, sc: dict, screened: list[dict], surplus: list[dict], prompt_sha: str, cap_hit: bool) -> dict:
        lifts = {c.get("name"): c for c in sc.get("candidates") or [] if isinstance(c, Mapping)}
        dropped = sc.get("dropped") or {}
        kept, rejected = [], []
        cells = ", ".join(f"{r}x{b}" for r, b in self.s.screen.cells)
        for p in screened:
            rec = {"round": k, "name": p["name"], "candidate": p.get("candidate"), "repaired_in": p["round"] or None,
                   "renamed_from": p.get("renamed_from"), "sha256": p.get("sha256"), "text": _program_text(p["text"])}
            if p["name"] in dropped:
                reason, detail = dropped[p["name"]]
                rejected.append({**rec, "reason": reason, "detail": detail})
                continue
            c = lifts.get(p["name"])
            if c is None:
                rejected.append({**rec, "reason": "compile-failed", "detail": "the screen returned no result for it"})
                continue
            lift, lo, hi, pick = _num(c.get("lift")), _num(c.get("lo")), _num(c.get("hi")), _num(c.get("pick_rate"))
            m = {"lift": lift, "lo": lo, "hi": hi, "pick_rate": pick, "per_cell": c.get("per_cell"), "verdict": c.get("verdict")}
            detail = f"lift {lift:+.3f} [{lo:+.3f}, {hi:+.3f}], picked {pick:.0%}"
            if c.get("verdict") == "helps":
                kept.append({**rec, **m, "reason": "kept", "detail": detail,
                             "file_text": self.kept_file(p["text"], k, prompt_sha, lift, lo, hi, pick, cells)})
            else:
                reason = "hurts" if c.get("verdict") == "hurts" else "no-lift"
                rejected.append({**rec, **m, "reason": reason, "detail": detail})
        for p in surplus:
            rejected.append({"round": k, "name": p["name"], "candidate": p.get("candidate"), "reason": "over-limit",
                             "detail": f"the round had accepted {self.s.candidates} already", "text": _program_text(p["text"])})
        for ln in gen.get("lineages") or []:
            if ln.get("accepted"):
                continue
            rejected.append({"round": k, "name": ln.get("name"), "candidate": ln.get("candidate"), "reason": ln.get("reason", "did-not-check"),
                             "detail": ln.get("detail", ""), "diagnostics": ln.get("diagnostics"), "text": ln.get("text")})
        errors = [e for e in gen.get("errors") or [] if e.get("kind") != "cap"]
        by_reason: dict[str, int] = {}
        for r in rejected:
            by_reason[r["reason"]] = by_reason.get(r["reason"], 0) + 1
        lifted = [c for c in kept + rejected if "lift" in c]
        best = max(lifted, key=lambda c: c["lift"]) if lifted else None
        summary = {"round": k, "asked": self.s.candidates, "answered": len(gen.get("lineages") or []),
                   "accepted": len(gen.get("programs") or []), "screened": len(lifts), "kept": len(kept),
                   "rejected": by_reason, "best": None if best is None else {"name": best["name"], "lift": best["lift"], "lo": best["lo"], "hi": best["hi"]},
                   "requests": gen.get("requests", 0), "asked_live": gen.get("asked", 0), "failed_requests": len(errors),
                   "episodes": int(sc.get("episodes") or 0), "cap_reached": cap_hit, "screen_seconds": sc.get("seconds")}
        return {"round": k, "kept": kept, "rejected": rejected, "errors": errors, "summary": summary, "cap_reached": cap_hit}

    def kept_file(self, text: str, k: int, prompt_sha: str, lift: float, lo: float, hi: float, pick: float, cells: str) -> str:
        """The staged file with the measurement added to its provenance header (canonical form)."""
        from hdsl.dsl import ast as A
        from hdsl.dsl.formatter import format_module
        from hdsl.dsl.parser import parse

        module, diags = parse(text, "<kept>")
        if module is None or diags or len(module.programs) != 1:
            raise UserError(f"round {k}: a staged candidate does not parse any more")  # pragma: no cover - it checked when staged
        prog = module.programs[0]
        comments = list(prog.comments)
        at = next((i for i, c in enumerate(comments) if c.startswith(" provenance:")), None)
        end = at + 1 if at is not None else 0
        while at is not None and end < len(comments) and comments[end].startswith("   "):
            end += 1
        s = self.s.screen
        extra = [
            f"   lift: {lift:+.4f} [{lo:+.4f}, {hi:+.4f}] in P ({s.confidence:.0%} paired interval), cells {cells}",
            f"   pick rate: {pick:.3f} (share of the best teams' defenders running it)",
            f"   screen: population {s.population}, generations {s.generations}, episodes {s.episodes}, "
            f"held-out {s.heldout_episodes}, replicates {s.replicates}, seed {s.seed + k}",
        ]
        from dataclasses import replace

        prog = replace(prog, comments=tuple(comments[:end] + [c.replace("\n", " ") for c in extra] + comments[end:]))
        return format_module(A.Module((prog,), "<kept>", ()))


def _summaries(loop: _Loop, result: EvolveResult) -> None:
    for k in range(1, loop.s.rounds + 1):
        d = loop.decisions(k)
        if d is None:
            break
        result.rounds.append(d["summary"])
        result.kept += d["kept"]
        result.rejected += d["rejected"]
        result.episodes += int(d["summary"].get("episodes") or 0)
    sc0 = loop.folder.read(loop.folder.round_dir(0) / "screen.json", "the base library's screen")
    if sc0:
        result.episodes += int(sc0.get("episodes") or 0)


def evolve_library(settings: EvolveSettings, out: str | os.PathLike, *, api_key: str | None = None,
                   screen: ScreenFn | None = None, progress: Progress | None = None) -> EvolveResult:
    """Run (or resume) the loop in the folder ``out`` (see the module docstring).
    ``api_key`` defaults to the environment variable ``settings.endpoint.api_key_env``;
    ``screen`` to ``hdsl.runtime.marginal.marginal_screen``; ``progress(event, **info)``
    sees "round", "request", "response", "retry", "error", "replay", "candidate",
    "screen", "screen-progress", "round-done", "warning" and "stopped". Raises
    ``UserError`` for bad settings, a bad base library or a run folder made otherwise;
    never for what a model or a server sends."""
    from filelock import FileLock, Timeout

    progress = progress or (lambda event, **info: None)
    if not isinstance(settings, EvolveSettings):
        raise UserError(f"settings must be an EvolveSettings (hdsl.llm.evolve.load_settings(...)), got {type(settings).__name__}")
    if api_key is None:
        api_key = os.environ.get(settings.endpoint.api_key_env) or None
    base_url = settings.endpoint.base_url or os.environ.get("OPENAI_BASE_URL") or DEFAULT_BASE_URL
    try:
        check_base_url(base_url)
    except ValueError as exc:
        raise UserError(f"endpoint.base_url: {exc}") from None
    base = resolve_base(settings.base)
    most = len(base.names) + settings.rounds * settings.candidates  # the library's largest size, before the last screen
    if settings.screen.population < most + 1:
        raise UserError(f"screen.population: {settings.screen.population} cannot hold the screen's one seed team per heuristic "
                        f"for a library that may reach {most} heuristics plus a candidate ({len(base.names)} in the base, "
                        f"+ up to {settings.candidates} kept in each of {settings.rounds} rounds): raise --population to "
                        f"{most + 1}, or ask for fewer --rounds or --candidates")
    if api_key is None and "api.openai.com" in base_url:
        raise UserError(f"no API key: set ${settings.endpoint.api_key_env} (or --api-key-env VAR), or give --base-url of a local server")
    from hdsl.runtime.storage import check_folder

    path = Path(out)
    check_folder(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(f"{path}: cannot create: {exc.strerror or exc}") from None
    lock = FileLock(str(path / LOCK))
    try:
        lock.acquire(timeout=0)
    except Timeout:
        raise StorageError(f"{path}: another hdslc llm evolve is running in this folder") from None
    except OSError as exc:
        raise StorageError(f"{path}: cannot write there: {exc.strerror or exc}") from None
    try:
        return _session(settings, path, base, api_key, screen, progress)
    except OSError as exc:  # a write or read of the run folder failed: what is there stays
        raise StorageError(f"{path}: {getattr(exc, 'filename', None) or ''} {exc.strerror or exc} (earlier results are untouched)") from None
    finally:
        lock.release()


def _session(settings: EvolveSettings, path: Path, base: BaseLibrary, api_key: str | None, screen: ScreenFn | None,
             progress: Progress) -> EvolveResult:
    """One session of a run folder, under its lock."""
    folder = RunFolder.open(path, settings, base)
    try:
        log = RunLog(folder.path / "log.jsonl", secrets=(api_key,) if api_key else ())
    except OSError as exc:
        raise StorageError(f"{folder.path / 'log.jsonl'}: cannot write the run log: {exc.strerror or exc}") from None
    result = EvolveResult(folder.path, max_requests=settings.max_requests)
    try:
        log({"event": "session-start", "settings": settings.to_dict(), "base": list(base.names), "sent": folder.sent})
        loop = _Loop(settings, folder, base, api_key, screen, progress, log)
        loop.round0()
        for k in range(1, settings.rounds + 1):
            done = loop.decisions(k)
            if done is None:
                if folder.sent >= settings.max_requests and not (folder.round_dir(k) / "round.json").exists():
                    result.stopped = "request cap reached"  # a round is not started at the cap; one started is finished
                    break
                done = loop.run_round(k)
            else:
                progress("round-done", round=k, summary=done["summary"], kept=done["kept"], rejected=done["rejected"], replayed=True)
            if done.get("cap_reached") and folder.sent >= settings.max_requests:
                result.stopped = "request cap reached"
                break
        if result.stopped:
            progress("stopped", reason=result.stopped, sent=folder.sent)
            log({"event": "stopped", "reason": result.stopped, "sent": folder.sent})
        _summaries(loop, result)
        result.requests = folder.sent
        from hdsl.llm.evolve_report import write_report

        result.report = write_report(folder.path, settings, result, base)
        write_json(folder.path / "summary.json", result.to_json())
        log({"event": "session-end", "kept": [c["name"] for c in result.kept], "sent": folder.sent})
        return result
    finally:
        log.close()


__all__ = ["BUDGET", "FORMAT", "REASONS", "BaseLibrary", "EndpointSettings", "EvolveResult", "EvolveSettings", "RecordingClient",
           "RunFolder", "ScreenSettings", "evolve_library", "load_settings", "resolve_base", "screen_record"]
