"""Shared test options.

- Hypothesis profiles: ``ci`` (the default: modest example counts, no deadline,
  since JAX tracing is slow) and ``thorough`` (many more examples). Pick one
  with the environment variable ``HYPOTHESIS_PROFILE=thorough``.
- ``--update-golden`` rewrites the golden files under tests/data/ instead of
  comparing against them (review the diff before committing it).
- ``--runslow`` (or ``-m slow``) also runs the tests marked ``slow``.
- The commands' persistent compilation cache (runtime/compile_cache.py) goes to
  a fresh folder for each test session, unless ``HDSL_COMPILE_CACHE`` is set:
  the tests never read or fill the user's ``~/.cache/hdsl``, and every session
  starts cold. In the test process itself only programs of 0.5 s or more
  are written (it compiles thousands of small ones once each).
- ``ci_tool(what, found, install)`` (a fixture) for a test that needs
  something outside Python that `.ci/run` installs (node and the TextMate
  test's npm packages, Chromium, Neovim): when it is missing the test is
  skipped, saying what to install, except under ``CI=true`` (which `.ci/run`
  sets), where it fails: CI must not pass by skipping what it set up.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile(
    "thorough",
    max_examples=1000,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile("dev", max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

if "HDSL_COMPILE_CACHE" not in os.environ:
    os.environ["HDSL_COMPILE_CACHE"] = _cache = tempfile.mkdtemp(prefix="hdsl-test-xla-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)

# This process compiles thousands of small programs once each: writing them all to
# the cache would cost more than it saves. The commands the tests start as
# subprocesses keep the product's default (every program).
from hdsl.runtime import compile_cache  # noqa: E402  (imports no jax)

compile_cache.MIN_COMPILE_S = 0.5


def pytest_addoption(parser):
    parser.addoption("--update-golden", action="store_true", default=False,
                     help="rewrite golden files (tests/data/**) from the current output instead of comparing")
    parser.addoption("--runslow", action="store_true", default=False, help="also run tests marked slow")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow") or "slow" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="slow: run with --runslow or -m slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture(scope="session")
def update_golden(request) -> bool:
    return bool(request.config.getoption("--update-golden"))


def under_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() in ("true", "1")


def require_ci_tool(what: str, found: bool, install: str) -> None:
    """Skip (outside CI) or fail (under CI=true) when `what`, which .ci/run installs, is not here."""
    if found:
        return
    msg = f"not installed: {what} (install with: {install}; .ci/run does)"
    if under_ci():
        pytest.fail(f"CI=true, and {msg}", pytrace=False)
    pytest.skip(msg)


@pytest.fixture(scope="session")
def ci_tool():
    """``ci_tool(what, found, install)``: see require_ci_tool (and this module's docstring)."""
    return require_ci_tool
