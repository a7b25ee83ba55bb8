"""The hdsl language front end: grammar, parser, AST, checker, formatter. Never imports jax."""
