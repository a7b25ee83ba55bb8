"""hdsl: a declarative strategy DSL and compiler for swarm-defence heuristics,
and the GA-DP pipeline that composes them into large drone defences.

``import hdsl`` gives the public API (``hdsl/api.py``; reference in
``docs/api.md``): ``load``, ``check``, ``compile``, ``team``, ``simulate``,
``render``, ``config``, ``evolve``, ``allocate``, ``run``, the LLM tooling
(``prompt``, ``ingest``, ``generate``, ``evolve_library``), the exception root ``HdslError``
with its two branches ``UserError`` and ``InternalError``, and the classes
and exceptions the reference names (``hdsl.TeamError``, ``hdsl.SimConfig``,
``hdsl.Cause``, ...). Importing it is cheap: JAX and the compiler load on
first use.
"""

__version__ = "0.1.0"

from hdsl import api as _api  # noqa: E402

# The public API, re-exported: the functions and the exception root now, the
# classes and the other exceptions (``_api._LAZY``) when first asked for.
globals().update({_name: getattr(_api, _name) for _name in _api.__all__ if _name not in _api._LAZY})

__all__ = ["__version__", *_api.__all__]


def __getattr__(name: str):
    if name in _api._LAZY:
        obj = getattr(_api, name)
        globals()[name] = obj
        return obj
    raise AttributeError(f"module 'hdsl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_api._LAZY))
