"""hdsl: a declarative strategy DSL and compiler for swarm-defence heuristics,
and the GA-DP pipeline that composes them into large drone defences.

``import hdsl`` gives the public API (``hdsl/api.py``; reference in
``docs/api.md``): ``load``, ``check``, ``compile``, ``team``, ``simulate``,
``render``, ``config``, ``evolve``, ``allocate``, ``run``, the LLM tooling
(``prompt``, ``ingest``, ``generate``), and the exception root ``HdslError``
with its two branches ``UserError`` and ``InternalError``. Importing it is
cheap: JAX and the compiler load on first use.
"""

__version__ = "0.1.0"

from hdsl.api import *  # noqa: E402, F401, F403 - the public API, re-exported
from hdsl.api import __all__ as _api_all  # noqa: E402

__all__ = ["__version__", *_api_all]
