"""docs/editors.md's Neovim 0.7 snippet, in a real Neovim: headless `nvim` (Debian's 0.7.2 in CI,
installed by .ci/run) loads the snippet as its init.lua, opens a .hdsl file with a mistake, and
`hdslc lsp` (this environment's) answers: the filetype is hdsl, the diagnostics are `hdslc check`'s,
and `gd` and <C-]> jump to the definition. The snippet is read from the docs, so the docs cannot drift from
what is tested. Without nvim the test is skipped, and under CI=true it fails (ci_tool)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from hdsl.lsp.analysis import check_text

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs" / "editors.md"

# A leading comment, as the shipped heuristics have: without the snippet's filetype lines Neovim 0.7
# takes such a file for "conf". `vel` is used on line 4, defined on line 3, and a field on line 2:
# Vim's own textual `gd` would stop at the field, the server's definition at the let.
BAD = "# a typo\nheuristic h {\n    let v = nearst(reds, self.vel)\n    let vel = v.pos\n    seek vel\n}\n"

# Run after the file is open: wait for diagnostics, record them, try `gd` on the `vel` of `seek vel`.
PROBE = r"""
local out = { filetype = vim.bo.filetype, diagnostics = {} }
vim.wait(30000, function() return #vim.diagnostic.get(0) > 0 end, 50)
out.clients = #vim.tbl_keys(vim.lsp.buf_get_clients(0))
for _, d in ipairs(vim.diagnostic.get(0)) do
  local lsp = (d.user_data or {}).lsp or {}
  table.insert(out.diagnostics, { lnum = d.lnum, col = d.col, end_col = d.end_col, message = d.message,
    severity = d.severity, source = d.source or lsp.source, code = d.code or lsp.code })
end
vim.api.nvim_win_set_cursor(0, { 5, 10 })
vim.cmd("normal gd")
vim.wait(10000, function() return vim.api.nvim_win_get_cursor(0)[1] ~= 5 end, 50)
out.after_gd = vim.api.nvim_win_get_cursor(0)
vim.api.nvim_win_set_cursor(0, { 5, 10 })
pcall(vim.cmd, [[execute "normal \<C-]>"]])  -- 'tagfunc': synchronous
out.after_tag = vim.api.nvim_win_get_cursor(0)
local f = assert(io.open(OUT, "w"))
f:write(vim.fn.json_encode(out))
f:close()
for _, c in pairs(vim.lsp.get_active_clients()) do c.stop() end
vim.wait(10000, function() return #vim.lsp.get_active_clients() == 0 end, 50)
vim.cmd("qa!")
"""


def snippet(heading: str) -> str:
    """The first ```lua block after the paragraph that starts with `heading` in docs/editors.md."""
    text = DOCS.read_text(encoding="utf-8")
    at = text.index(heading)
    m = re.compile(r"^```lua\n(.*?)^```$", re.S | re.M).search(text, at)
    assert m, f"no lua block after {heading!r} in docs/editors.md"
    return m.group(1)


def test_the_docs_give_a_snippet_for_each_neovim():
    old, new = snippet("**Neovim 0.7 and later**"), snippet("**Neovim 0.10 and later**")
    # 0.7 has neither vim.fs nor vim.lsp.start; the filetype needs do_filetype_lua there
    assert "vim.fs" not in old and "vim.lsp.start(" not in old and "vim.g.do_filetype_lua = 1" in old
    assert "vim.lsp.start_client" in old and "vim.lsp.buf_attach_client" in old
    assert "vim.lsp.start(" in new and "vim.fs.root" in new
    for s in (old, new):
        assert '"gd", vim.lsp.buf.definition' in s  # the docs promise gd: the snippets map it


def test_neovim_07_snippet_gets_the_diagnostics_of_hdslc_check(tmp_path, ci_tool):
    nvim = shutil.which("nvim")
    ci_tool("nvim (Neovim)", nvim is not None, "apt-get install neovim")
    bindir = Path(sys.executable).parent
    assert (bindir / "hdslc").exists(), f"no hdslc next to {sys.executable}: install the package (pip install -e '.[dev]')"
    init = tmp_path / "init.lua"
    init.write_text(snippet("**Neovim 0.7 and later**"), encoding="utf-8")
    probe = tmp_path / "probe.lua"
    out = tmp_path / "out.json"
    probe.write_text(f"local OUT = {json.dumps(str(out))}\n" + PROBE, encoding="utf-8")
    work = tmp_path / "work"
    work.mkdir()
    (work / "bad.hdsl").write_text(BAD, encoding="utf-8")
    env = dict(os.environ, PATH=f"{bindir}{os.pathsep}{os.environ.get('PATH', '')}")
    for xdg in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_STATE_HOME", "XDG_CACHE_HOME"):
        env[xdg] = str(tmp_path / xdg.lower())  # no user config, shada or logs
    proc = subprocess.run([nvim, "--headless", "-n", "-i", "NONE", "-u", str(init), "bad.hdsl", "-c", f"luafile {probe}"],
                          cwd=work, env=env, capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert out.exists(), f"nvim wrote nothing (rc {proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    got = json.loads(out.read_text())
    assert got["filetype"] == "hdsl" and got["clients"] == 1, got
    want = check_text(BAD, "bad.hdsl").diagnostics
    assert [(d["lnum"], d["col"], d["message"], d["code"], d["source"], d["severity"]) for d in got["diagnostics"]] == [
        (w.span.line - 1, w.span.col - 1, w.message, w.code, "hdslc", 1) for w in want]
    assert [d["code"] for d in got["diagnostics"]] == ["unknown-builtin"]
    assert got["after_tag"] == [4, 8]  # <C-]> through 'tagfunc' too
    assert got["after_gd"] == [4, 8]  # `gd` on the vel of `seek vel`: the vel of `let vel` (line 4, column 8, 0-based)
