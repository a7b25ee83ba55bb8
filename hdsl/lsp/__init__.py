"""The hdsl language server (``hdslc lsp``): a thin LSP layer over the checker,
the op table and the formatter.

``analysis`` holds what the server knows about a document and needs no LSP
library; ``server`` wires it to pygls (the optional ``lsp`` extra); ``client``
is a minimal stdio LSP client used by the tests and ``bench/lsp.py``.
Nothing here imports jax.
"""
