"""The README's set-up commands are the ones CI runs."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_the_readme_test_command():
    readme = ROOT.joinpath("README.md").read_text()
    ci = ROOT.joinpath(".ci", "run").read_text()
    commands = [line.strip() for line in ci.splitlines() if line.strip().startswith("python3 -m venv")]
    assert len(commands) == 1
    assert commands[0] in readme


def test_readme_main_job_runs_hdslc():
    readme = ROOT.joinpath("README.md").read_text()
    lines = [l.strip() for l in readme.splitlines() if l.strip().startswith("python3 -m venv")]
    assert len(lines) == 2
    assert any(".venv/bin/hdslc " in l for l in lines)
    assert any("pytest" in l for l in lines)
