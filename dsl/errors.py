"""The one root of every exception hdsl raises on purpose.

    HdslError
    ├── UserError       bad input: a file, a setting, a team, a table (``hdslc`` exit 2)
    │     DiagnosticError, ConfigError, DeviceConfigError, StorageError, TeamError,
    │     TableError, InfeasibleError, ChatError, UsageError (the CLI's own)
    └── InternalError   a broken invariant inside hdsl (``hdslc`` exit 3, please report)
          SimulatorUnavailable, the LLM client's internal retry signal

Each subclass keeps its name and home module, so ``from hdsl.runtime.dp import
TableError`` keeps working; the classes that were ``ValueError`` subclasses
still are. ``hdsl.cli.main`` is the one place that maps these to exit codes.
Catch ``hdsl.UserError`` to handle everything a user can get wrong.

This module lives in ``dsl/`` because ``dsl`` is the bottom of the import
order (it never imports compiler, runtime or jax) and every layer raises these.
"""

from __future__ import annotations


class HdslError(Exception):
    """Root of the exceptions hdsl raises deliberately."""


class UserError(HdslError):
    """Something the user gave (a file, a setting, an argument) cannot be used.

    The message says what and where; no traceback is needed to act on it."""


class InternalError(HdslError):
    """hdsl broke one of its own invariants: a bug, to be reported with the trace."""


__all__ = ["HdslError", "InternalError", "UserError"]
