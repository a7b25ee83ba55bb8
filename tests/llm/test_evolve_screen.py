"""hdslc llm evolve with the real marginal screen, as a user runs it (a subprocess
against the fake server on 127.0.0.1): the helpful candidate is measured to help
and is kept, the harmful one is not, the duplicates and the broken ones are
rejected with their reasons, the garbage is survived; and a run killed (SIGKILL)
while a request is in flight resumes to the same kept set, with the same lifts.

Every run uses one CPU device, so the compiled programs, and so the numbers, are
the same in each; the persistent compilation cache (tests/conftest.py) lets the
later runs skip the compilations of the first."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from evolve_script import reply
from hdsl.llm.fake_server import Reply

FLAGS = ["--model", "fake-model", "--rounds", "1", "--candidates", "4", "--max-repairs", "2", "--base", "straight,circle",
         "--retries", "0", "--timeout", "60", "--cells", "2x3", "--population", "8", "--generations", "2", "--episodes", "4",
         "--heldout", "64", "--replicates", "5"]  # 5: on the default scenario 3 left lead_nearest's interval across 0


def _start(out, server, *extra):
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_NUM_CPU_DEVICES", "XLA_FLAGS")}
    return subprocess.Popen([sys.executable, "-m", "hdsl", "llm", "evolve", "--out", str(out), "--base-url", server.base_url,
                             *FLAGS, *extra], env=dict(env, HDSL_CPU_DEVICES="1"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(p, timeout=600):
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    from hdsl.llm.fake_server import FakeChatServer

    out = tmp_path_factory.mktemp("evolve") / "run"
    with FakeChatServer(reply) as server:
        rc, stdout, err = _finish(_start(out, server, "--json"))
        n_requests = len(server.requests)
    assert rc == 0, err
    return out, json.loads(stdout), n_requests


def _decisions(result):
    return {c["name"]: (c["reason"], c.get("lift"), c.get("lo"), c.get("hi"), c.get("pick_rate")) for c in result["kept"] + result["rejected"]}


def test_the_screen_keeps_the_helpful_candidate_and_not_the_harmful(uninterrupted):
    out, result, n_requests = uninterrupted
    d = _decisions(result)
    reason, lift, lo, hi, pick = d["lead_nearest"]
    assert reason == "kept" and lo > 0 and pick > 0.5  # measured: the GA's best teams use it and win more
    assert d["run_away"][0] in ("no-lift", "hurts") and d["run_away"][1] <= 0  # never better than the library alone
    assert d["ring_hold"][0] in ("kept", "no-lift")  # repaired, then screened like the others
    assert d["my_straight"][0] == "duplicate" and d["interceptor"][0] == "request-failed"
    assert [c["name"] for c in result["kept"]] == [n for n, v in d.items() if v[0] == "kept"]
    assert n_requests == result["requests"] == 3
    screen = json.loads((out / "round-01" / "screen.json").read_text())
    base = json.loads((out / "round-00" / "screen.json").read_text())["base"]
    assert set(base["usage"]) == {"straight", "circle"} and screen["episodes"] > 0
    assert {c["name"] for c in screen["candidates"]} == {"lead_nearest", "run_away", "ring_hold"}
    text = (out / "library" / "lead_nearest.hdsl").read_text()
    assert f"#   lift: {lift:+.4f} [{lo:+.4f}, {hi:+.4f}] in P (95% paired interval), cells 2x3" in text
    page = (out / "index.html").read_text()
    assert "lead_nearest" in page and "data:image/png;base64," in page and "request-failed" in page


def test_a_killed_run_resumes_to_the_same_kept_set(uninterrupted, tmp_path, fake_server):
    ref_out, ref, _ = uninterrupted
    out = tmp_path / "run"

    def slow(req, n):  # the repair of ring_hold hangs: the kill lands while it is in flight
        r = reply(req, n)
        return Reply(r.content, r.status, r.headers, 20.0, r.raw) if "`ring_hold`" in req["messages"][-1]["content"] else r

    server = fake_server(slow)
    p = _start(out, server, "-q")
    deadline = time.monotonic() + 300
    while len(server.requests) < 2:  # the first answer is stored, the repair request sent
        assert p.poll() is None, p.communicate()
        assert time.monotonic() < deadline, "the run never reached its first repair"
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert (out / "round-01" / "responses" / "0001.json").exists() and not (out / "round-01" / "responses" / "0002.json").exists()
    assert not (out / "round-01" / "decisions.json").exists()

    again = fake_server(reply)
    rc, stdout, err = _finish(_start(out, again, "--json"))
    assert rc == 0, err
    result = json.loads(stdout)
    assert _decisions(result) == _decisions(ref)  # the same kept set, the same lifts
    assert [len(r["body"]["messages"]) for r in again.requests] == [4, 4]  # the two repairs; the first answer was replayed
    assert result["requests"] == 4  # the request in flight at the kill was sent again, and counted again
    kept = {c["name"]: c["file_text"].split("#   date:")[1].split("\n", 1)[1] for c in result["kept"]}
    assert kept == {c["name"]: c["file_text"].split("#   date:")[1].split("\n", 1)[1] for c in ref["kept"]}
    rc, stdout, _ = _finish(_start(out, again, "--json"))  # once more: nothing asked, nothing screened
    assert rc == 0 and len(again.requests) == 2 and _decisions(json.loads(stdout)) == _decisions(ref)
