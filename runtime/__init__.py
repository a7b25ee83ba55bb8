"""Simulator, controller, GA, DP, assembly, refinement, pipeline, storage and reports."""
