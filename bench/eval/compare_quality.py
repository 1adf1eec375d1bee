"""Paired comparison of two models on the same evaluation configs.

Two `bench/eval/model_quality.py` results on one evaluation set share the tracer
exits of every config, so their difference is measured config by config,
not only as two averages that each config's noise moves:

    python bench/eval/compare_quality.py docs/notebook/2026-12-18-mirror/model_quality_v9_mirror.json bench/results/model_quality.json

Prints, for the configs both results hold: each model's ratio (mean distance
D^2 over mean noise floor, docs/results.md) and the same ratio of the
metric D = sqrt(D^2), the median per-config ratio (of D^2, and of D),
how many configs are within 3x of their floor (in D^2 and in D), on how many the second model
is closer than the first with the two-sided sign test's p (ties left out),
and the geometric mean of the per-config change in distance (second over
first; below 1 means closer).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np


def load(path: Path) -> dict[int, tuple[float, float]]:
    """config index -> (model distance, noise floor)."""
    try:
        configs = json.loads(path.read_text())["configs"]
        return {int(c["config"]): (float(c["model_distance"]), float(c["noise_floor"])) for c in configs}
    except (OSError, ValueError, KeyError, TypeError) as error:
        sys.exit(f"{path}: not a model_quality result ({error})")


def sign_test(wins: int, n: int) -> float:
    """Two-sided exact binomial test of `wins` out of `n` against p = 1/2."""
    tail = sum(math.comb(n, k) for k in range(min(wins, n - wins) + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def root(squared: np.ndarray) -> np.ndarray:
    """The metric D of each D^2 (a V-statistic, >= 0 up to rounding)."""
    return np.sqrt(np.maximum(squared, 0.0))


def compare(first: dict[int, tuple[float, float]], second: dict[int, tuple[float, float]]) -> dict:
    common = sorted(first.keys() & second.keys())
    if not common:
        raise ValueError("the two results share no config")
    d1, floor = np.array([first[c] for c in common]).T
    d2, floor2 = np.array([second[c] for c in common]).T
    if not np.allclose(floor, floor2, rtol=1e-9, atol=0.0):
        raise ValueError("the noise floors differ: the results are not on the same evaluation set")
    wins, losses = int((d2 < d1).sum()), int((d2 > d1).sum())
    return {
        "configs": len(common),
        "ratio": [float(d1.mean() / floor.mean()), float(d2.mean() / floor.mean())],
        "distance_ratio": [float(root(d).mean() / root(floor).mean()) for d in (d1, d2)],
        "median_ratio": [float(np.median(d1 / floor)), float(np.median(d2 / floor))],
        "within_3x": [int((d1 <= 3 * floor).sum()), int((d2 <= 3 * floor).sum())],
        "within_3x_distance": [int((d1 <= 9 * floor).sum()), int((d2 <= 9 * floor).sum())],  # D <= 3 floor's D
        "second_closer": wins,
        "sign_test_p": sign_test(wins, wins + losses),
        "geomean_change": float(np.exp(np.mean(np.log(d2 / d1)))),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("first", type=Path)
    parser.add_argument("second", type=Path)
    args = parser.parse_args()
    try:
        result = compare(load(args.first), load(args.second))
    except ValueError as error:
        sys.exit(f"{args.first}, {args.second}: {error}")
    (r1, r2), (m1, m2), (w1, w2) = result["ratio"], result["median_ratio"], result["within_3x"]
    print(f"| | {args.first.name} | {args.second.name} |\n|---|---|---|")
    print(f"| ratio of D^2 ({result['configs']} configs) | {r1:.2f} | {r2:.2f} |")
    print("| ratio of D = sqrt(D^2) | {:.2f} | {:.2f} |".format(*result["distance_ratio"]))
    print(f"| median per-config ratio of D^2 | {m1:.2f} | {m2:.2f} |")
    print(f"| within 3x in D^2 | {w1} | {w2} |")
    print(f"| median per-config ratio of D | {math.sqrt(m1):.2f} | {math.sqrt(m2):.2f} |")
    print("| within 3x in D | {} | {} |".format(*result["within_3x_distance"]))
    print(
        f"\nsecond closer on {result['second_closer']} of {result['configs']} "
        f"(sign test p = {result['sign_test_p']:.2g}); "
        f"geometric mean of the per-config change {result['geomean_change']:.3f}"
    )


if __name__ == "__main__":
    main()
