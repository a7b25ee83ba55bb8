"""ci_tool (tests/conftest.py): a test that needs what .ci/run installs skips without it, except under CI=true."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("ci", ["", "false", "0"])
def test_a_missing_tool_skips_with_its_install_command_outside_ci(ci_tool, monkeypatch, ci):
    monkeypatch.setenv("CI", ci)
    with pytest.raises(pytest.skip.Exception, match=r"not installed: frob \(install with: apt-get install frob"):
        ci_tool("frob", False, "apt-get install frob")


@pytest.mark.parametrize("ci", ["true", "TRUE", "1"])
def test_a_missing_tool_fails_under_ci(ci_tool, monkeypatch, ci):
    monkeypatch.setenv("CI", ci)
    with pytest.raises(pytest.fail.Exception, match="CI=true, and not installed: frob"):
        ci_tool("frob", False, "apt-get install frob")


def test_a_present_tool_passes(ci_tool, monkeypatch):
    for ci in ("true", ""):
        monkeypatch.setenv("CI", ci)
        assert ci_tool("frob", True, "apt-get install frob") is None


def test_ci_run_installs_what_the_tests_ask_for_and_sets_ci():
    ci = ROOT.joinpath(".ci", "run").read_text()
    assert "export CI=true" in ci
    assert "npm ci --prefix tests/editors/node" in ci
    for command, package in (("chromium", "chromium"), ("nvim", "neovim")):
        assert f"command -v {command} >/dev/null || missing+=({package})" in ci, package
    assert 'apt-get install -y -qq "${missing[@]}"' in ci
