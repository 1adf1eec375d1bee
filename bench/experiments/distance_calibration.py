"""What a ratio to the noise floor means: the energy distance of known perturbations.

For the configs of an evaluation set, the second 4096 tracer exits are
perturbed in known ways and compared with the first 4096, exactly as
`bench/eval/model_quality.py` compares model samples, by D^2, D = sqrt(D^2) and sliced
W1; each ratio is the mean distance over the mean noise floor. A 5% error in
spread alone, for example, puts a perfect shape at about 2.5x the floor in
D^2, 1.6x in D.

    python bench/experiments/distance_calibration.py --data data/eval-v2 --configs 80 [--out bench/results/distance_calibration.json]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: bench, jax_train
from bench.common import write_json  # noqa: E402
from bench.evaluation import floored_configs  # noqa: E402
from bench.metrics import (  # noqa: E402
    energy_distance,
    mean_distance,
    ratio_rows,
    slice_directions,
    sliced_wasserstein,
)


def perturbations(b: np.ndarray, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Named perturbations of the tracer exits b [n, 3] of a config (sigma_n units)."""
    mean, cov = b.mean(0), np.cov(b.T)
    spread = np.sqrt(np.trace(cov) / 3)  # rms distance from the mean per axis
    return {
        "unperturbed (noise floor)": b,
        "shifted by 5% of the spread": b + 0.05 * spread * np.array([1.0, 0.0, 0.0]),
        "scaled by 1.05 about the mean": mean + 1.05 * (b - mean),
        "blurred by 0.05 sigma_n": b + 0.05 * rng.standard_normal(b.shape),
        "blurred by 0.2 sigma_n": b + 0.2 * rng.standard_normal(b.shape),
        "Gaussian of the same mean and covariance": rng.multivariate_normal(mean, cov, len(b)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--configs", type=int, default=80, help="the first N configs (default 80)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)

    directions = slice_directions()
    distances: dict[str, list[float]] = {}
    sliced: dict[str, list[float]] = {}
    for _, _, a, b in floored_configs(args.data, stop=args.configs):
        aa = mean_distance(a, a)
        for name, x in perturbations(b, rng).items():
            distances.setdefault(name, []).append(energy_distance(a, x, aa))
            sliced.setdefault(name, []).append(sliced_wasserstein(a, x, directions))
        print(f"\r{len(distances['unperturbed (noise floor)'])} configs", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    floor = "unperturbed (noise floor)"
    rows = ratio_rows(distances, floor, "perturbation")
    print("\n| perturbation | ratio of sliced W1 |\n|---|---|")
    for r in rows:
        r["sliced_w1_ratio"] = float(np.mean(sliced[r["perturbation"]]) / np.mean(sliced[floor]))
        print(f"| {r['perturbation']} | {r['sliced_w1_ratio']:.2f} |")
    if args.out:
        write_json(args.out, {"configs": rows[0]["configs"], "rows": rows})


if __name__ == "__main__":
    main()
