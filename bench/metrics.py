"""The distances by which the evaluation compares a model's exits with the tracer's.

Exits are [n, 3] float arrays in the scaled incident frame (units of sigma_n).

* ``energy_distance``: the squared energy distance
  D^2(X, Y) = 2 E|X - Y| - E|X - X'| - E|Y - Y'| (Szekely and Rizzo 2013); zero iff the
  distributions agree. Its square root D is a metric (Rizzo and Szekely 2016).
* ``sliced_wasserstein``: SW1, the mean over ``SLICES`` fixed directions of the 1D
  Wasserstein-1 distance of the projections, a metric in sigma_n.
* ``bucket_summary``: per bucket of configs, the ratio of the mean model distance to the mean
  noise floor (the same distance between two independent tracer sets) for D^2, D and SW1.
  D's and SW1's floors shrink as 1/sqrt(n) with the sample count n, D^2's as 1/n, so a ratio of
  D^2 is about the square of a ratio of D.

Used by ``bench/eval/model_quality.py`` and the studies in ``bench/experiments/``.
"""
from __future__ import annotations

import numpy as np

def mean_distance(a: np.ndarray, b: np.ndarray) -> float:
    """E|a_i - b_j| over all pairs, float64: |a - b|^2 = |a|^2 + |b|^2 - 2 a.b by one matrix product."""
    squared = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return float(np.sqrt(np.maximum(squared, 0.0)).mean())


def energy_distance(x: np.ndarray, y: np.ndarray, xx: float | None = None) -> float:
    xx = mean_distance(x, x) if xx is None else xx
    return 2 * mean_distance(x, y) - xx - mean_distance(y, y)


#: Directions that :func:`sliced_wasserstein` projects onto.
SLICES = 256


def slice_directions(count: int = SLICES) -> np.ndarray:
    """``count`` directions uniform on the unit sphere, [count, 3], the same on every call,
    so that every model and every floor is sliced alike."""
    d = np.random.default_rng(0).standard_normal((count, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def sliced_wasserstein(x: np.ndarray, y: np.ndarray, directions: np.ndarray) -> float:
    """Sliced Wasserstein-1 distance of two equally many samples [n, 3]: the mean over
    ``directions`` [k, 3] of the 1D W1 of the projections, which for equal counts is the mean
    gap between their sorted values (Rabin, Peyre, Delon, Bernot 2011; Bonneel et al. 2015)."""
    if len(x) != len(y):
        raise ValueError(f"sliced W1 here needs equally many samples, not {len(x)} and {len(y)}")
    return float(np.abs(np.sort(x @ directions.T, axis=0) - np.sort(y @ directions.T, axis=0)).mean())


def root_mean(squared: list[float]) -> float:
    """Mean of the metric D = sqrt(D^2) over configs (D^2 of a V-statistic is >= 0 up to rounding)."""
    return float(np.mean(np.sqrt(np.maximum(squared, 0.0))))


def ratio_rows(distances: dict[str, list[float]], floor: str, key: str) -> list[dict]:
    """Per named set of exits, its configs' mean distance D^2 and that over the mean of ``floor``'s
    (the noise floor), and the same ratio of D = sqrt(D^2), as rows ``{key: name, ...}``, printed
    as a Markdown table."""
    floor_mean, floor_root = float(np.mean(distances[floor])), root_mean(distances[floor])
    rows = [
        {key: k, "configs": len(v), "energy_distance": float(np.mean(v)), "ratio": float(np.mean(v)) / floor_mean,
         "distance_ratio": root_mean(v) / floor_root}
        for k, v in distances.items()
    ]
    print(f"| {key} | D^2 | ratio of D^2 | ratio of D |\n|---|---|---|---|")
    for r in rows:
        print(f"| {r[key]} | {r['energy_distance']:.4f} | {r['ratio']:.2f} | {r['distance_ratio']:.2f} |")
    return rows


def radius_90(exits: np.ndarray) -> float:
    """Spread of exits: the 90% quantile of their distance from the entry point (the frame's origin)."""
    return float(np.quantile(np.linalg.norm(exits, axis=1), 0.9))


def bucket_of(albedo_eff: float, g: float) -> str:
    return f"{'low' if albedo_eff < 0.5 else 'high'} albedo, {'low' if g < 0.475 else 'high'} g"


#: Spread buckets by the tracer's r90 (sigma_n), bounded about at eval-v1's
#: quartiles. Tight configs are those where the shape, not the material,
#: confines the exits (thin parts, mostly meshes).
SPREAD_BOUNDS = (1.4, 2.7, 3.6)
SPREAD_BUCKETS = ("tracer r90 < 1.4", "tracer r90 1.4-2.7", "tracer r90 2.7-3.6", "tracer r90 >= 3.6")


def spread_bucket_of(tracer_r90: float) -> str:
    return SPREAD_BUCKETS[int(np.searchsorted(SPREAD_BOUNDS, tracer_r90, side="right"))]


def bucket_summary(name: str, selected: list[dict]) -> dict | None:
    """A bucket's mean distances and floors and their ratios (mean distance over mean floor) for
    D^2 (``energy_distance``, ``ratio``), D (``distance_ratio``) and SW1; None if it is empty."""
    if not selected:
        return None
    column = lambda key: [r[key] for r in selected]  # noqa: E731
    model, floor = float(np.mean(column("model_distance"))), float(np.mean(column("noise_floor")))
    sliced, sliced_floor = float(np.mean(column("model_sliced_w1"))), float(np.mean(column("floor_sliced_w1")))
    return {"bucket": name, "configs": len(selected), "energy_distance": model, "noise_floor": floor,
            "ratio": model / floor, "distance_ratio": root_mean(column("model_distance")) / root_mean(column("noise_floor")),
            "sliced_w1": sliced, "sliced_w1_floor": sliced_floor, "sliced_w1_ratio": sliced / sliced_floor,
            "absorption_mae": float(np.mean(column("absorption_error")))}
