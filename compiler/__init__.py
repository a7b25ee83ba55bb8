"""The hdsl compiler: op table, lowering to JAX, heuristic table, reference interpreter, certificate."""
