"""A small client for OpenAI-compatible chat-completions endpoints.

Standard library only (urllib.request): POST ``{base_url}/chat/completions``
with ``{"model", "messages", "temperature"}`` and read
``choices[0].message.content``. Hosted APIs and local servers (llama.cpp,
vLLM, Ollama's /v1) speak this protocol.

Reliability: timeouts, connection errors, HTTP 429 (honouring Retry-After) and
5xx are retried with exponential backoff, a bounded number of times; every
attempt is reported through ``on_event`` so the run log shows it. Anything
else (401, 404, a malformed body) is a ``ChatError`` at once. The client never
follows redirects (a redirect could point anywhere), only speaks http(s), and
reads at most ``max_response_bytes`` of a reply.
"""

from __future__ import annotations

import email.utils
import json
import socket
import time
import urllib.error
import urllib.parse
import urllib.request
from dataclasses import dataclass, field
from typing import Any, Callable

from hdsl.dsl.errors import InternalError, UserError

DEFAULT_BASE_URL = "https://api.openai.com/v1"
DEFAULT_TIMEOUT = 120.0
MAX_RESPONSE_BYTES = 4_000_000
BODY_EXCERPT_BYTES = 2000  # of a malformed reply, kept with its ChatError


class ChatError(UserError):
    """A request that failed for good (after any retries)."""

    def __init__(self, kind: str, message: str, status: int | None = None, attempts: int = 1, body: str | None = None):
        super().__init__(message)
        self.kind = kind  # timeout | connection | rate-limit | server | http | bad-response | too-large | usage | cap
        self.status = status
        self.attempts = attempts
        self.body = body  # a malformed reply's first bytes, decoded with replacement characters (None: not kept)

    def to_json(self) -> dict:
        out = {"kind": self.kind, "message": str(self), "status": self.status, "attempts": self.attempts}
        if self.body is not None:
            out["body"] = self.body
        return out


class _Retryable(InternalError):  # caught inside the client; escaping it is a bug
    def __init__(self, kind: str, message: str, status: int | None = None, retry_after: float | None = None):
        super().__init__(message)
        self.kind, self.status, self.retry_after = kind, status, retry_after


@dataclass(frozen=True)
class RetryPolicy:
    """Bounded exponential backoff: delay_k = min(base * 2**k, max_delay), or the
    server's Retry-After (capped at max_retry_after) for a 429 or 503."""

    retries: int = 4  # retries after the first attempt
    base_delay: float = 1.0
    max_delay: float = 30.0
    max_retry_after: float = 120.0
    sleep: Callable[[float], None] = field(default=time.sleep, compare=False, repr=False)

    def delay(self, attempt: int, retry_after: float | None) -> float:
        if retry_after is not None:
            return max(0.0, min(retry_after, self.max_retry_after))
        return min(self.base_delay * (2 ** attempt), self.max_delay)


@dataclass(frozen=True)
class ChatReply:
    content: str
    model: str | None
    finish_reason: str | None
    usage: dict | None
    attempts: int
    seconds: float
    raw: dict


def parse_retry_after(value: str | None, now: float | None = None) -> float | None:
    """Retry-After is seconds or an HTTP date; None when absent or unreadable."""
    if not value:
        return None
    value = value.strip()
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    if when is None:
        return None
    return max(0.0, when.timestamp() - (time.time() if now is None else now))


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, req, fp, code, msg, headers, newurl):  # noqa: D401 - urllib's hook
        raise urllib.error.HTTPError(req.full_url, code, f"redirected to {newurl}; give the final URL as --base-url", headers, fp)


def check_base_url(base_url: str) -> str:
    """The base URL, validated: http or https with a host. Raises ValueError."""
    parsed = urllib.parse.urlparse(base_url)
    if parsed.scheme not in ("http", "https") or not parsed.netloc:
        raise ValueError(f"base URL must be http:// or https:// with a host, got {base_url!r}")
    return base_url.rstrip("/")


