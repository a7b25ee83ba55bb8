"""A minimal LSP client over a subprocess's stdio: enough to drive ``hdslc lsp``
from the tests and ``bench/lsp.py`` (JSON-RPC 2.0 with Content-Length framing).

    with LspClient([sys.executable, "-m", "hdsl", "lsp"]) as c:
        c.initialize()
        c.open("file:///tmp/a.hdsl", text)
        diags = c.diagnostics("file:///tmp/a.hdsl")

Needs only the standard library.
"""

from __future__ import annotations

import json
import queue
import subprocess
import threading
import time
from pathlib import Path
from typing import Any, Callable


class LspError(Exception):
    pass


class LspClient:
    def __init__(self, argv: list[str], cwd: str | None = None, env: dict | None = None):
        self.proc = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=cwd, env=env)
        self._id = 0
        self._responses: dict[int, queue.Queue] = {}
        self._lock = threading.Lock()
        self.notifications: "queue.Queue[dict]" = queue.Queue()
        self._backlog: list[dict] = []
        self.stderr_lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._err = threading.Thread(target=self._read_err, daemon=True)
        self._err.start()

    # -------------------------------------------------------- wire

    def _send(self, msg: dict) -> None:
        body = json.dumps(msg).encode("utf-8")
        data = b"Content-Length: " + str(len(body)).encode() + b"\r\n\r\n" + body
        with self._lock:
            self.proc.stdin.write(data)
            self.proc.stdin.flush()

    def _read(self) -> None:
        out = self.proc.stdout
        while True:
            length = None
            while True:
                line = out.readline()
                if not line:
                    return
                line = line.strip()
                if not line:
                    break
                k, _, v = line.partition(b":")
                if k.strip().lower() == b"content-length":
                    length = int(v.strip())
            if length is None:
                continue
            msg = json.loads(out.read(length).decode("utf-8"))
            if "id" in msg and "method" in msg:  # a request from the server: answer it
                self._send({"jsonrpc": "2.0", "id": msg["id"], "result": None})
            elif "id" in msg:
                q = self._responses.get(msg["id"])
                if q is not None:
                    q.put(msg)
            else:
                self.notifications.put(msg)

    def _read_err(self) -> None:
        for line in self.proc.stderr:
            self.stderr_lines.append(line.decode("utf-8", "replace"))

    # -------------------------------------------------------- calls

    def request(self, method: str, params: Any = None, timeout: float = 30.0) -> Any:
        with self._lock:
            self._id += 1
            rid = self._id
        q: queue.Queue = queue.Queue()
        self._responses[rid] = q
        self._send({"jsonrpc": "2.0", "id": rid, "method": method, "params": params})
        try:
            msg = q.get(timeout=timeout)
        except queue.Empty:
            raise TimeoutError(f"no answer to {method} within {timeout} s") from None
        finally:
            self._responses.pop(rid, None)
        if "error" in msg:
            raise LspError(f"{method}: {msg['error']}")
        return msg.get("result")

    def notify(self, method: str, params: Any = None) -> None:
        self._send({"jsonrpc": "2.0", "method": method, "params": params})

    def wait_for(self, method: str, pred: Callable[[dict], bool] = lambda p: True, timeout: float = 30.0) -> dict:
        """The params of the next notification `method` that satisfies pred (others are kept)."""
        for i, msg in enumerate(self._backlog):
            if msg.get("method") == method and pred(msg.get("params")):
                return self._backlog.pop(i)["params"]
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {method} within {timeout} s")
            try:
                msg = self.notifications.get(timeout=left)
            except queue.Empty:
                continue
            if msg.get("method") == method and pred(msg.get("params")):
                return msg["params"]
            self._backlog.append(msg)

    # -------------------------------------------------------- LSP

    def initialize(self, root: str | Path | None = None, position_encodings: list[str] | None = None) -> dict:
        caps: dict = {"textDocument": {"hover": {"contentFormat": ["markdown", "plaintext"]},
                                       "publishDiagnostics": {"relatedInformation": True, "versionSupport": True}}}
        if position_encodings:
            caps["general"] = {"positionEncodings": position_encodings}
        result = self.request("initialize", {
            "processId": None,
            "rootUri": Path(root).resolve().as_uri() if root else None,
            "capabilities": caps,
        })
        self.notify("initialized", {})
        return result

    def open(self, uri: str, text: str, version: int = 1) -> None:
        self.notify("textDocument/didOpen", {"textDocument": {"uri": uri, "languageId": "hdsl", "version": version, "text": text}})

    def change(self, uri: str, version: int, text: str | None = None, edits: list[dict] | None = None) -> None:
        changes = [{"text": text}] if text is not None else edits
        self.notify("textDocument/didChange", {"textDocument": {"uri": uri, "version": version}, "contentChanges": changes})

    def diagnostics(self, uri: str, version: int | None = None, timeout: float = 30.0) -> list[dict]:
        """The next diagnostics published for uri (for that version, when given)."""
        params = self.wait_for("textDocument/publishDiagnostics",
                               lambda p: p["uri"] == uri and (version is None or p.get("version") == version), timeout)
        return params["diagnostics"]

    def at(self, method: str, uri: str, line: int, character: int, **extra) -> Any:
        return self.request(method, {"textDocument": {"uri": uri}, "position": {"line": line, "character": character}, **extra})

    def close(self) -> int:
        if self.proc.poll() is None:
            try:
                self.request("shutdown", None, timeout=10)
                self.notify("exit", None)
                self.proc.wait(timeout=10)
            except Exception:  # noqa: BLE001 - a dead or stuck server: end it
                self.proc.kill()
                self.proc.wait()
        for s in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            try:
                s.close()
            except Exception:  # noqa: BLE001
                pass
        return self.proc.returncode

    def __enter__(self) -> "LspClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
