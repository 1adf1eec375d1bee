"""The evaluation of learned-sss, importable from the repository root.

``common`` (paths, binaries, atomic writes), ``metrics`` (the distances between
exit distributions) and ``evaluation`` (evaluation sets and model samplers) are
shared; ``eval/`` holds the evaluation commands behind docs/results.md and
``experiments/`` the studies of docs/notebook/. The Rust criterion benches are in
``criterion/``.
"""
