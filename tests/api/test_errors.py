"""One exception root: every deliberate exception is an HdslError, user errors exit 2, bugs exit 3."""

from __future__ import annotations

import json

from hdsl.cli import exit_status, main
from hdsl.dsl.errors import HdslError, InternalError, UserError


def _classes():
    from hdsl.cli._common import UsageError
    from hdsl.dsl.diagnostics import DiagnosticError
    from hdsl.runtime.config import ConfigError
    from hdsl.runtime.devices import DeviceConfigError
    from hdsl.runtime.dp import ArgumentError, InfeasibleError, TableError
    from hdsl.llm.client import ChatError, _Retryable
    from hdsl.llm.screen import SimulatorUnavailable
    from hdsl.runtime.storage import StorageError
    from hdsl.runtime.teams import TeamError

    user = [UsageError, DiagnosticError, ConfigError, DeviceConfigError, ArgumentError, InfeasibleError, TableError,
            ChatError, StorageError, TeamError]
    internal = [SimulatorUnavailable, _Retryable]
    return user, internal


def test_every_exception_class_has_the_one_root():
    user, internal = _classes()
    for cls in user:
        assert issubclass(cls, UserError) and not issubclass(cls, InternalError), cls
    for cls in internal:
        assert issubclass(cls, InternalError) and not issubclass(cls, UserError), cls
    assert issubclass(UserError, HdslError) and issubclass(InternalError, HdslError)


def test_the_public_package_reexports_the_root():
    import hdsl

    assert hdsl.HdslError is HdslError and hdsl.UserError is UserError and hdsl.InternalError is InternalError


def test_exit_status_maps_the_branches():
    code, text = exit_status(UserError("bad.toml: sim.dt: must be greater than 0"))
    assert code == 2 and text == "bad.toml: sim.dt: must be greater than 0"
    for exc in (InternalError("broken invariant"), ValueError("a bug")):
        try:
            raise exc
        except Exception as caught:  # noqa: BLE001
            code, text = exit_status(caught)
        assert code == 3 and "internal error" in text and "Traceback" in text and str(exc) in text
    assert exit_status(KeyboardInterrupt())[0] == 130


def _ptable(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"p": [[0.5, 0.7], [0.2, 0.4]]}))
    return str(path)


def test_a_bug_in_the_dp_exits_3_not_2(tmp_path, monkeypatch, capsys):
    from hdsl.runtime import dp

    def broken(*args, **kwargs):
        raise ValueError("an internal bug")

    monkeypatch.setattr(dp, "solve", broken)
    assert main(["dp", "--table", _ptable(tmp_path), "--reds", "2", "--blues", "2"]) == 3
    assert "Traceback" in capsys.readouterr().err


def test_a_bad_dp_argument_still_exits_2(tmp_path, capsys):
    assert main(["dp", "--table", _ptable(tmp_path), "--reds", "2", "--blues", "3", "--k", "9"]) == 2
    err = capsys.readouterr().err
    assert "k=9" in err and "Traceback" not in err


def test_a_storage_error_in_a_command_exits_2_without_a_trace(tmp_path, capsys):
    out = tmp_path / "file"
    out.write_text("not a directory")
    assert main(["sim", "--reds", "1", "--team", "chase", "--out", str(out / "x"), "--no-gif"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and str(out) in err
