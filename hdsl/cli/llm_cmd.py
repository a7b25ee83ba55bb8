"""``hdslc llm``: prompt-to-DSL -- build the prompt, ingest chat responses, generate through an endpoint, screen."""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import sys
from pathlib import Path
from typing import Any

from hdsl.cli._common import EXIT_DIAGNOSTICS, EXIT_OK, EXIT_USAGE, UsageError, add_output_flags, count_int, positive_int

DESCRIPTION = """\
Write new defender heuristics with a language model, safely.

  prompt    print a self-contained prompt: the scenario, the language reference
            (grammar, every builtin, every observation and field, the totality
            rules) generated from the language itself, examples, and the task
  ingest    take a pasted chat response, extract its code blocks, check each,
            write the good ones (canonical form, provenance header) to a folder
  generate  the same through an OpenAI-compatible endpoint (hosted, or a local
            llama.cpp / vLLM / Ollama server), sending rejected candidates back
            with their diagnostics for repair
  screen    compile the accepted candidates next to the shipped library and
            evaluate them on small cells; with --marginal, measure what each
            adds to the library (a short GA with and without it)
  evolve    grow the library round after round: prompt with the library's
            scoreboard, generate, screen each candidate by what it adds to the
            library's teams, keep only what helps (a resumable run folder)

What a model writes is only ever parsed, checked and compiled as hdsl: no text
of a response reaches eval, exec, import or a shell.
"""

EPILOG = """\
examples:
  hdslc llm prompt --n 5 > prompt.md                 paste prompt.md into a chat
  hdslc llm ingest reply.md --model gpt-4o           check the reply, keep the good ones
  hdslc llm ingest reply.md --out cands --json       machine-readable summary
  OPENAI_API_KEY=... hdslc llm generate --model gpt-4o-mini --n 5 --max-repairs 2
  hdslc llm generate --model qwen2.5-coder --base-url http://127.0.0.1:8080/v1
  hdslc llm screen llm_accepted --cells 1x1,2x2 --episodes 64
  hdslc llm screen llm_accepted --marginal --cells 3x3,4x4,5x5
  hdslc llm evolve --model qwen2.5-coder --base-url http://127.0.0.1:8080/v1 --out runs/evolve
  hdslc grammar --format gbnf > hdsl.gbnf            constrained decoding (llama.cpp)
"""


def _seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (0 < v < 86400):
        raise argparse.ArgumentTypeError(f"expected seconds in (0, 86400), got {text}")
    return v


