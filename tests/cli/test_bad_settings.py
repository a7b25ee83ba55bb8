"""Property: every bad run setting is refused when the config is read.

For every field of the run config -- read from the pydantic models, so a new
field is covered without touching this file -- hypothesis generates values the
field's declared type and constraints rule out (wrong type, out of range,
NaN / inf, wrong length, an unknown choice, an unknown name) and passes them
to ``hdslc run`` / ``hdslc evolve`` as ``--set SECTION.FIELD=VALUE``. Each
must exit 2 with a message naming the setting, print no traceback, and write
nothing into the run directory (which must not even be created).

The pipeline section is tested separately (test_bad_pipeline_setting_is_refused)
so that its cases are visible on their own.
"""

from __future__ import annotations

import contextlib
import io
import math
import subprocess
import sys
import tempfile
import types
import typing
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from hdsl.cli import main
from hdsl.runtime.runconfig import RunConfig

WORDS = st.sampled_from(["abc", "fast", "none", "1O", "0x", "null"])


def fields() -> list[tuple[str, object]]:
    """(dotted name, FieldInfo) of every leaf setting of the run config."""
    out = []
    for name, info in RunConfig.model_fields.items():
        ann = info.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out += [(f"{name}.{sub}", f) for sub, f in ann.model_fields.items()]
        else:
            out.append((name, info))
    return out


def _bounds(info) -> dict:
    """The field's constraints: ge, gt, le, lt, min_length, allow_inf_nan."""
    return {attr: getattr(m, attr) for m in info.metadata
            for attr in ("ge", "gt", "le", "lt", "min_length", "allow_inf_nan") if hasattr(m, attr)}


def _bad_number(kind: type, b: dict) -> st.SearchStrategy:
    """Numbers of `kind` outside the bounds, and values of the wrong type."""
    options = [WORDS, st.lists(st.integers(0, 3), max_size=2), st.just(True) if kind is float else st.just("7.5")]
    if kind is int:
        options.append(st.floats(-1e6, 1e6).filter(lambda x: not float(x).is_integer()))
    if kind is float and b.get("allow_inf_nan") is False:
        options.append(st.sampled_from([math.inf, -math.inf, math.nan]))
    for key, below in (("ge", True), ("gt", True), ("le", False), ("lt", False)):
        if key not in b:
            continue
        edge = b[key]
        strict = key in ("gt", "lt")  # the edge itself is out too
        if kind is int:
            lo, hi = (-10**9, int(math.ceil(edge)) - (0 if strict else 1)) if below else (int(math.floor(edge)) + (0 if strict else 1), 10**9)
            options.append(st.integers(lo, hi))
        else:
            if below:
                options.append(st.floats(-1e9, edge, exclude_max=not strict, allow_nan=False))
            else:
                options.append(st.floats(edge, 1e9, exclude_min=not strict, allow_nan=False))
    return st.one_of(options)


def bad_values(info) -> st.SearchStrategy:
    """Values the field's type and constraints rule out."""
    ann, b = info.annotation, _bounds(info)
    origin, args = typing.get_origin(ann), typing.get_args(ann)
    if ann is int or ann is float:
        return _bad_number(ann, b)
    if origin is typing.Literal:
        return st.one_of(WORDS, st.integers(), st.just(str(args[0]).upper() + "_"))
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:  # tuple[X, ...]
            element = bad_values(types.SimpleNamespace(annotation=args[0], metadata=[]))
            opts = [st.lists(element, min_size=1, max_size=3), WORDS]
            if b.get("min_length"):
                opts.append(st.just([]))
            return st.one_of(opts)
        n = len(args)
        good = st.just(1) if args[0] is int else st.just(0.5)
        return st.one_of(
            st.lists(good, min_size=0, max_size=n - 1), st.lists(good, min_size=n + 1, max_size=n + 2),
            st.tuples(*[WORDS] * n).map(list), WORDS,
        )
    if ann is str:  # a registered name (pipeline.proposal): an unknown one, a near miss, or no string at all
        return st.one_of(st.sampled_from(["no_such_proposal", "Model", "sample ", ""]), st.integers())
    if origin in (typing.Union, types.UnionType) and str in args:  # a name: an unknown one
        return st.sampled_from(["no_such_attacker", "sinus", "attackers/none.hdsl"])
    if origin in (typing.Union, types.UnionType) and int in args:  # a count or None (sim.red_ring_reds)
        return _bad_number(int, b)
    if ann is bool:  # difficulty.enabled: neither true nor false
        return st.one_of(WORDS, st.integers(2, 9), st.lists(st.integers(0, 3), max_size=2))
    raise AssertionError(f"no bad-value strategy for {ann!r}: extend tests/cli/test_bad_settings.py")


