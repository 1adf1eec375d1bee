"""Evaluation commands: each writes a result that docs/results.md cites."""
