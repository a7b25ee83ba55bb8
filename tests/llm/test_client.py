"""The chat client against a fake OpenAI-compatible server on 127.0.0.1."""

from __future__ import annotations

import json
import socket

import pytest

from hdsl.llm.client import ChatClient, ChatError, RetryPolicy, check_base_url, parse_retry_after
from hdsl.llm.fake_server import Reply


def _client(server, sleep, **kw):
    events = []
    kw.setdefault("retry", RetryPolicy(retries=3, base_delay=0.01, sleep=sleep))
    c = ChatClient(server.base_url, "fake-model", on_event=events.append, **kw)
    return c, events


MSGS = [{"role": "user", "content": "hi"}]


def test_a_good_answer_and_the_request_it_sent(fake_server, no_sleep):
    server = fake_server([Reply("hello")])
    c, events = _client(server, no_sleep, api_key="sk-secret-123", temperature=0.2)
    reply = c.complete(MSGS)
    assert reply.content == "hello" and reply.attempts == 1 and reply.finish_reason == "stop"
    (req,) = server.requests
    assert req["path"] == "/v1/chat/completions"
    assert req["body"] == {"model": "fake-model", "messages": MSGS, "temperature": 0.2}
    assert req["headers"]["Authorization"] == "Bearer sk-secret-123"
    assert "sk-secret" not in repr(c) and "sk-secret" not in json.dumps(events)
    assert [e["event"] for e in events] == ["request", "response"]


def test_no_key_no_authorization_header(fake_server, no_sleep):
    server = fake_server([Reply("x")])
    _client(server, no_sleep)[0].complete(MSGS)
    assert "Authorization" not in server.requests[0]["headers"]


def test_500_is_retried_with_exponential_backoff(fake_server, no_sleep):
    err = Reply(status=500, raw=b'{"error": {"message": "boom"}}')
    server = fake_server([err, err, Reply("ok")])
    c, events = _client(server, no_sleep)
    assert c.complete(MSGS).content == "ok"
    assert no_sleep.delays == [0.01, 0.02]
    retries = [e for e in events if e["event"] == "retry"]
    assert [r["status"] for r in retries] == [500, 500] and "boom" in retries[0]["message"]


def test_429_honours_retry_after(fake_server, no_sleep):
    server = fake_server([Reply(status=429, headers={"Retry-After": "7"}, raw=b"{}"), Reply("ok")])
    c, events = _client(server, no_sleep)
    assert c.complete(MSGS).content == "ok"
    assert no_sleep.delays == [7.0]
    (r,) = [e for e in events if e["event"] == "retry"]
    assert r["kind"] == "rate-limit" and r["retry_after"] == 7.0


def test_retry_after_is_capped_and_parsed():
    assert RetryPolicy(max_retry_after=5).delay(0, 3600) == 5
    assert parse_retry_after("2.5") == 2.5 and parse_retry_after(None) is None and parse_retry_after("soon") is None
    assert parse_retry_after("Wed, 21 Oct 2015 07:28:00 GMT", now=1445412470.0) == 10.0


def test_a_timeout_is_retried(fake_server, no_sleep):
    """The server sleeps longer than the client waits; the retry gets an answer."""
    server = fake_server([Reply("late", delay=1.0), Reply("ok")])
    c, events = _client(server, no_sleep, timeout=0.2)
    assert c.complete(MSGS).content == "ok"
    (r,) = [e for e in events if e["event"] == "retry"]
    assert r["kind"] == "timeout"


def test_retries_are_bounded(fake_server, no_sleep):
    server = fake_server([Reply(status=503, raw=b"{}")] * 10)
    c, events = _client(server, no_sleep, retry=RetryPolicy(retries=2, base_delay=0.0, sleep=no_sleep))
    with pytest.raises(ChatError) as info:
        c.complete(MSGS)
    assert info.value.kind == "server" and info.value.status == 503 and info.value.attempts == 3
    assert len(server.requests) == 3 and "gave up after 3 attempts" in str(info.value)


def test_client_errors_are_not_retried(fake_server, no_sleep):
    server = fake_server([Reply(status=401, raw=b'{"error": {"message": "Incorrect API key"}}')])
    with pytest.raises(ChatError) as info:
        _client(server, no_sleep)[0].complete(MSGS)
    assert info.value.kind == "http" and "check the API key" in str(info.value) and "Incorrect API key" in str(info.value)
    assert len(server.requests) == 1 and no_sleep.delays == []


@pytest.mark.parametrize("raw,what", [(b"not json", "not JSON"), (b'{"choices": []}', "no choices"), (b'{"choices": [{"message": {"content": 5}}]}', "not text")])
def test_malformed_replies(fake_server, no_sleep, raw, what):
    server = fake_server([Reply(raw=raw)])
    with pytest.raises(ChatError, match=what):
        _client(server, no_sleep)[0].complete(MSGS)


def test_a_null_content_is_empty_text(fake_server, no_sleep):
    server = fake_server([Reply(raw=b'{"choices": [{"message": {"content": null}, "finish_reason": "length"}]}')])
    reply = _client(server, no_sleep)[0].complete(MSGS)
    assert reply.content == "" and reply.finish_reason == "length"


def test_connection_refused_is_retried_then_reported(no_sleep):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    c = ChatClient(f"http://127.0.0.1:{port}/v1", "m", retry=RetryPolicy(retries=2, base_delay=0.0, sleep=no_sleep))
    with pytest.raises(ChatError) as info:
        c.complete(MSGS)
    assert info.value.kind == "connection" and info.value.attempts == 3


def test_a_reply_too_large_is_refused(fake_server, no_sleep):
    server = fake_server([Reply("x" * 5000)])
    with pytest.raises(ChatError) as info:
        _client(server, no_sleep, max_response_bytes=1000)[0].complete(MSGS)
    assert info.value.kind == "too-large"


def test_redirects_are_not_followed(fake_server, no_sleep):
    server = fake_server([Reply(status=307, headers={"Location": "file:///etc/passwd"}, raw=b"")])
    with pytest.raises(ChatError) as info:
        _client(server, no_sleep)[0].complete(MSGS)
    assert info.value.status == 307 and len(server.requests) == 1


@pytest.mark.parametrize("url", ["file:///etc/passwd", "ftp://x/v1", "localhost:8080", "http://", ""])
def test_only_http_urls(url):
    with pytest.raises(ValueError):
        check_base_url(url)
    assert check_base_url("http://127.0.0.1:8080/v1/") == "http://127.0.0.1:8080/v1"
