"""The run log of `hdslc llm generate`: one JSON object per line.

Every request, response, retry, error, candidate and decision is recorded, in
order, each line flushed as it is written, so a killed run still leaves a
complete log up to that point. Secrets are redacted: the API key's text is
replaced wherever it appears (a server could echo it), and so is any
``Authorization`` value.
"""

from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path
from typing import Any

REDACTED = "***"


class RunLog:
    def __init__(self, path: Path | None, secrets: tuple[str, ...] = ()):
        self.path = path
        self.secrets = tuple(s for s in secrets if s and len(s) >= 4)
        self.events: list[dict] = []
        self._fh = None
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(path, "a", encoding="utf-8")  # noqa: SIM115 - closed in close()

    def redact(self, value: Any) -> Any:
        if isinstance(value, str):
            for s in self.secrets:
                value = value.replace(s, REDACTED)
            return value
        if isinstance(value, dict):
            return {k: (REDACTED if str(k).lower() in ("authorization", "api_key", "api-key") and v else self.redact(v)) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [self.redact(v) for v in value]
        return value

    def __call__(self, event: dict) -> None:
        rec = {"ts": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds").replace("+00:00", "Z")}
        rec.update(self.redact(event))
        self.events.append(rec)
        if self._fh is not None:
            self._fh.write(json.dumps(rec, ensure_ascii=False, default=str) + "\n")
            self._fh.flush()

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