class ChatClient:
    def __init__(
        self,
        base_url: str,
        model: str,
        api_key: str | None = None,
        timeout: float = DEFAULT_TIMEOUT,
        temperature: float = 0.7,
        retry: RetryPolicy = RetryPolicy(),
        on_event: Callable[[dict], None] | None = None,
        max_response_bytes: int = MAX_RESPONSE_BYTES,
    ):
        self.base_url = check_base_url(base_url)
        self.url = self.base_url + "/chat/completions"
        self.model = model
        self._api_key = api_key or None
        self.timeout = float(timeout)
        self.temperature = temperature
        self.retry = retry
        self.on_event = on_event or (lambda e: None)
        self.max_response_bytes = max_response_bytes
        host = (urllib.parse.urlparse(self.url).hostname or "").lower()
        handlers: list[Any] = [_NoRedirect()]
        if host in ("127.0.0.1", "localhost", "::1"):
            handlers.append(urllib.request.ProxyHandler({}))  # a local server is never behind a proxy
        self._opener = urllib.request.build_opener(*handlers)

    def __repr__(self) -> str:  # never show the key
        return f"ChatClient({self.url!r}, model={self.model!r}, key={'set' if self._api_key else 'none'})"

    def body(self, messages: list[dict]) -> dict:
        return {"model": self.model, "messages": messages, "temperature": self.temperature}

    def complete(self, messages: list[dict]) -> ChatReply:
        """One chat completion, with retries. Raises ChatError."""
        body = self.body(messages)
        data = json.dumps(body).encode("utf-8")
        attempt = 0
        t0 = time.monotonic()
        while True:
            self.on_event({"event": "request", "url": self.url, "attempt": attempt + 1, "body": body,
                           "auth": "Bearer ***" if self._api_key else None})
            try:
                raw = self._once(data)
            except _Retryable as exc:
                if attempt >= self.retry.retries:
                    self.on_event({"event": "error", "kind": exc.kind, "status": exc.status, "message": str(exc), "attempt": attempt + 1, "final": True})
                    raise ChatError(exc.kind, f"{exc} (gave up after {attempt + 1} attempts)", exc.status, attempt + 1) from None
                delay = self.retry.delay(attempt, exc.retry_after)
                self.on_event({"event": "retry", "kind": exc.kind, "status": exc.status, "message": str(exc), "attempt": attempt + 1,
                               "delay_s": delay, "retry_after": exc.retry_after})
                self.retry.sleep(delay)
                attempt += 1
                continue
            except ChatError as exc:
                exc.attempts = attempt + 1
                self.on_event({"event": "error", "kind": exc.kind, "status": exc.status, "message": str(exc), "attempt": attempt + 1, "final": True})
                raise
            try:
                reply = self._reply(raw, attempt + 1, time.monotonic() - t0)
            except ChatError as exc:  # a malformed body: reported like any other failure
                self.on_event({"event": "error", "kind": exc.kind, "status": exc.status, "message": str(exc), "attempt": attempt + 1, "final": True})
                raise
            self.on_event({"event": "response", "attempt": attempt + 1, "seconds": round(reply.seconds, 3), "model": reply.model,
                           "finish_reason": reply.finish_reason, "usage": reply.usage, "content": reply.content})
            return reply

    def _once(self, data: bytes) -> bytes:
        headers = {"Content-Type": "application/json", "Accept": "application/json", "User-Agent": "hdslc-llm"}
        if self._api_key:
            headers["Authorization"] = f"Bearer {self._api_key}"
        req = urllib.request.Request(self.url, data=data, headers=headers, method="POST")
        deadline = time.monotonic() + self.timeout
        try:
            with self._opener.open(req, timeout=self.timeout) as resp:
                return self._read(resp, deadline)
        except urllib.error.HTTPError as exc:
            detail = _error_detail(exc)
            if exc.code == 429:
                raise _Retryable("rate-limit", f"HTTP 429 rate limited{detail}", 429, parse_retry_after(exc.headers.get("Retry-After") if exc.headers else None)) from None
            if exc.code >= 500 or exc.code == 408:
                ra = parse_retry_after(exc.headers.get("Retry-After") if exc.headers else None) if exc.code == 503 else None
                raise _Retryable("server" if exc.code >= 500 else "timeout", f"HTTP {exc.code} {exc.reason}{detail}", exc.code, ra) from None
            hint = {401: " (check the API key)", 403: " (check the API key and model access)",
                    404: " (check --base-url, which usually ends in /v1, and --model)"}.get(exc.code, "")
            raise ChatError("http", f"HTTP {exc.code} {exc.reason}{hint}{detail}", exc.code) from None
        except (socket.timeout, TimeoutError):
            raise _Retryable("timeout", f"no reply within {self.timeout:g} s") from None
        except urllib.error.URLError as exc:
            reason = exc.reason
            if isinstance(reason, (socket.timeout, TimeoutError)):
                raise _Retryable("timeout", f"no reply within {self.timeout:g} s") from None
            raise _Retryable("connection", f"cannot connect to {self.base_url}: {reason}") from None
        except (ConnectionError, OSError) as exc:  # reset by peer, broken pipe, ...
            raise _Retryable("connection", f"connection to {self.base_url} failed: {exc}") from None
        except ValueError as exc:  # http.client: a malformed status line or header
            raise ChatError("bad-response", f"malformed HTTP reply: {exc}") from None

    def _read(self, resp, deadline: float) -> bytes:
        chunks, size = [], 0
        while True:
            if time.monotonic() > deadline:
                raise _Retryable("timeout", f"reply not finished within {self.timeout:g} s")
            chunk = resp.read(65536)
            if not chunk:
                return b"".join(chunks)
            size += len(chunk)
            if size > self.max_response_bytes:
                raise ChatError("too-large", f"reply larger than {self.max_response_bytes:,} bytes")
            chunks.append(chunk)

    def _reply(self, raw: bytes, attempts: int, seconds: float) -> ChatReply:
        body = raw[:BODY_EXCERPT_BYTES].decode("utf-8", "replace")  # kept with the error, for the run log
        try:
            data = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ChatError("bad-response", f"reply is not JSON: {exc}", attempts=attempts, body=body) from None
        try:
            choice = data["choices"][0]
            content = choice["message"].get("content")
        except (KeyError, IndexError, TypeError, AttributeError):
            raise ChatError("bad-response", "reply has no choices[0].message", attempts=attempts, body=body) from None
        if content is None:
            content = ""
        if not isinstance(content, str):
            raise ChatError("bad-response", "choices[0].message.content is not text", attempts=attempts, body=body)
        usage = data.get("usage") if isinstance(data.get("usage"), dict) else None
        model = data.get("model") if isinstance(data.get("model"), str) else None
        return ChatReply(content, model, choice.get("finish_reason") if isinstance(choice, dict) else None, usage, attempts, seconds, data)


def _error_detail(exc: urllib.error.HTTPError) -> str:
    """A short excerpt of an error body (OpenAI-style {"error": {"message"}})."""
    try:
        body = exc.read(4096).decode("utf-8", "replace") if exc.fp is not None else ""
    except Exception:  # noqa: BLE001 - the detail is best effort
        return ""
    try:
        msg = json.loads(body)["error"]["message"]
    except Exception:  # noqa: BLE001
        msg = body.strip()
    msg = " ".join(str(msg).split())[:200]
    return f": {msg}" if msg else ""