def toml(value) -> str:
    """A TOML literal for the --set value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return '"' + value + '"'
    return "[" + ", ".join(toml(v) for v in value) + "]"


def _names_setting(err: str, name: str, item: str) -> bool:
    """The message names the setting, apart from echoing the --set argument."""
    text = err.replace(f"--set {item}", "")
    section, _, field = name.partition(".")
    return name in text or (bool(field) and f"{section}: {field}:" in text)


def settings_in(sections: set[str]) -> list[tuple[str, object]]:
    return [(n, i) for n, i in fields() if n.split(".")[0] in sections]


class Accepted(Exception):
    """Raised in place of compiling the tables: the config was accepted."""


@pytest.fixture
def no_run(monkeypatch):
    """An accepted config stops before anything is compiled or simulated (and fails the test)."""
    import hdsl.cli.evolve_cmd
    import hdsl.cli.run_cmd

    def accepted(*args, **kwargs):
        raise Accepted("the config was accepted")

    for module in (hdsl.cli.run_cmd, hdsl.cli.evolve_cmd):
        monkeypatch.setattr(module, "load_tables", accepted)


def _refused(command: str, name: str, value) -> None:
    item = f"{name}={toml(value)}"
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        err, std = io.StringIO(), io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
            code = main([command, "--preset", "quick", "--out", str(out), "--set", item, "--quiet"])
        message = err.getvalue()
        assert code == 2, f"--set {item}: exit {code}\n{message}"
        assert "Traceback" not in message and "internal error" not in message, message
        assert _names_setting(message, name, item), f"--set {item}: the message does not name {name}:\n{message}"
        assert not out.exists(), f"--set {item}: wrote {sorted(p.name for p in out.iterdir())}"


CORE = settings_in({"seed", "sim", "ga", "stage1"})
PIPELINE = settings_in({"pipeline"})


def test_every_field_has_a_bad_value_strategy():
    assert len(CORE) >= 25 and len(PIPELINE) >= 10
    for _, info in CORE + PIPELINE:
        bad_values(info)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_bad_setting_is_refused(no_run, data):
    name, info = data.draw(st.sampled_from(CORE), label="setting")
    value = data.draw(bad_values(info), label="value")
    command = data.draw(st.sampled_from(["run", "evolve"]), label="command")
    _refused(command, name, value)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_bad_pipeline_setting_is_refused(no_run, data):
    name, info = data.draw(st.sampled_from(PIPELINE), label="setting")
    value = data.draw(bad_values(info), label="value")
    _refused("run", name, value)


@pytest.mark.parametrize("item", [
    "pipeline.reds=[0]", "pipeline.ratios=[0.1]", "stage1.reds=[3, 2]", "sim.blue_min_speed=0.5",
    "sim.dt=5.0", "sim.red_program=\"no_such_attacker\"", "ga.mutation=2", "nosuch.key=1", "ga.nosuch=1",
])
def test_known_bad_settings(no_run, item):
    name = item.split("=")[0]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(["run", "--out", str(out), "--set", item, "--quiet"])
        assert code == 2 and "Traceback" not in err.getvalue(), err.getvalue()
        assert not out.exists()
        assert _names_setting(err.getvalue(), name, item) or name.startswith("nosuch") or name == "pipeline.ratios", err.getvalue()


@pytest.mark.parametrize("content, words", [
    (b"\xff\xfe[sim]\n", "not UTF-8"), (b"[ga\npopulation = 4\n", "invalid TOML"), (b"[ga]\npopulation = 1\n", "ga.population"),
    (None, "is a directory"),
])
def test_a_bad_config_file_is_refused(no_run, tmp_path, content, words):
    path = tmp_path / "run.toml"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    out = tmp_path / "run"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["evolve", "--config", str(path), "--out", str(out)])
    assert code == 2 and words in err.getvalue() and str(path) in err.getvalue(), err.getvalue()
    assert "Traceback" not in err.getvalue() and not out.exists()


@pytest.mark.parametrize("value, reason", [("[1,3", "Unclosed array"), ('"a b', "Unterminated string"), ("4x", "")])
def test_a_set_value_that_is_not_toml_says_so_and_shows_it(value, reason, tmp_path, capsys):
    # Before: '[1,3' fell back to the string '[1,3' and the message was "Input should be a valid tuple".
    code = main(["evolve", "--set", f"stage1.reds={value}", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert code == 2 and f"the value {value!r} is not valid TOML ({reason}" in err and "valid tuple" not in err
    assert main(["evolve", "--set", "sim.red_program=sinusoid", "--set", "ga.population=1", "--out", str(tmp_path)]) == 2
    assert "not valid TOML" not in capsys.readouterr().err  # a bare word is still a string


@pytest.mark.parametrize("flags, message", [(["--heuristics", "/nosuch"], "/nosuch: no such file or directory"),
                                            (["--config", "/nosuch.toml"], "--config /nosuch.toml: no such file")])
@pytest.mark.parametrize("command", ["run", "evolve"])
def test_missing_paths_are_refused_before_jax_is_imported(command, flags, message, tmp_path):
    code = ("import sys\nfrom hdsl.cli import main\n"
            f"rc = main({[command, *flags, '--out', str(tmp_path / 'r')]!r})\n"
            "print(rc, 'jax' in sys.modules)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.stdout.split() == ["2", "False"], done.stdout + done.stderr
    assert message in done.stderr
