"""LLM prompt-to-DSL: prompts built from the language itself, ingest of chat
responses, generation with repair through an OpenAI-compatible endpoint,
GBNF export of the grammar, and screening of accepted candidates.

What a model writes is only ever parsed, checked and compiled as hdsl: no
response text reaches eval, exec, import or a shell. Nothing here prints;
``hdslc llm`` (hdsl/cli/llm_cmd.py) is the front end. See docs/llm.md.

Modules: ``prompt`` (the prompt), ``extract`` (code blocks in a response),
``ingest`` (check, policy, canonical dedup, provenance, atomic writes),
``client`` (stdlib chat-completions client with retries), ``generate`` (the
ask / repair loop), ``runlog`` (JSON-lines run log, secrets redacted),
``gbnf`` and ``ebnf`` (grammar export), ``screen`` (compile + evaluate
candidates), ``fake_server`` (a scripted local server for tests) and
``measure`` (acceptance shares on recorded responses).
"""

from __future__ import annotations

from hdsl.llm.client import ChatClient, ChatError, ChatReply, RetryPolicy
from hdsl.llm.extract import Candidate, extract
from hdsl.llm.gbnf import to_gbnf
from hdsl.llm.generate import GenerateReport, Lineage, generate
from hdsl.llm.ingest import DedupIndex, Ingester, Outcome, Provenance, canonical_key
from hdsl.llm.prompt import build_prompt, language_reference

__all__ = [
    "Candidate", "ChatClient", "ChatError", "ChatReply", "DedupIndex", "GenerateReport", "Ingester", "Lineage",
    "Outcome", "Provenance", "RetryPolicy", "build_prompt", "canonical_key", "extract", "generate",
    "language_reference", "to_gbnf",
]
