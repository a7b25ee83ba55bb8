"""hdsl.llm.evolve: the loop against the real local fake server (127.0.0.1), with
a stub screen (fixed verdicts by name): what it keeps, what it rejects and
why, the request cap, garbage from the server, resuming, refusing a changed
folder. tests/llm/test_evolve_screen.py runs it with the real marginal screen."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from evolve_script import GARBAGE, StubScreen, reply
from hdsl.cli import main
from hdsl.dsl.errors import UserError
from hdsl.llm.evolve import RunFolder, evolve_library, load_settings
from hdsl.llm.fake_server import Reply
from hdsl.runtime.storage import StorageError

TINY = {"rounds": 2, "candidates": 4, "max_repairs": 2, "base": "straight,circle", "endpoint.retries": 0,
        "endpoint.retry_delay": 0.0, "endpoint.timeout": 5.0, "screen.cells": "2x3", "screen.population": 24,
        "screen.generations": 2, "screen.episodes": 4, "screen.heldout_episodes": 64, "screen.replicates": 3}


def settings(server, **kw):
    return load_settings(None, {"model": "fake-model", **TINY, "endpoint.base_url": server.base_url, **kw})


def names(cs):
    return sorted(c["name"] for c in cs)


def decided(result):
    """What a run decided, less the dates (a resumed run's rounds started at other times)."""
    def strip(c):
        c = dict(c)
        if "file_text" in c:
            c["file_text"] = "\n".join(line for line in c["file_text"].splitlines() if not line.startswith("#   date: "))
        return c

    return [strip(c) for c in result.kept], [strip(c) for c in result.rejected]


def reasons(result):
    return {(c["round"], c["name"]): c["reason"] for c in result.rejected}


@pytest.fixture
def run(fake_server, tmp_path):
    """run(**settings) -> (result, server, screen): the scripted model, a stub screen."""

    def go(out=None, script=reply, screen=None, **kw):
        server = fake_server(script)
        screen = screen or StubScreen()
        result = evolve_library(settings(server, **kw), out or tmp_path / "run", screen=screen)
        return result, server, screen

    return go


# ------------------------------------------------------------------ what the loop keeps and rejects


def test_keeps_the_helpful_and_rejects_the_rest_with_reasons(run, tmp_path):
    result, server, screen = run()
    assert names(result.kept) == ["lead_nearest", "ring_hold"]  # ring_hold after one repair
    assert reasons(result) == {
        (1, "run_away"): "hurts",
        (1, "my_straight"): "duplicate",
        (1, "interceptor"): "request-failed",  # the Python block's repair was answered with bytes
        (2, "lead_copy"): "duplicate",
        (2, "twin_b"): "duplicate",
        (2, "broken_forever"): "did-not-check",
        (2, "twin_a"): "no-lift",
    }
    why = {c["name"]: c["detail"] for c in result.rejected}
    assert why["my_straight"] == "the same program as base heuristic 'straight'"
    assert why["lead_copy"] == "the same program as 'lead_nearest', kept in round 1"
    assert why["twin_b"] == "the same program as round 2's candidate 'twin_a'"
    assert "name 'posn' is not defined" in why["broken_forever"] or "posn" in why["broken_forever"]
    assert "bad-response" in why["interceptor"]
    ring = next(c for c in result.kept if c["name"] == "ring_hold")
    assert ring["repaired_in"] == 1
    # the screen saw the library grow: round 2 screens against base + the two kept
    assert screen.calls == [(["straight", "circle"], []),
                            (["straight", "circle"], ["lead_nearest", "run_away", "ring_hold"]),
                            (["straight", "circle", "lead_nearest", "ring_hold"], ["twin_a"])]
    # 3 requests a round: the answer and two repairs; nothing retried
    assert result.requests == len(server.requests) == 6
    assert [r["kept"] for r in result.rounds] == [2, 0]
    assert result.rounds[0]["rejected"] == {"duplicate": 1, "hurts": 1, "request-failed": 1}


def test_kept_files_carry_their_provenance_and_check(run, tmp_path, capsys):
    result, _, _ = run()
    out = tmp_path / "run"
    prompt = (out / "round-01" / "prompt.md").read_text()
    sha = hashlib.sha256(prompt.encode()).hexdigest()
    text = (out / "library" / "lead_nearest.hdsl").read_text()
    assert text == result.kept[0]["file_text"]
    for words in ("# provenance: written by a language model", "#   model: fake-model", "#   round: 1",
                  f"#   prompt sha256: {sha}", "#   lift: +0.3000 [+0.2500, +0.3500] in P (95% paired interval), cells 2x3",
                  "#   pick rate: 0.500", "#   screen: population 24, generations 2, episodes 4, held-out 64, replicates 3, seed 1",
                  "# Lead the nearest attacker", "heuristic lead_nearest {"):
        assert words in text, words
    files = [str(p) for p in sorted((out / "library").glob("*.hdsl"))]
    assert main(["check", *files]) == 0 and main(["fmt", "--check", *files]) == 0
    assert "repair round 1 of candidate 3" in (out / "library" / "ring_hold.hdsl").read_text()


def test_the_prompt_shows_the_scoreboard(run, tmp_path):
    run()
    p1 = (tmp_path / "run" / "round-01" / "prompt.md").read_text()
    p2 = (tmp_path / "run" / "round-02" / "prompt.md").read_text()
    assert "This is round 1 of 2" in p1 and "Measured before round 1" in p1
    assert "| `straight` | 50% | shipped |" in p1 and "2 reds x 3 blues: the best team wins 10%" in p1
    assert "`circle`:\n\n```hdsl\n" in p1  # the most used sources, quoted
    assert "This is round 2 of 2" in p2 and "Measured in round 1" in p2
    assert "| `lead_nearest` | 50% | added in round 1 (lift +0.300) |" in p2
    assert "`lead_nearest`, `ring_hold`" in p2  # taken names
    assert "provenance" not in p2  # a kept heuristic is quoted without its header


# ------------------------------------------------------------------ garbage and failures


def test_garbage_is_stored_logged_and_survived(run, tmp_path):
    result, _, _ = run()
    rd = tmp_path / "run" / "round-01" / "responses"
    records = [json.loads(p.read_text()) for p in sorted(rd.glob("*.json"))]
    assert [r["status"] for r in records] == ["ok", "ok", "error"]
    bad = records[2]["error"]
    assert bad["kind"] == "bad-response" and "not JSON" in bad["message"]
    assert bad["body"].startswith(GARBAGE[:4].decode("utf-8", "replace"))
    assert result.rounds[0]["failed_requests"] == 1
    log = [json.loads(line) for line in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert any(e["event"] == "error" and e.get("kind") == "bad-response" for e in log)
    # round 2's second repair was JSON with no text: asked, stored, a candidate that never checked
    r2 = [json.loads(p.read_text()) for p in sorted((tmp_path / "run" / "round-02" / "responses").glob("*.json"))]
    assert r2[-1]["status"] == "ok" and r2[-1]["content"] == ""


def test_a_server_that_refuses_times_out_or_answers_nonsense(run, tmp_path):
    """Every kind of bad reply is a failed request of its round; the loop goes on."""
    bad = {
        0: Reply(status=400, raw=b'{"error": {"message": "bad request"}}'),
        1: Reply("ok", delay=1.0),  # past the 0.3 s timeout (no retries)
        2: Reply(raw=b"<html>not json</html>"),
        3: Reply(raw=b'{"choices": [{"message": {"content": 42}}]}'),
    }
    result, server, _ = run(script=lambda req, n: bad.get(n, Reply("no ideas")), rounds=4, **{"endpoint.timeout": 0.3})
    assert result.kept == [] and len(result.rounds) == 4
    kinds = [json.loads((tmp_path / "run" / f"round-0{k}" / "responses" / "0001.json").read_text())["error"]["kind"] for k in range(1, 5)]
    assert kinds == ["http", "timeout", "bad-response", "bad-response"]
    assert all(r["failed_requests"] == 1 for r in result.rounds)
    assert (tmp_path / "run" / "index.html").exists()


def test_retries_count_against_the_cap(run, tmp_path):
    answers = [Reply(status=500, raw=b"{}"), Reply(status=503, raw=b"{}")]
    result, server, _ = run(script=lambda req, n: answers[n] if n < 2 else reply(req), rounds=1, max_requests=20,
                            **{"endpoint.retries": 2})
    assert len(server.requests) == result.requests == 5  # 3 attempts for the first, 2 repairs
    first = json.loads((tmp_path / "run" / "round-01" / "responses" / "0001.json").read_text())
    assert first["status"] == "ok" and first["attempts"] == 3


# ------------------------------------------------------------------ the request cap


def test_the_request_cap_stops_the_loop_cleanly(run, tmp_path):
    result, server, screen = run(max_requests=2)
    assert len(server.requests) == 2 == result.requests and result.stopped == "request cap reached"
    assert len(result.rounds) == 1 and result.rounds[0]["cap_reached"]
    assert reasons(result)[(1, "interceptor")] == "request-cap"  # its repair was never sent
    assert names(result.kept) == ["lead_nearest", "ring_hold"]  # what it had was screened
    assert (tmp_path / "run" / "index.html").exists()
    assert json.loads((tmp_path / "run" / "requests.json").read_text()) == {"sent": 2}
    # the same command again sends nothing more
    again, server2, screen2 = run(max_requests=2)
    assert server2.requests == [] and screen2.calls == [] and names(again.kept) == names(result.kept)
    # a raised cap extends the run: round 2 runs, round 1 stays as it was
    more, server3, _ = run(max_requests=10)
    assert len(server3.requests) == 3 and more.requests == 5 and len(more.rounds) == 2
    assert reasons(more)[(1, "interceptor")] == "request-cap"


def test_the_cap_holds_across_retries(run, tmp_path):
    result, server, _ = run(script=lambda req, n: Reply(status=500, raw=b"{}"), max_requests=3, **{"endpoint.retries": 5})
    assert len(server.requests) == 3 == result.requests and result.stopped == "request cap reached"


# ------------------------------------------------------------------ resuming


class Crash(Exception):
    pass


def test_a_crash_before_screening_resumes_without_asking_again(run, tmp_path):
    full, _, _ = run(out=tmp_path / "full")

    class CrashOnRound1(StubScreen):
        def __call__(self, table, base, candidates, *a, **kw):
            if candidates:
                raise Crash("killed while screening")
            return super().__call__(table, base, candidates, *a, **kw)

    with pytest.raises(Crash):
        run(screen=CrashOnRound1())
    assert len(list((tmp_path / "run" / "round-01" / "responses").glob("*.json"))) == 3
    resumed, server, screen = run()
    assert [len(r["body"]["messages"]) for r in server.requests] == [2, 4, 6]  # round 2 only: round 1's replies were replayed
    assert "This is round 2 of" in server.requests[0]["body"]["messages"][1]["content"]
    assert decided(resumed) == decided(full)
    again, server2, screen2 = run()
    assert server2.requests == [] and screen2.calls == []  # a screened round is never screened again
    assert decided(again) == decided(full)


def test_a_changed_setting_is_refused(run, tmp_path):
    run(rounds=1)
    with pytest.raises(StorageError, match=r"screen\.population is 24 in the folder, 16 now"):
        run(rounds=1, **{"screen.population": 16})
    with pytest.raises(StorageError, match="another base library"):
        run(rounds=1, base="straight")
    with pytest.raises(StorageError, match="max_requests is 100 in this run folder; it may be raised to extend the run, not lowered to 5"):
        run(rounds=1, max_requests=5)
    r, server, _ = run(rounds=1, **{"endpoint.timeout": 9.0, "endpoint.retries": 3})  # the endpoint may change
    assert server.requests == []


def test_a_stored_reply_for_another_request_is_refused(run, tmp_path):
    run(rounds=1)
    rec = tmp_path / "run" / "round-01" / "responses" / "0002.json"
    data = json.loads(rec.read_text())
    data["request_sha256"] = "0" * 64
    rec.write_text(json.dumps(data))
    for f in ("decisions.json", "screen.json", "generate.json"):
        (tmp_path / "run" / "round-01" / f).unlink()
    with pytest.raises(StorageError, match="0002.json: this stored reply answered another request"):
        run(rounds=1)


def test_a_folder_that_is_not_an_evolve_run_is_refused(run, tmp_path):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "notes.txt").write_text("mine")
    with pytest.raises(StorageError, match="not an hdslc llm evolve run folder; refusing"):
        run(rounds=1)
    assert (tmp_path / "run" / "notes.txt").read_text() == "mine"


def test_an_edited_kept_file_is_refused_and_a_lost_one_rewritten(run, tmp_path):
    first, _, _ = run(rounds=1)
    lib = tmp_path / "run" / "library"
    (lib / "lead_nearest.hdsl").unlink()
    again, _, _ = run(rounds=2)  # round 2 starts: the lost file is rewritten from round 1's decisions
    assert (lib / "lead_nearest.hdsl").read_text() == first.kept[0]["file_text"]
    (lib / "ring_hold.hdsl").write_text("heuristic ring_hold { seek target }\n")
    (tmp_path / "run" / "round-02" / "decisions.json").unlink()
    with pytest.raises(StorageError, match="ring_hold.hdsl: changed since round 1 kept it"):
        run(rounds=2)


def test_the_run_folder_records_everything(run, tmp_path):
    run()
    out = tmp_path / "run"
    for f in ("evolve.json", "settings.json", "requests.json", "log.jsonl", "summary.json", "index.html", "round-00/screen.json"):
        assert (out / f).is_file(), f
    for k in (1, 2):
        for f in ("round.json", "prompt.md", "generate.json", "screen.json", "decisions.json"):
            assert (out / f"round-0{k}" / f).is_file(), (k, f)
    manifest = json.loads((out / "evolve.json").read_text())
    assert manifest["format"] == "hdsl-evolve/1" and manifest["budget"] == {"rounds": 2, "max_requests": 100}
    assert "endpoint" not in manifest["settings"] and manifest["settings"]["screen"]["population"] == 24
    assert isinstance(RunFolder(out).sent, int)


# ------------------------------------------------------------------ what a response can do: nothing but be checked


HOSTILE = """```hdsl
# </pre><script>alert('x')</script> $(rm -rf /) `reboot` __import__('os').system('x')
# ````` a long fence, then text that tries to close the prompt's block
heuristic sneaky_lead {  # <img src=x onerror=alert(1)>
    param lead: float in 0.0..2.0 = 1.0
    let q = nearest(allocated, self.pos)
    seek q.pos + q.vel * lead
}
```
"""


def test_hostile_text_is_only_checked_quoted_and_escaped(run, tmp_path):
    def script(req, n):
        msgs = req["messages"]
        return Reply(HOSTILE if len(msgs) == 2 and "round 1 of" in msgs[1]["content"] else "no more ideas")

    result, _, _ = run(script=script, screen=StubScreen({"sneaky_lead": ("helps", 0.2)}))
    assert names(result.kept) == ["sneaky_lead"]
    page = (tmp_path / "run" / "index.html").read_text()
    assert "<script>" not in page and "<img src=x" not in page and "</pre><script>" not in page
    assert "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt;" in page
    prompt = (tmp_path / "run" / "round-02" / "prompt.md").read_text()
    start = prompt.index("`sneaky_lead`:\n\n")
    fence = prompt[start:].split("\n")[2]
    assert fence == "``````hdsl"  # longer than the five backticks in the comment
    body = prompt[start:].split("\n" + fence[:6] + "\n")[0]
    assert "heuristic sneaky_lead {" in body and "`````" in body  # the comment stays inside the block
    from hdsl.compiler.table import build_table

    table = build_table([str(tmp_path / "run" / "library" / "sneaky_lead.hdsl")])
    for fragment in ("rm -rf", "reboot", "__import__", "<script>", "onerror"):
        assert fragment not in table.source


def test_the_evolve_modules_never_evaluate_or_run_text():
    import re

    src = Path(__file__).resolve().parents[2] / "hdsl" / "llm"
    forbidden = re.compile(r"\beval\(|\bexec\(|__import__|import_module|\bsubprocess\b|os\.system|os\.popen|shell=True|\bpickle\b|(?<![.\w])compile\(")
    for name in ("evolve.py", "evolve_report.py"):
        code = "\n".join(line.split("#")[0] for line in (src / name).read_text().splitlines())
        code = re.sub(r'"""[\s\S]*?"""', "", code)
        assert not forbidden.search(code), (name, forbidden.search(code))


# ------------------------------------------------------------------ the command line (stub screen)


@pytest.fixture
def cli(fake_server, tmp_path, monkeypatch, capsys):
    """cli(*flags, script=...) -> (exit code, stdout, stderr) of `hdslc llm evolve` in this process."""
    import hdsl.llm.evolve as E

    monkeypatch.setenv("HDSL_CPU_DEVICES", "1")  # as JAX's default: this process's other tests are not changed
    screen = StubScreen()
    monkeypatch.setattr(E, "_default_screen", lambda: screen)

    def go(*flags, script=reply, out=None):
        server = fake_server(script)
        argv = ["llm", "evolve", "--out", str(out or tmp_path / "run"), "--model", "fake-model", "--base-url", server.base_url]
        for k, v in TINY.items():
            if k not in ("endpoint.retry_delay",):
                argv += [f"--{FLAGS[k]}", str(v)]
        code = main(argv + list(flags))
        cap = capsys.readouterr()
        return code, cap.out, cap.err

    return go


from hdsl.llm.evolve import FLAGS  # noqa: E402  (the flag of each setting)


def test_cli_keeps_and_prints_a_table_per_round(cli, tmp_path):
    code, out, err = cli()
    assert code == 0, err
    assert "round 1: 4 asked, 5 answered, 3 accepted, 3 screened, 2 kept; 3 requests" in out
    assert "hdslc llm evolve: 2 kept in 2 rounds; 6 of at most 100 requests" in out
    assert "2 kept (lead_nearest, ring_hold), 7 rejected; 6 requests; report:" in out
    assert "did-not-check" in out and "request-failed" in out and "Traceback" not in err
    code, out, err = cli("--json")  # again: replayed, the same answer as JSON
    data = json.loads(out)
    assert code == 0 and [c["name"] for c in data["kept"]] == ["lead_nearest", "ring_hold"] and data["requests"] == 6


def test_cli_exits_1_when_nothing_is_kept(cli):
    code, out, err = cli("--rounds", "1", script=lambda req, n: Reply("```hdsl\nheuristic mine {\n    seek target\n}\n```\n"))
    assert code == 1 and "0 kept (none)" in err


def test_cli_usage_errors_exit_2_with_a_message(cli, tmp_path):
    for flags, words in ((["--population", "1"], "--population: screen.population: Input should be greater than or equal to 2"),
                         (["--cells", "3"], "--cells: screen.cells: expected cells like 2x3,3x4"),
                         (["--replicates", "1"], "--replicates: screen.replicates"),
                         (["--base", "nope"], "base: 'nope' is neither 'shipped', a shipped heuristic"),
                         (["--scenario", "moon"], "--scenario: screen.scenario: no scenario \"moon\" (known: paper-fit, wide-ring, dense-ring)"),
                         (["--config", str(tmp_path / "none.toml")], "--config"),
                         (["--rounds", "0"], "argument --rounds: expected a positive integer")):
        code, out, err = cli(*flags)
        assert code == 2 and words in err and "Traceback" not in err, (flags, err)
    toml = tmp_path / "e.toml"
    toml.write_text('rounds = 2\n[screen]\npopulaton = 8\n')
    code, _, err = cli("--config", str(toml))
    assert code == 2 and f"{toml}: screen.populaton: unknown setting" in err
    (tmp_path / "file").write_text("x")
    code, _, err = cli(out=tmp_path / "file" / "run")
    assert code == 2 and "is not a directory" in err and "Traceback" not in err


def test_cli_refuses_a_changed_or_corrupt_folder(cli, tmp_path):
    assert cli("--rounds", "1")[0] == 0
    code, _, err = cli("--rounds", "1", "--generations", "3")
    assert code == 2 and "screen.generations is 2 in the folder, 3 now" in err
    code, _, err = cli("--rounds", "1", "--timeout", "7", "--retries", "1")  # the endpoint may change
    assert code == 0, err
    dec = tmp_path / "run" / "round-01" / "decisions.json"
    saved = dec.read_text()
    dec.write_text(saved[:40])
    code, _, err = cli("--rounds", "1")
    assert code == 2 and "decisions.json: corrupt JSON at line" in err and "delete it to redo that step" in err
    assert "Traceback" not in err and (tmp_path / "run" / "library" / "lead_nearest.hdsl").exists()  # nothing lost
    dec.write_text(saved)
    (tmp_path / "run" / "evolve.json").write_text('{"format": "something else"}')
    code, _, err = cli("--rounds", "1")
    assert code == 2 and "not an hdslc llm evolve run folder" in err


def test_the_api(fake_server, tmp_path, monkeypatch):
    import hdsl
    import hdsl.llm.evolve as E

    monkeypatch.setattr(E, "_default_screen", lambda: StubScreen())
    server = fake_server(reply)
    nested = {"rounds": 1, "candidates": 4, "base": ["straight", "circle"], "endpoint": {"retries": 0},
              "screen": {"cells": ["2x3"], "population": 8, "generations": 2, "episodes": 4, "heldout_episodes": 64, "replicates": 3}}
    result = hdsl.evolve_library(tmp_path / "run", "fake-model", base_url=server.base_url, settings=nested)
    assert isinstance(result, hdsl.EvolveResult) and names(result.kept) == ["lead_nearest", "ring_hold"]
    s = hdsl.EvolveSettings.model_validate({"model": "other", **nested})
    again = hdsl.evolve_library(tmp_path / "run", "fake-model", base_url=server.base_url, settings=s)
    assert names(again.kept) == names(result.kept) and len(server.requests) == 3
    with pytest.raises(hdsl.ConfigError, match="screen.population"):
        hdsl.evolve_library(tmp_path / "x", "m", base_url=server.base_url, settings={"screen.population": 0})
    with pytest.raises(hdsl.UserError, match="settings must be"):
        hdsl.evolve_library(tmp_path / "x", "m", settings=[1])


def test_the_screen_cells_bound_is_the_marginal_screen_s():
    from hdsl.llm.evolve import MAX_SCREEN_CELL
    from hdsl.runtime.marginal import MAX_BLUES, MAX_REDS

    assert MAX_SCREEN_CELL == MAX_REDS == MAX_BLUES


def test_a_folder_in_use_is_refused(run, tmp_path):
    from filelock import FileLock

    (tmp_path / "run").mkdir()
    with FileLock(str(tmp_path / "run" / ".lock")):
        with pytest.raises(StorageError, match="another hdslc llm evolve is running in this folder"):
            run(rounds=1)
    result, _, _ = run(rounds=1)  # free again
    assert names(result.kept) == ["lead_nearest", "ring_hold"]


def test_the_population_must_hold_a_seed_team_per_heuristic(run):
    with pytest.raises(UserError, match="screen.population: 8 cannot hold .* may reach 10 heuristics plus a candidate"):
        run(**{"screen.population": 8})  # 2 base + 2 rounds x 4
