"""Shared helpers for the editor tests: start `hdslc lsp` and speak LSP to it."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from hdsl.lsp.client import LspClient

ROOT = Path(__file__).resolve().parents[2]
SERVER = [sys.executable, "-m", "hdsl", "lsp"]


@pytest.fixture
def lsp():
    pytest.importorskip("pygls", reason="the lsp extra (pip install 'hdsl[lsp]')")
    client = LspClient(SERVER, cwd=str(ROOT))
    try:
        client.initialize(ROOT)
        yield client
    finally:
        rc = client.close()
        assert rc == 0, "hdslc lsp did not exit cleanly:\n" + "".join(client.stderr_lines)
