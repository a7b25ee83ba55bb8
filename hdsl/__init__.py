"""hdsl: a declarative strategy DSL and compiler for swarm-defence heuristics,
and the GA-DP pipeline that composes them into large drone defences."""

__version__ = "0.1.0"
