"""How far per-config corrections of the model's moments could go: oracles.

For each config of an evaluation set, the model's decoded exits (before
the surface steps) are corrected so that a moment of their distribution
matches the second 4096 tracer exits' (the set that the noise floor
compares with the first 4096), then put through the model's surface steps
and compared with the first 4096, exactly as `bench/eval/model_quality.py` does. The
corrections know the answer, so each ratio bounds from below what any
per-config correction of that moment (a scale net, for example) can reach.

    python bench/experiments/moment_oracle.py --model models --data data/eval-v2 --configs 240 \
        [--out docs/notebook/2026-12-18-against-the-bar/moment_oracle.json]
    python bench/experiments/moment_oracle.py --model models --data data/eval-v2 --start 240 --configs 512 \
        [--out docs/notebook/2026-12-18-against-the-bar/moment_oracle_rest.json]
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: bench, jax_train
from bench.common import write_json  # noqa: E402
from bench.evaluation import SAMPLES, decoded_exit_study  # noqa: E402
from bench.metrics import energy_distance, mean_distance, ratio_rows  # noqa: E402


def _power(cov: np.ndarray, p: float) -> np.ndarray:
    """cov^p of a symmetric positive semi-definite 3 x 3 matrix (eigenvalues floored)."""
    w, v = np.linalg.eigh(cov)
    return (v * np.maximum(w, 1e-12) ** p) @ v.T


def corrections(decoded: np.ndarray, stepped: np.ndarray, b: np.ndarray) -> dict[str, np.ndarray]:
    """Named corrections of the decoded exits [n, 3] (before the surface steps) that make one
    moment of the stepped exits [n, 3] (after them) that of the tracer exits b [n, 3]."""
    r_b, r_m = np.linalg.norm(b, axis=1), np.linalg.norm(stepped, axis=1)
    mu_b, mu_m = b.mean(0), stepped.mean(0)
    r = np.linalg.norm(decoded, axis=1, keepdims=True)
    spread = np.log(r_b).std() / np.log(r_m).std()
    return {
        "scale about the entry (mean distance)": decoded * (r_b.mean() / r_m.mean()),
        "shift (mean)": decoded + mu_b - mu_m,
        "mean and covariance": mu_b + (decoded - mu_m) @ (_power(np.cov(b.T), 0.5) @ _power(np.cov(stepped.T), -0.5)).T,
        "log distance: mean and spread": decoded / r * np.exp(np.log(r_b).mean() + (np.log(r) - np.log(r_m).mean()) * spread),
    }


def main() -> None:
    args, configs, sample, latent_z, on_surface, rng = decoded_exit_study(__doc__)

    distances: dict[str, list[float]] = {}
    for _, features, a, b in configs:
        aa = mean_distance(a, a)
        decoded, _ = sample(features, rng.standard_normal((SAMPLES, latent_z)).astype(np.float32))
        stepped = on_surface(features, decoded.astype(np.float32))
        compared = {"noise floor": b, "the model": stepped}
        compared.update({k: on_surface(features, x.astype(np.float32)) for k, x in corrections(decoded, stepped, b).items()})
        for name, x in compared.items():
            distances.setdefault(name, []).append(energy_distance(a, x, aa))
        print(f"\r{len(distances['noise floor'])} configs", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    rows = ratio_rows(distances, "noise floor", "exits")
    if args.out:
        write_json(args.out, {"model": str(args.model), "data": str(args.data), "start": args.start, "configs": rows[0]["configs"], "rows": rows})


if __name__ == "__main__":
    main()
