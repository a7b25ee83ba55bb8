"""Fixtures for the LLM tests: the recorded responses, and a fake
OpenAI-compatible server on 127.0.0.1 (never the network). This folder is put
on sys.path so the evolve tests can share their scripted model
(``evolve_script.py``)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from hdsl.llm.fake_server import FakeChatServer

DATA = Path(__file__).resolve().parents[1] / "data" / "llm"
if str(Path(__file__).resolve().parent) not in sys.path:
    sys.path.insert(0, str(Path(__file__).resolve().parent))


@pytest.fixture
def data_dir() -> Path:
    return DATA


@pytest.fixture
def fake_server():
    """fake_server(script) starts a FakeChatServer on a free port; all are stopped after the test."""
    servers: list[FakeChatServer] = []

    def start(script) -> FakeChatServer:
        s = FakeChatServer(script).start()
        servers.append(s)
        return s

    yield start
    for s in servers:
        s.stop()


@pytest.fixture
def no_sleep():
    """A RetryPolicy.sleep that records the delays instead of sleeping."""
    delays: list[float] = []

    def sleep(s: float) -> None:
        delays.append(s)

    sleep.delays = delays  # type: ignore[attr-defined]
    return sleep
