"""How far a rendered image is from a reference, and when a ladder of
renders reaches a given error: shared by bench/eval/error_time.py and
bench/vs_mitsuba.py (numpy only, so that the Mitsuba bench venv can run it)."""

from __future__ import annotations

import numpy as np


def rel_mse(x: np.ndarray, reference: np.ndarray) -> float:
    return float(np.mean((x - reference) ** 2 / (reference**2 + 1e-2)))


def rmse(x: np.ndarray, reference: np.ndarray) -> float:
    return float(np.sqrt(np.mean((x - reference) ** 2)))


def time_to_error(rows: list[dict], target: float, key: str = "rel_mse_corrected") -> float | None:
    """Render time at which the log-log interpolated error reaches `target`."""
    rows = sorted(rows, key=lambda r: r["seconds"])
    error = lambda r: max(r[key], 1e-12)
    for lo, hi in zip(rows, rows[1:]):
        if error(lo) >= target >= error(hi):
            f = (np.log(target) - np.log(error(lo))) / (np.log(error(hi)) - np.log(error(lo)))
            return float(np.exp(np.log(lo["seconds"]) + f * (np.log(hi["seconds"]) - np.log(lo["seconds"]))))
    if rows and error(rows[0]) <= target:
        return rows[0]["seconds"]
    return None


def reach_error(rows: list[dict], target: float, key: str = "rel_mse_corrected") -> tuple[float | None, bool]:
    """time_to_error, and whether that time is only an upper bound: the
    ladder was already below the target at its first budget."""
    t = time_to_error(rows, target, key)
    first = min(rows, key=lambda r: r["seconds"])
    return t, t is not None and first[key] <= target
