"""generate: the ask / ingest / repair loop against a scripted fake server."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hdsl.cli import main
from hdsl.llm.client import ChatClient, RetryPolicy
from hdsl.llm.fake_server import Reply
from hdsl.llm.generate import generate
from hdsl.llm.ingest import Ingester, Provenance
from hdsl.llm.measure import markdown, measure
from hdsl.llm.runlog import RunLog

GOOD = """Here you go.

```hdsl
# Ring guard: hold a ring and dive at close attackers.
heuristic ring_guard {
    param radius: float in 0.1..0.5 = 0.3
    let q = nearest(allocated, target)
    let post = target + from_angle(t + self.slot) * radius
    seek if dist(q.pos, target) < radius then q.pos else post
}
```
"""
WRONG_BUILTIN = GOOD.replace("nearest(allocated, target)", "closest(allocated, target)")
PYTHON = "```python\nimport numpy as np\ndef ring_guard(obs):\n    return np.zeros(2)\n```\n"
NO_FENCE = GOOD.replace("```hdsl\n", "").replace("```\n", "")


def _run(server, tmp_path, no_sleep, max_repairs=2, log=None, **kw):
    client = ChatClient(server.base_url, "fake", timeout=kw.pop("timeout", 5.0),
                        retry=RetryPolicy(retries=kw.pop("retries", 2), base_delay=0.0, sleep=no_sleep), on_event=log or (lambda e: None))
    ing = Ingester(tmp_path, Provenance("fake chat", "fake"))
    return generate(client, ing, "PROMPT", n=3, max_repairs=max_repairs, source="fake chat", log=log or (lambda e: None))


def _last_user(body):
    return [m for m in body["messages"] if m["role"] == "user"][-1]["content"]


def test_a_good_answer(fake_server, tmp_path, no_sleep):
    server = fake_server([Reply(GOOD)])
    report = _run(server, tmp_path, no_sleep)
    assert [o.status for o in report.outcomes] == ["accepted"] and report.requests == 1
    assert (tmp_path / "ring_guard.hdsl").exists()
    body = server.requests[0]["body"]
    assert body["messages"][0]["role"] == "system" and body["messages"][1] == {"role": "user", "content": "PROMPT"}


def test_a_wrong_builtin_is_sent_back_with_its_diagnostics_and_repaired(fake_server, tmp_path, no_sleep):
    server = fake_server([Reply(WRONG_BUILTIN), Reply(GOOD)])
    report = _run(server, tmp_path, no_sleep)
    (lin,) = report.lineages
    assert lin.first.status == "rejected" and lin.final == "accepted" and lin.repaired_in == 1
    repair = server.requests[1]["body"]["messages"]
    assert [m["role"] for m in repair] == ["system", "user", "assistant", "user"]  # the same conversation
    assert repair[2]["content"] == WRONG_BUILTIN
    msg = repair[3]["content"]
    assert "unknown builtin 'closest'" in msg and "candidate-1.hdsl:4:13:" in msg and "^~~~~~~" in msg
    assert "let q = closest(allocated, target)" in msg
    text = (tmp_path / "ring_guard.hdsl").read_text()
    assert "repair round 1 of candidate 1" in text


def test_a_second_round_when_the_first_repair_is_wrong(fake_server, tmp_path, no_sleep):
    still_wrong = GOOD.replace("from_angle(t + self.slot)", "from_angle(t + self.slt)")
    server = fake_server([Reply(WRONG_BUILTIN), Reply(still_wrong), Reply(GOOD)])
    report = _run(server, tmp_path, no_sleep)
    (lin,) = report.lineages
    assert lin.repaired_in == 2 and len(lin.repairs) == 2
    msgs = server.requests[2]["body"]["messages"]
    assert len(msgs) == 6 and "still does not pass" in msgs[-1]["content"] and "'slt'" in msgs[-1]["content"]


def test_repairs_are_bounded(fake_server, tmp_path, no_sleep):
    server = fake_server([Reply(WRONG_BUILTIN)] * 5)
    report = _run(server, tmp_path, no_sleep, max_repairs=2)
    (lin,) = report.lineages
    assert lin.final == "rejected" and len(server.requests) == 3 and not list(tmp_path.glob("*.hdsl"))


def test_python_is_rejected_and_rewritten(fake_server, tmp_path, no_sleep):
    server = fake_server([Reply(PYTHON), Reply(GOOD)])
    report = _run(server, tmp_path, no_sleep)
    (lin,) = report.lineages
    assert lin.first.reason == "this is Python, not hdsl" and lin.final == "accepted"
    assert "is Python, not hdsl" in _last_user(server.requests[1]["body"])


def test_a_missing_fence_is_still_found(fake_server, tmp_path, no_sleep):
    server = fake_server([Reply(NO_FENCE)])
    report = _run(server, tmp_path, no_sleep)
    assert [o.status for o in report.outcomes] == ["accepted"] and not report.outcomes[0].candidate.fenced


def test_an_answer_without_code_is_asked_again(fake_server, tmp_path, no_sleep):
    server = fake_server([Reply("Here are some ideas: chase them, guard the target."), Reply(GOOD)])
    report = _run(server, tmp_path, no_sleep)
    assert report.no_code_rounds == 1 and [o.status for o in report.accepted] == ["accepted"]
    assert "found no hdsl code" in _last_user(server.requests[1]["body"])


def test_timeout_500_and_429_are_retried_within_the_run(fake_server, tmp_path, no_sleep):
    server = fake_server([Reply("slow", delay=1.0), Reply(status=500, raw=b"{}"), Reply(status=429, headers={"Retry-After": "3"}, raw=b"{}"), Reply(GOOD)])
    events = []
    report = _run(server, tmp_path, no_sleep, log=events.append, timeout=0.2, retries=3)
    assert [o.status for o in report.outcomes] == ["accepted"] and not report.errors
    assert [e["kind"] for e in events if e["event"] == "retry"] == ["timeout", "server", "rate-limit"]
    assert no_sleep.delays[-1] == 3.0


def test_a_failed_repair_request_keeps_what_was_accepted(fake_server, tmp_path, no_sleep):
    two = GOOD + "\n" + WRONG_BUILTIN.replace("ring_guard", "other_guard").replace("Here you go.", "And:")
    server = fake_server([Reply(two)] + [Reply(status=500, raw=b"{}")] * 10)
    report = _run(server, tmp_path, no_sleep, retries=1)
    assert (tmp_path / "ring_guard.hdsl").exists()  # written at once, survives the failure
    assert [ln.final for ln in report.lineages] == ["accepted", "rejected"]
    assert report.errors and report.errors[0]["kind"] == "server" and report.lineages[1].errors


def test_the_first_request_failing_is_reported_not_raised(fake_server, tmp_path, no_sleep):
    server = fake_server([Reply(status=500, raw=b"{}")] * 10)
    report = _run(server, tmp_path, no_sleep, retries=2)
    assert report.errors and not report.outcomes and report.requests == 1 and len(server.requests) == 3


# ------------------------------------------------------------------ the run log and the CLI


def test_cli_generate_end_to_end_with_log(fake_server, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("FAKE_KEY", "sk-very-secret-key")
    server = fake_server(lambda body, n: Reply(WRONG_BUILTIN + "\nYour key is sk-very-secret-key") if n == 0 else Reply(GOOD))
    out, log = tmp_path / "acc", tmp_path / "run.jsonl"
    rc = main(["llm", "generate", "--model", "fake", "--base-url", server.base_url, "--out", str(out), "--log", str(log),
               "--api-key-env", "FAKE_KEY", "--retry-delay", "0", "--n", "2"])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    assert (out / "ring_guard.hdsl").exists() and "1 after repair" in cap.out
    assert server.requests[0]["headers"]["Authorization"] == "Bearer sk-very-secret-key"
    raw = log.read_text()
    assert "sk-very-secret-key" not in raw  # redacted everywhere, even where the server echoed it
    events = [json.loads(line) for line in raw.splitlines()]
    kinds = [e["event"] for e in events]
    assert kinds[0] == "run-start" and kinds[-1] == "run-end"
    assert {"request", "response", "candidate", "decision"} <= set(kinds)
    cands = [e for e in events if e["event"] == "candidate"]
    assert cands[0]["status"] == "rejected" and "unknown builtin 'closest'" in cands[0]["rendered"]
    assert cands[1]["status"] == "accepted" and cands[1]["repair_of"] == 1
    assert "Propose 2 new defender strategies" in events[0]["prompt"]


def test_cli_generate_json(fake_server, tmp_path, capsys):
    server = fake_server([Reply(GOOD)])
    rc = main(["llm", "generate", "--model", "fake", "--base-url", server.base_url, "--out", str(tmp_path / "o"), "--json"])
    data = json.loads(capsys.readouterr().out)
    assert rc == 0 and data["summary"]["accepted_first_time"] == 1 and Path(data["log"]).exists()


def test_cli_generate_server_down_is_exit_2(tmp_path, capsys):
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    rc = main(["llm", "generate", "--model", "m", "--base-url", f"http://127.0.0.1:{port}/v1", "--out", str(tmp_path / "o"),
               "--retries", "1", "--retry-delay", "0"])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot connect" in err and "Traceback" not in err


def test_cli_generate_nothing_accepted_is_exit_1(fake_server, tmp_path, capsys):
    server = fake_server([Reply(PYTHON)] * 3)
    rc = main(["llm", "generate", "--model", "m", "--base-url", server.base_url, "--out", str(tmp_path / "o"), "--max-repairs", "1", "-q"])
    assert rc == 1


@pytest.mark.parametrize("argv,msg", [
    (["--base-url", "file:///etc/passwd"], "http:// or https://"),
    (["--base-url", "https://api.openai.com/v1", "--api-key-env", "HDSL_TEST_NO_SUCH_VAR"], "no API key"),
    (["--timeout", "0"], "seconds"),
    (["--max-repairs", "-1"], "integer"),
])
def test_cli_generate_usage_errors(argv, msg, tmp_path, capsys):
    assert main(["llm", "generate", "--model", "m", "--out", str(tmp_path)] + argv) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err


def test_runlog_redacts_keys_and_authorization(tmp_path):
    log = RunLog(tmp_path / "l.jsonl", secrets=("abcd1234",))
    log({"event": "x", "text": "key abcd1234 here", "headers": {"Authorization": "Bearer abcd1234"}, "nested": [{"api_key": "abcd1234"}]})
    log.close()
    raw = (tmp_path / "l.jsonl").read_text()
    assert "abcd1234" not in raw and raw.count("***") == 3


# ------------------------------------------------------------------ the measurement


def test_measurement_on_recorded_responses_matches_docs(data_dir):
    """The acceptance shares in docs/llm.md are what measure.py prints (replayed
    through the fake server with the scripted repairs in tests/data/llm/repairs)."""
    rows = measure(data_dir, max_repairs=2)
    table = markdown(rows)
    print("\n" + table)
    total = sum(r.candidates for r in rows)
    assert total >= 25 and sum(r.first_accepted for r in rows) < total  # the recorded mistakes are there
    doc = (Path(__file__).resolve().parents[2] / "docs" / "llm.md").read_text()
    assert table in doc, "docs/llm.md is stale: paste the output of `python -m hdsl.llm.measure`"
