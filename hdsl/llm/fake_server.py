"""A scripted OpenAI-compatible chat server on 127.0.0.1, for tests and for
``measure.py``: it never touches the network.

    def script(request: dict, n: int) -> Reply: ...   # n counts requests from 0
    with FakeChatServer(script) as server:
        client = ChatClient(server.base_url, "fake")

A script may also be a list of Reply values, served in order (then 500s).
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Callable, Sequence


@dataclass
class Reply:
    content: str | None = None  # the assistant's text; None with status 200 sends `raw`
    status: int = 200
    headers: dict = field(default_factory=dict)
    delay: float = 0.0  # seconds to wait before answering (a slow server)
    raw: bytes | None = None  # the body as is, instead of a chat completion


def chat_body(content: str, model: str = "fake-model") -> bytes:
    return json.dumps({
        "id": "chatcmpl-fake",
        "object": "chat.completion",
        "model": model,
        "choices": [{"index": 0, "message": {"role": "assistant", "content": content}, "finish_reason": "stop"}],
        "usage": {"prompt_tokens": 0, "completion_tokens": 0, "total_tokens": 0},
    }).encode("utf-8")


class FakeChatServer:
    def __init__(self, script: Callable[[dict, int], Reply] | Sequence[Reply], port: int = 0):
        if not callable(script):
            replies = list(script)

            def script(request, n, _replies=replies):  # noqa: ANN001
                return _replies[n] if n < len(_replies) else Reply(status=500, raw=b'{"error": {"message": "fake server: script exhausted"}}')

        self.script = script
        self.port = port  # 0: a free port
        self.requests: list[dict] = []  # {"path", "headers", "body"} of each request
        self._lock = threading.Lock()
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    @property
    def base_url(self) -> str:
        assert self._server is not None, "server not started"
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}/v1"

    def start(self) -> "FakeChatServer":
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # quiet
                pass

            def do_POST(self):  # noqa: N802 - http.server's name
                length = int(self.headers.get("Content-Length") or 0)
                raw = self.rfile.read(length)
                try:
                    body = json.loads(raw.decode("utf-8"))
                except ValueError:
                    body = None
                with outer._lock:
                    n = len(outer.requests)
                    outer.requests.append({"path": self.path, "headers": dict(self.headers), "body": body})
                if not self.path.endswith("/chat/completions"):
                    self._send(Reply(status=404, raw=b'{"error": {"message": "not found"}}'))
                    return
                self._send(outer.script(body, n))

            def _send(self, r: Reply):
                if r.delay:
                    time.sleep(r.delay)
                payload = r.raw if r.raw is not None else chat_body(r.content or "")
                try:
                    self.send_response(r.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(payload)))
                    for k, v in r.headers.items():
                        self.send_header(k, str(v))
                    self.end_headers()
                    self.wfile.write(payload)
                except (BrokenPipeError, ConnectionResetError):  # the client gave up (a timeout test)
                    pass

        self._server = ThreadingHTTPServer(("127.0.0.1", self.port), Handler)
        self._server.daemon_threads = True
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.02}, name="fake-chat-server", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None

    def __enter__(self) -> "FakeChatServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