def _delay(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (0 <= v <= 3600):
        raise argparse.ArgumentTypeError(f"expected seconds in [0, 3600], got {text}")
    return v


def add_parser(sub: Any) -> None:
    p = sub.add_parser("llm", help="write heuristics with a language model: prompt, ingest, generate, screen",
                       description=DESCRIPTION, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sp = p.add_subparsers(dest="llm_command", metavar="SUBCOMMAND")

    q = sp.add_parser("prompt", help="print the prompt", description="Print a self-contained prompt for a chat model.",
                      epilog="examples:\n  hdslc llm prompt --n 3\n  hdslc llm prompt --examples chase circle my.hdsl\n"
                             "  hdslc llm prompt --task 'Write one heuristic that guards the target at radius 0.3.'",
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    q.add_argument("--task", metavar="TEXT", help="the task, instead of the default (propose N new strategies); the format and naming rules stay")
    q.add_argument("--n", type=positive_int, metavar="N", help="how many heuristics to ask for (default 5; with --task, as many as the task says)")
    q.add_argument("--examples", nargs="+", metavar="FILE", help="example .hdsl files or shipped heuristic names (default: chase predictive_interception zone_defense)")
    add_output_flags(q)
    q.set_defaults(func=run, llm_func=_prompt)

    i = sp.add_parser("ingest", help="check a pasted chat response and keep the good heuristics",
                      description="Extract every code block of a chat response (and unfenced `heuristic NAME { ... }` spans), "
                                  "check each, and write the accepted ones to DIR as <name>.hdsl in canonical form with a "
                                  "provenance header. Duplicates (by canonical form) of the shipped library, of DIR and of "
                                  "earlier candidates are reported, not written. Exit 0 if at least one was accepted, 1 if none, 2 on IO/usage errors.",
                      epilog="examples:\n  hdslc llm ingest reply.md\n  pbpaste | hdslc llm ingest - --model claude --out cands\n"
                             "  hdslc llm ingest reply.md --dry-run --json",
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    i.add_argument("response", metavar="RESPONSE_FILE", help="the chat response (markdown or text); - reads stdin")
    i.add_argument("--out", metavar="DIR", default="llm_accepted", help="where accepted heuristics go (default ./llm_accepted)")
    i.add_argument("--model", metavar="NAME", help="the model that wrote the response, for the provenance header")
    i.add_argument("--dry-run", action="store_true", help="check and report, write nothing")
    add_output_flags(i)
    i.set_defaults(func=run, llm_func=_ingest)

    g = sp.add_parser("generate", help="generate heuristics through an OpenAI-compatible endpoint, with repair",
                      description="Send the prompt to POST {base_url}/chat/completions, ingest the answer, and send each rejected "
                                  "candidate back with its diagnostics for repair, up to K rounds. Accepted files are written as "
                                  "soon as they are accepted. Every request, response, diagnostic and decision goes to the run "
                                  "log (JSON lines; the API key is redacted). Timeouts, 429 (Retry-After honoured), 5xx and "
                                  "connection errors are retried with exponential backoff.",
                      epilog="examples:\n  OPENAI_API_KEY=sk-... hdslc llm generate --model gpt-4o-mini --n 5\n"
                             "  hdslc llm generate --model local --base-url http://127.0.0.1:8080/v1 --max-repairs 3\n"
                             "  hdslc llm generate --model m --api-key-env MY_KEY --log run.jsonl --json",
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    g.add_argument("--model", required=True, metavar="M", help="the model name the endpoint expects")
    g.add_argument("--base-url", metavar="URL", default=None,
                   help="the endpoint's base URL (default: $OPENAI_BASE_URL, else https://api.openai.com/v1)")
    g.add_argument("--n", type=positive_int, metavar="N", help="heuristics to ask for (default 5; with --task, as many as the task says)")
    g.add_argument("--max-repairs", type=count_int, default=2, metavar="K", help="repair rounds per rejected candidate (default 2)")
    g.add_argument("--out", metavar="DIR", default="llm_accepted", help="where accepted heuristics go (default ./llm_accepted)")
    g.add_argument("--log", metavar="FILE", help="the run log, JSON lines (default DIR/generate-<time>.jsonl)")
    g.add_argument("--timeout", type=_seconds, default=120.0, metavar="S", help="seconds per request (default 120)")
    g.add_argument("--api-key-env", metavar="VAR", default="OPENAI_API_KEY", help="environment variable holding the API key (default OPENAI_API_KEY; optional for local servers)")
    g.add_argument("--temperature", type=float, default=0.7, metavar="T", help="sampling temperature (default 0.7)")
    g.add_argument("--retries", type=count_int, default=4, metavar="R", help="retries per request on timeouts, 429, 5xx, connection errors (default 4)")
    g.add_argument("--retry-delay", type=_delay, default=1.0, metavar="S", help="first backoff delay, doubled each retry (default 1 s, at most 30 s)")
    g.add_argument("--task", metavar="TEXT", help="the task, instead of the default; the format and naming rules stay")
    g.add_argument("--examples", nargs="+", metavar="FILE", help="example .hdsl files or shipped heuristic names")
    add_output_flags(g)
    g.set_defaults(func=run, llm_func=_generate)

    s = sp.add_parser("screen", help="compile accepted candidates next to the library and evaluate them on small cells",
                      description="Check and compile every .hdsl in DIR together with the shipped heuristics, then evaluate each "
                                  "program on small cells (REDSxBLUES, every blue running it with default parameters). "
                                  "With --marginal, measure instead what each candidate adds to the library: a short Stage 1 "
                                  "GA per cell with the library plus the candidate against the library alone, on common random "
                                  "numbers, reported on held-out episodes with a paired interval that includes the GA's "
                                  "run-to-run variation (docs/llm.md, \"Marginal screening\"). --marginal exits 0 when at least "
                                  "one candidate helps (its interval lies above 0), 1 when none does, 2 on usage or IO errors.",
                      epilog="examples:\n  hdslc llm screen llm_accepted\n  hdslc llm screen cands --cells 1x1,2x2,3x4 --episodes 128 --json\n"
                             "  hdslc llm screen cands --marginal\n"
                             "  hdslc llm screen cands --marginal --cells 3x3,4x4 --replicates 4 --json\n"
                             "  hdslc llm screen cands --marginal --base straight,circle,chase --population 16 --generations 4",
                      formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("dir", metavar="DIR", help="the folder of accepted candidates")
    s.add_argument("--cells", default=None, metavar="RxB,...",
                   help="cells to evaluate, reds x blues (default 1x1,2x2; with --marginal 2x3,3x4,4x6)")
    s.add_argument("--episodes", type=positive_int, default=None, metavar="N",
                   help="episodes per cell (default 64); with --marginal, the GA's fitness episodes per team and generation (default 16)")
    s.add_argument("--seed", type=int, default=0, help="seed of the episodes (default 0)")
    s.add_argument("--scenario", metavar="NAME", default=None,
                   help="the simulator's named scenario (default: SimConfig's default; docs/simulator.md)")
    m = s.add_argument_group("marginal screening (with --marginal)")
    m.add_argument("--marginal", action="store_true", help="measure each candidate's lift to the library instead of its own win rate")
    m.add_argument("--base", metavar="NAME,...", default=None,
                   help="the library to measure against: shipped heuristic names (default: every shipped heuristic)")
    m.add_argument("--population", type=positive_int, default=None, metavar="N", help="the short GA's population (default 32)")
    m.add_argument("--generations", type=positive_int, default=None, metavar="N", help="its generations (default 6)")
    m.add_argument("--heldout", type=positive_int, default=None, metavar="N",
                   help="held-out episodes the arms' top teams are compared on (default 128)")
    m.add_argument("--replicates", type=positive_int, default=None, metavar="K",
                   help="GA runs per cell and arm, at least 2 (default 2); more narrows the interval")
    add_output_flags(s)
    s.set_defaults(func=run, llm_func=_screen)

    _add_evolve(sp)

    p.set_defaults(func=run, llm_func=None, _llm_parser=p)


EVOLVE_EPILOG = """\
examples:
  hdslc llm evolve --model qwen2.5-coder --base-url http://127.0.0.1:8080/v1 --out runs/ev   (llama.cpp's llama-server)
  OPENAI_API_KEY=sk-... hdslc llm evolve --model gpt-4o-mini --out runs/ev --rounds 5 --max-requests 80
  hdslc llm evolve --config evolve.toml --out runs/ev --json
  (kill it and run the same command again: it resumes, replaying the stored replies;
   --rounds and --max-requests may be raised to extend a finished run)

exit status: 0 when something was kept, 1 when nothing was, 2 on a usage, settings,
IO or run-folder error.
"""


def _fraction(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _add_evolve(sp: Any) -> None:
    e = sp.add_parser("evolve", help="grow the library with a model, keeping only the heuristics that help (resumable)",
                      description="Each round: build a prompt from the library's scoreboard (how often the best teams of a "
                                  "short GA use each heuristic, the cells where they win least, the most used sources), ask "
                                  "for N heuristics, ingest and repair them, screen each by its marginal value to the library "
                                  "(a short Stage 1 GA with the library plus the candidate against the library alone, common "
                                  "random numbers, a paired interval on the lift), and keep those whose lift is significant, "
                                  "in OUT/library/ with their provenance. Every reply is stored as it arrives; OUT/index.html "
                                  "is the report. Settings come from --config (TOML), then the flags.",
                      epilog=EVOLVE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    e.add_argument("--out", required=True, metavar="RUN", help="the run folder (created, or resumed)")
    e.add_argument("--config", metavar="FILE", help="a TOML file of settings (top-level loop settings, [endpoint], [screen]); flags override it")
    e.add_argument("--model", metavar="M", help="the model name the endpoint expects")
    e.add_argument("--base-url", metavar="URL", help="the endpoint's base URL (default: $OPENAI_BASE_URL, else https://api.openai.com/v1)")
    e.add_argument("--api-key-env", metavar="VAR", help="environment variable holding the API key (default OPENAI_API_KEY; optional for local servers)")
    g = e.add_argument_group("the loop's budget")
    g.add_argument("--rounds", type=positive_int, metavar="N", help="rounds (default 3)")
    g.add_argument("--candidates", type=positive_int, metavar="N", help="heuristics asked for, and screened at most, per round (default 5)")
    g.add_argument("--max-repairs", type=count_int, metavar="K", help="repair rounds per rejected candidate (default 2)")
    g.add_argument("--max-requests", type=positive_int, metavar="N", help="hard cap on HTTP requests sent, repairs and retries included, across resumes (default 100)")
    g.add_argument("--temperature", type=_fraction, metavar="T", help="sampling temperature (default 0.7)")
    g.add_argument("--base", metavar="LIB", help="the base library: shipped (default), shipped names and/or folders, comma-separated")
    g.add_argument("--top", type=count_int, metavar="N", help="the most used heuristics quoted in full in the prompt (default 3)")
    n = e.add_argument_group("the endpoint (may change when resuming)")
    n.add_argument("--timeout", type=_seconds, metavar="S", help="seconds per request (default 120)")
    n.add_argument("--retries", type=count_int, metavar="R", help="retries per request on timeouts, 429, 5xx, connection errors (default 4)")
    n.add_argument("--retry-delay", type=_delay, metavar="S", help="first backoff delay, doubled each retry (default 1 s, at most 30 s)")
    c = e.add_argument_group("the marginal screen")
    c.add_argument("--cells", metavar="RxB,...", help="cells screened, reds x blues (default 2x3,3x4,4x6)")
    c.add_argument("--population", type=positive_int, metavar="N", help="GA population (default 32)")
    c.add_argument("--generations", type=positive_int, metavar="N", help="GA generations (default 6)")
    c.add_argument("--episodes", type=positive_int, metavar="N", help="episodes per fitness evaluation (default 16)")
    c.add_argument("--heldout", type=positive_int, metavar="N", help="held-out episodes the top teams are measured on (default 128)")
    c.add_argument("--replicates", type=positive_int, metavar="N", help="GA runs per arm and cell, at least 2 (default 2)")
    c.add_argument("--seed", type=count_int, metavar="S", help="seed; round k's episodes come from seed + k (default 0)")
    c.add_argument("--confidence", type=_fraction, metavar="C", help="confidence of the paired interval (default 0.95)")
    c.add_argument("--bootstrap", type=positive_int, metavar="N", help="bootstrap resamples (default 2000)")
    c.add_argument("--scenario", metavar="NAME", help="the simulator's named scenario (default: SimConfig's default)")
    add_output_flags(e)
    e.set_defaults(func=run, llm_func=_evolve)


def run(args: argparse.Namespace, ui: Any) -> int:
    if args.llm_func is None:
        args._llm_parser.print_help(sys.stderr)
        return EXIT_USAGE
    return args.llm_func(args, ui)


# ------------------------------------------------------------------ helpers


def _examples(items):
    from hdsl.llm.prompt import load_examples

    try:
        examples = load_examples(items)
    except (OSError, UnicodeDecodeError) as exc:
        name = getattr(exc, "filename", None) or (items[0] if items else "")
        raise UsageError(f"cannot read example {name}: {getattr(exc, 'strerror', None) or exc}") from None
    return examples


def _check_examples(examples, ui) -> int | None:
    """Examples must check: a broken example teaches the model a broken language."""
    from hdsl.dsl.checker import check_source
    from hdsl.dsl.diagnostics import render

    bad = 0
    for label, text in examples:
        _, diags = check_source(text, label)
        for d in diags:
            ui.error(render(d, text))
        bad += bool(diags)
    if bad:
        ui.error(f"hdslc llm: {bad} example{'s' * (bad != 1)} do not check; fix or drop them")
        return EXIT_DIAGNOSTICS
    return None


def _text(value) -> Any:
    from rich.text import Text

    return Text("" if value is None else str(value))


_STYLE = {"accepted": "green", "rejected": "red", "duplicate": "yellow", "ignored": "dim"}


def _outcome_table(outcomes, title: str):
    from rich.table import Table
    from rich.text import Text

    t = Table(title=title, title_justify="left")
    t.add_column("#", justify="right", no_wrap=True)
    t.add_column("where")
    t.add_column("name", no_wrap=True)
    t.add_column("status", no_wrap=True)
    t.add_column("detail", overflow="fold")
    for o in outcomes:
        detail = o.path if o.status == "accepted" and o.path else o.reason
        if o.renamed_from and o.path:
            detail = f"{o.path} (renamed from '{o.renamed_from}')"
        rnd = f" (repair {o.round} of #{o.repair_of})" if o.repair_of is not None else f" (round {o.round})" if o.round else ""
        t.add_row(str(o.candidate.index) if o.repair_of is None else f"#{o.repair_of}.{o.round}", _text(o.candidate.where() + rnd), _text(o.name or ""),
                  Text(o.status, style=_STYLE.get(o.status, "")), _text(detail))
    return t


def _counts_line(counts: dict) -> str:
    return ", ".join(f"{v} {k}" for k, v in counts.items())


# ------------------------------------------------------------------ prompt


def _n(args) -> int | None:
    """--n, or 5 for the default task; a custom --task without --n leaves the count to the task."""
    from hdsl.llm.prompt import DEFAULT_N

    if args.n is not None:
        return args.n
    return None if args.task else DEFAULT_N


def _prompt(args, ui) -> int:
    from hdsl.llm.prompt import build_prompt

    examples = _examples(args.examples)
    bad = _check_examples(examples, ui)
    if bad is not None:
        return bad
    n = _n(args)
    text = build_prompt(task=args.task, n=n, examples=examples)
    if ui.json:
        ui.emit_json({"prompt": text, "n": n, "examples": [label for label, _ in examples], "chars": len(text)})
    else:
        ui.out(text)
    return EXIT_OK


# ------------------------------------------------------------------ ingest


def _read_response(path: str) -> tuple[str, str, list[str]]:
    """(text, label, warnings). Reads at most a little over the size limit."""
    from hdsl.llm.ingest import MAX_RESPONSE_CHARS

    limit = MAX_RESPONSE_CHARS * 4 + 4  # UTF-8: at most 4 bytes a character
    warnings = []
    try:
        if path == "-":
            data = sys.stdin.buffer.read(limit + 1)
            label = "<stdin>"
        else:
            with open(path, "rb") as fh:
                data = fh.read(limit + 1)
            label = path
    except OSError as exc:
        raise UsageError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        text = data.decode("utf-8", "replace")
        if len(data) <= limit:  # (a file cut at the limit may end inside a character: it is refused anyway)
            warnings.append(f"{label}: not valid UTF-8 (first bad byte at offset {exc.start}); bad bytes were replaced by U+FFFD")
    # more than `limit` bytes decode to more than MAX_RESPONSE_CHARS characters: ingest refuses it
    return text, label, warnings


def _ingester(out: str, source: str, model: str | None, extra=(), dry_run: bool = False):
    from hdsl.llm.ingest import DedupIndex, Ingester, Provenance

    out_dir = Path(out)
    if dry_run:  # deduplicate against DIR as usual, write nothing
        return Ingester(None, Provenance(source, model, extra=tuple(extra)), DedupIndex.for_dir(out_dir))
    if out_dir is not None:
        if out_dir.exists() and not out_dir.is_dir():
            raise UsageError(f"{out_dir}: not a directory")
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"{out_dir}: cannot create: {exc.strerror or exc}") from None
    return Ingester(out_dir, Provenance(source, model, extra=tuple(extra)))


def _report_outcomes(ui, outcomes, title: str, extra_json: dict) -> int:
    from hdsl.llm.ingest import summarize

    counts = summarize(outcomes)
    if ui.json:
        ui.emit_json({**extra_json, "counts": counts, "candidates": [o.to_json() for o in outcomes]})
    else:
        ui.table(_outcome_table(outcomes, title))
        if not ui.quiet:
            for o in outcomes:
                if o.status == "rejected" and o.rendered:
                    ui.error(o.rendered)
        if not ui.quiet or not counts["accepted"]:
            (ui.out if counts["accepted"] else ui.error)(_counts_line(counts))
    return EXIT_OK if counts["accepted"] else EXIT_DIAGNOSTICS


def _ingest(args, ui) -> int:
    text, label, warnings = _read_response(args.response)
    for w in warnings:
        ui.error(f"warning: {w}")
    ing = _ingester(args.out, label, args.model, dry_run=args.dry_run)
    try:
        outcomes = ing.ingest_text(text, label)
    except OSError as exc:
        raise UsageError(f"{args.out}: cannot write: {exc.strerror or exc}") from None
    return _report_outcomes(ui, outcomes, f"candidates in {label}", {"source": label, "out": None if args.dry_run else args.out, "model": args.model})


# ------------------------------------------------------------------ generate


def _generate(args, ui) -> int:
    from hdsl.llm.client import DEFAULT_BASE_URL, ChatClient, RetryPolicy, check_base_url
    from hdsl.llm.generate import generate
    from hdsl.llm.prompt import build_prompt
    from hdsl.llm.runlog import RunLog

    base_url = args.base_url or os.environ.get("OPENAI_BASE_URL") or DEFAULT_BASE_URL
    try:
        base_url = check_base_url(base_url)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    api_key = os.environ.get(args.api_key_env) or None
    if api_key is None and "api.openai.com" in base_url:
        raise UsageError(f"no API key: set ${args.api_key_env} (or --api-key-env VAR), or give --base-url of a local server")
    examples = _examples(args.examples)
    bad = _check_examples(examples, ui)
    if bad is not None:
        return bad
    n = _n(args)
    prompt = build_prompt(task=args.task, n=n, examples=examples)
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    ing = _ingester(args.out, f"{base_url} chat", args.model, extra=[("run", stamp)])
    log_path = Path(args.log) if args.log else Path(args.out) / f"generate-{stamp}.jsonl"
    try:
        log = RunLog(log_path, secrets=(api_key,) if api_key else ())
    except OSError as exc:
        raise UsageError(f"{log_path}: cannot write the run log: {exc.strerror or exc}") from None

    def on_event(e: dict) -> None:
        log(e)
        if ui.json or ui.quiet:
            return
        kind = e.get("event")
        if kind == "request":
            ui.info(f"→ request (attempt {e['attempt']}) to {e['url']}")
        elif kind == "retry":
            ui.error(f"  {e['kind']}: {e['message']}; retrying in {e['delay_s']:.3g} s")
        elif kind == "error":
            ui.error(f"  request failed: {e['message']}")
        elif kind == "response":
            ui.info(f"← reply in {e['seconds']:.3g} s ({len(e.get('content') or '')} characters)")
        elif kind == "candidate":
            ui.info(f"  candidate {e['candidate']}{' (repair ' + str(e['round']) + ')' if e['round'] else ''}: {e['status']}"
                    f"{' ' + e['name'] if e.get('name') else ''}")

    retry = RetryPolicy(retries=args.retries, base_delay=args.retry_delay)
    client = ChatClient(base_url, args.model, api_key=api_key, timeout=args.timeout, temperature=args.temperature,
                        retry=retry, on_event=on_event)
    log({"event": "run-start", "base_url": base_url, "model": args.model, "n": n, "max_repairs": args.max_repairs,
         "timeout": args.timeout, "temperature": args.temperature, "retries": args.retries, "out": args.out,
         "api_key_env": args.api_key_env, "key_given": bool(api_key), "prompt": prompt})
    try:
        report = generate(client, ing, prompt, n=n, max_repairs=args.max_repairs, source=f"{base_url} chat", log=log)
    except OSError as exc:
        log({"event": "run-end", "error": str(exc)})
        raise UsageError(f"{args.out}: cannot write: {exc.strerror or exc}") from None
    except KeyboardInterrupt:
        log({"event": "run-end", "error": "interrupted"})  # files accepted so far are already written
        raise
    else:
        summary = report.summary()
        log({"event": "run-end", **summary, "lineages": [ln.to_json() for ln in report.lineages], "errors_detail": report.errors})
    finally:
        log.close()

    accepted = bool(report.accepted)
    if ui.json:
        ui.emit_json({"summary": summary, "log": str(log_path), "lineages": [ln.to_json() for ln in report.lineages],
                      "errors": report.errors, "candidates": [o.to_json() for o in report.outcomes]})
    else:
        ui.table(_outcome_table(report.outcomes, f"candidates from {args.model}"))
        if not ui.quiet:
            for ln in report.lineages:
                if ln.final == "rejected" and ln.first.rendered:
                    ui.error(ln.first.rendered)
        line = (f"{summary['candidates']} candidates: {summary['accepted_first_time']} accepted first time, "
                f"{summary['accepted_after_repair']} after repair, {summary['duplicates']} duplicates, "
                f"{summary['still_rejected']} rejected; {summary['requests']} requests, {summary['errors']} failed; log: {log_path}")
        if not ui.quiet or not accepted:
            (ui.out if accepted else ui.error)(line)
    if accepted:
        return EXIT_OK
    if report.errors and not report.lineages:
        ui.error(f"hdslc llm generate: error: {report.errors[-1]['message']}")
        return EXIT_USAGE
    return EXIT_DIAGNOSTICS


# ------------------------------------------------------------------ screen


_MARGINAL_FLAGS = ("base", "population", "generations", "heldout", "replicates")


def _files_table(build, directory: Path, ui) -> None:
    """The candidate files' statuses, and each rejected file's diagnostics (not with --json)."""
    if ui.json:
        return
    from rich.table import Table
    from rich.text import Text

    t = Table(title=f"candidates in {directory}", title_justify="left")
    t.add_column("file")
    t.add_column("programs")
    t.add_column("status")
    t.add_column("detail")
    for f in build.files:
        t.add_row(_text(f.path), _text(", ".join(f.names)), Text(f.status, style="green" if f.status == "ok" else "red"), _text(f.detail))
    ui.table(t)
    if not ui.quiet:
        for f in build.files:
            if f.status != "ok" and f.rendered:
                ui.error(f.rendered)


def _screen(args, ui) -> int:
    from hdsl.llm.screen import SimulatorUnavailable, build_screen_table, parse_cells, screen_candidates

    if not args.marginal:
        given = [f"--{f}" for f in _MARGINAL_FLAGS if getattr(args, f) is not None]
        if given:
            raise UsageError(f"{given[0]} needs --marginal")
    try:
        cells = parse_cells(args.cells) if args.cells is not None else None
    except ValueError as exc:
        raise UsageError(f"--cells: {exc}") from None
    directory = Path(args.dir)
    if not directory.is_dir():
        raise UsageError(f"{directory}: no such directory")
    config = _scenario_config(args.scenario)
    if args.marginal:
        return _screen_marginal(args, ui, directory, cells, config)
    cells = cells or parse_cells("1x1,2x2")
    episodes = 64 if args.episodes is None else args.episodes
    build = build_screen_table(directory)
    files = [f.to_json() for f in build.files]
    bad_files = [f for f in build.files if f.status != "ok"]
    result: dict = {"dir": str(directory), "files": files, "cells": [f"{r}x{b}" for r, b in cells], "episodes": episodes, "seed": args.seed,
                    "scenario": config.scenario}
    _files_table(build, directory, ui)
    if not ui.json and not build.files:
        ui.info(f"{directory}: no .hdsl candidates; screening the shipped library alone")

    if build.table is None:
        if ui.json:
            ui.emit_json({**result, "error": build.error})
        ui.error(f"hdslc llm screen: error: {build.error}")
        return EXIT_DIAGNOSTICS
    try:
        rows = screen_candidates(build.table, cells, episodes, args.seed, build.candidates, config)
    except SimulatorUnavailable as exc:
        if ui.json:
            ui.emit_json({**result, "compiled": list(build.table.names), "simulator": "unavailable", "error": str(exc)})
        ui.error(f"hdslc llm screen: {exc}")
        return EXIT_USAGE
    result["rows"] = [{"name": r.name, "origin": r.origin, "win_rates": dict(zip(result["cells"], r.win_rates))} for r in rows]
    if ui.json:
        ui.emit_json(result)
    else:
        from rich.table import Table
        from rich.text import Text

        t = Table(title=f"win rate, {episodes} episodes per cell, seed {args.seed}", title_justify="left")
        t.add_column("heuristic")
        t.add_column("origin")
        for c in result["cells"]:
            t.add_column(c, justify="right")
        for r in sorted(rows, key=lambda r: -sum(r.win_rates)):
            t.add_row(_text(r.name), Text(r.origin, style="cyan" if r.origin == "candidate" else ""), *(f"{w:.3f}" for w in r.win_rates))
        ui.table(t)
    return EXIT_DIAGNOSTICS if bad_files else EXIT_OK


# ------------------------------------------------------------------ screen --marginal

# the settings' names in MarginalError messages, as the flags that set them
_SETTING_FLAGS = {"cells": "--cells", "population": "--population", "generations": "--generations", "episodes": "--episodes",
                  "heldout_episodes": "--heldout", "replicates": "--replicates", "seed": "--seed"}


def _marginal_settings(args, cells):
    from hdsl.runtime.marginal import MarginalError, MarginalSettings

    given = {"cells": tuple(cells) if cells is not None else None, "population": args.population,
             "generations": args.generations, "episodes": args.episodes, "heldout_episodes": args.heldout,
             "replicates": args.replicates, "seed": args.seed}
    settings = MarginalSettings(**{k: v for k, v in given.items() if v is not None})
    try:
        settings.check()
    except MarginalError as exc:
        name, _, rest = str(exc).partition(": ")
        raise UsageError(f"{_SETTING_FLAGS.get(name, name)}: {rest}" if rest else str(exc)) from None
    return settings


def _base_names(text: str | None, shipped: tuple[str, ...]) -> list[str]:
    if text is None:
        return list(shipped)
    names = [n.strip() for n in text.split(",")]
    if not all(names):
        raise UsageError(f"--base: expected shipped heuristic names separated by commas, got {text!r}")
    for n in names:
        if n not in shipped:
            raise UsageError(f"--base: {n!r} is not a shipped heuristic (shipped: {', '.join(shipped)})")
    if len(set(names)) != len(names):
        raise UsageError(f"--base: a name is given twice in {text!r}")
    return names


def _signed(x: float) -> str:
    return f"{x:+.3f}"


def _marginal_tables(ui, res, title: str) -> None:
    from rich.table import Table
    from rich.text import Text

    base = res.base
    t = Table(title=f"the library alone ({len(base['names'])} heuristics): held-out P of the GA's top teams", title_justify="left")
    t.add_column("cell")
    t.add_column("top-10%", justify="right")
    t.add_column("best", justify="right")
    t.add_column("most used by the top teams")
    for c in base["cells"]:
        used = sorted(((v, k) for k, v in c["usage"].items() if v > 0), reverse=True)[:3]
        t.add_row(c["cell"], f"{c['top10']:.3f}", f"{c['best']:.3f}", _text(", ".join(f"{k} {v:.0%}" for v, k in used)))
    ui.table(t)
    t = Table(title=title, title_justify="left")
    t.add_column("candidate", no_wrap=True)
    t.add_column(Text("lift [interval]"), justify="right", no_wrap=True)
    t.add_column("pick rate", justify="right")
    t.add_column("verdict", no_wrap=True)
    t.add_column("per cell: lift (pick rate)")
    style = {"helps": "green", "hurts": "red", "no-lift": "yellow"}
    for c in sorted(res.candidates, key=lambda c: -c.lift):
        cells = "  ".join(f"{pc['cell']} {_signed(pc['lift'])} ({pc['pick_rate']:.2f})" for pc in c.per_cell)
        t.add_row(_text(c.name), f"{_signed(c.lift)} [{_signed(c.lo)}, {_signed(c.hi)}]", f"{c.pick_rate:.2f}",
                  Text(c.verdict, style=style.get(c.verdict, "")), cells)
    ui.table(t)


def _scenario_config(name: str | None):
    """SimConfig for --scenario NAME (None: the default), or a UsageError naming the known ones."""
    from hdsl.runtime.config import SimConfig, check_scenario

    if name is None:
        return SimConfig()
    try:
        return SimConfig(scenario=check_scenario(name))
    except ValueError as exc:
        raise UsageError(f"--scenario: {exc}") from None


def _screen_marginal(args, ui, directory: Path, cells, config) -> int:
    from hdsl.llm.screen import build_screen_table
    from hdsl.runtime.compile_cache import use_compile_cache
    from hdsl.runtime.devices import use_cpu_cores

    settings = _marginal_settings(args, cells)
    use_cpu_cores()  # before JAX starts: one CPU device per core
    use_compile_cache()
    build = build_screen_table(directory)
    result: dict = {"dir": str(directory), "files": [f.to_json() for f in build.files], "scenario": config.scenario, "marginal": None}
    _files_table(build, directory, ui)
    if build.table is None:
        if ui.json:
            ui.emit_json({**result, "error": build.error})
        ui.error(f"hdslc llm screen: error: {build.error}")
        return EXIT_DIAGNOSTICS
    base = _base_names(args.base, build.shipped)
    candidates = list(build.candidates)
    if not candidates:
        if ui.json:
            ui.emit_json({**result, "error": "no candidates to screen"})
        ui.error(f"hdslc llm screen: {directory}: no candidate checked and compiled; nothing to screen")
        return EXIT_DIAGNOSTICS
    table = build.table if base == list(build.shipped) else build.table.subset(base + candidates)

    from hdsl.runtime.marginal import marginal_screen
    from hdsl.runtime.sim import default_red_table

    n_eps = settings.episodes_for(len(candidates))
    ui.info(f"screening {len(candidates)} candidate{'s' * (len(candidates) != 1)} against {len(base)} heuristics on "
            f"{', '.join(f'{r}x{b}' for r, b in settings.cells)}: {n_eps:,} episodes")
    if ui.quiet or ui.json:
        res = marginal_screen(table, base, candidates, config, default_red_table(), settings)
    else:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

        with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[status]}"),
                      TimeElapsedColumn(), TimeRemainingColumn(), console=ui.err_console, transient=True) as bar:
            task = bar.add_task("GA runs", total=None, status="compiling")

            def progress(event, **info):
                if event == "start":
                    bar.update(task, total=info["runs"])
                elif event == "run":
                    r, b = info["cell"]
                    bar.update(task, completed=info["index"], status=f"{info['arm']} {r}x{b} replicate {info['replicate'] + 1}")

            res = marginal_screen(table, base, candidates, config, default_red_table(), settings, progress=progress)
    helping = res.helping()
    if ui.json:
        ui.emit_json({**result, "marginal": res.to_json()})
    else:
        s = settings
        _marginal_tables(ui, res, f"lift in held-out P (top-10% of a {s.population} x {s.generations} GA, {s.replicates} replicates, "
                                  f"{s.heldout_episodes} held-out episodes; {s.confidence:.0%} paired interval), seed {s.seed}")
        line = (f"{len(helping)} of {len(res.candidates)} candidates help; {res.episodes:,} episodes in {res.seconds:.1f} s")
        if not ui.quiet or not helping:
            (ui.out if helping else ui.error)(line)
    return EXIT_OK if helping else EXIT_DIAGNOSTICS


# ------------------------------------------------------------------ evolve


def _round_table(summary: dict, kept: list, rejected: list):
    from rich.table import Table
    from rich.text import Text

    t = Table(title=f"round {summary['round']}: {summary['asked']} asked, {summary['answered']} answered, "
                    f"{summary['accepted']} accepted, {summary['screened']} screened, {summary['kept']} kept; "
                    f"{summary['requests']} requests, {summary['episodes']:,} episodes", title_justify="left")
    t.add_column("candidate", no_wrap=True)
    t.add_column("decision", no_wrap=True)
    t.add_column("lift [interval]", justify="right", no_wrap=True)
    t.add_column("pick", justify="right")
    t.add_column("detail", overflow="fold")
    for c in kept + rejected:
        lift = f"{c['lift']:+.3f} [{c['lo']:+.3f}, {c['hi']:+.3f}]" if "lift" in c else ""
        pick = f"{c['pick_rate']:.0%}" if "pick_rate" in c else ""
        detail = c.get("detail") or ""
        t.add_row(_text(c.get("name") or "—"), Text(c["reason"], style="green" if c["reason"] == "kept" else "red" if c["reason"] == "hurts" else "yellow"),
                  lift, pick, _text(detail))
    return t


def _summary_table(result):
    from rich.table import Table

    t = Table(title=f"hdslc llm evolve: {len(result.kept)} kept in {len(result.rounds)} rounds; {result.requests} of at most "
                    f"{result.max_requests} requests; {result.episodes:,} episodes", title_justify="left")
    for col in ("round", "asked", "accepted", "screened", "kept", "rejected, by reason", "best lift", "requests"):
        t.add_column(col, justify="right" if col not in ("rejected, by reason", "best lift") else "left")
    for r in result.rounds:
        best = r.get("best")
        t.add_row(str(r["round"]), str(r["asked"]), str(r["accepted"]), str(r["screened"]), str(r["kept"]),
                  _text(", ".join(f"{n} {why}" for why, n in sorted(r["rejected"].items())) or "—"),
                  _text(f"{best['name']} {best['lift']:+.3f} [{best['lo']:+.3f}, {best['hi']:+.3f}]" if best else "—"),
                  str(r["requests"]) + (" (cap)" if r.get("cap_reached") else ""))
    return t


def _evolve(args, ui) -> int:
    from hdsl.llm.evolve import FLAGS, evolve_library, load_settings

    # each setting's flag (evolve.FLAGS) names its argparse dest: --max-repairs is args.max_repairs
    dests = {flag.replace("-", "_"): dotted for dotted, flag in FLAGS.items()}
    overrides = {dotted: getattr(args, dest) for dest, dotted in dests.items() if getattr(args, dest) is not None}
    if args.config is not None and not Path(args.config).is_file():
        raise UsageError(f"--config {args.config}: no such file")
    settings = load_settings(args.config, overrides)  # ConfigError: exit 2, naming the flag or the file's setting
    from hdsl.runtime.compile_cache import use_compile_cache
    from hdsl.runtime.devices import use_cpu_cores

    use_cpu_cores()  # before anything starts JAX: the screen's evaluation uses every core
    use_compile_cache()

    def progress(event: str, **info) -> None:
        if ui.json or ui.quiet:
            return
        if event == "round":
            ui.info(f"round {info['round']} of {info['rounds']}: library of {info['library']} heuristics")
        elif event == "request":
            ui.info(f"  → request {info['sent']} (round {info['round']}, #{info['seq']}, attempt {info['attempt']})")
        elif event == "retry":
            ui.error(f"  {info.get('kind')}: {info.get('message')}; retrying in {info.get('delay_s', 0):.3g} s")
        elif event == "error":
            ui.error(f"  request failed: {info.get('message')}")
        elif event == "replay":
            ui.info(f"  ↺ stored reply {info['seq']} of round {info['round']} ({info.get('status')})")
        elif event == "candidate":
            ui.info(f"  candidate{' (repair ' + str(info['repair']) + ')' if info.get('repair') else ''}: "
                    f"{info.get('status')} {info.get('name') or ''}")
        elif event == "screen":
            ui.info(f"  screening {len(info['candidates'])} candidate(s) against a library of {info['library']} "
                    f"({'round ' + str(info['round']) if info['round'] else 'the base library alone'})")
        elif event == "screen-progress" and info.get("args") == ["start"]:
            ui.info(f"    {info.get('runs')} GA runs, {info.get('episodes', 0):,} episodes")
        elif event == "round-done":
            ui.table(_round_table(info["summary"], info["kept"], info["rejected"]))
        elif event == "warning":
            ui.error(f"warning: {info.get('message')}")
        elif event == "stopped":
            ui.error(f"stopped: {info['reason']} ({info['sent']} requests sent)")

    result = evolve_library(settings, args.out, progress=progress)
    if ui.json:
        ui.emit_json(result.to_json())
    else:
        ui.table(_summary_table(result))
        line = (f"{len(result.kept)} kept ({', '.join(c['name'] for c in result.kept) or 'none'}), {len(result.rejected)} rejected; "
                f"{result.requests} requests; report: {result.report}")
        (ui.out if result.kept else ui.error)(line) if not ui.quiet or not result.kept else None
    return EXIT_OK if result.kept else EXIT_DIAGNOSTICS
