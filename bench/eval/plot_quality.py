"""Per-config ratio to the noise floor against the tracer's exit spread (r90),
from a bench/model_quality.py result.

    python bench/eval/plot_quality.py bench/results/model_quality.json bench/results/model_spread.png
"""
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: bench, jax_train
from bench.common import save_figure  # noqa: E402
from bench.metrics import SPREAD_BOUNDS  # noqa: E402


def main(source: str, target: str) -> None:
    rows = json.loads(Path(source).read_text())["configs"]
    r90 = np.array([r["tracer_r90"] for r in rows])
    ratios = np.array([r["model_distance"] / r["noise_floor"] for r in rows])
    mesh = np.array([r["mesh"] for r in rows])
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for kind, colour, label in ((True, "tab:orange", "mesh configs"), (False, "tab:blue", "procedural configs")):
        picked = mesh == kind
        ax.scatter(r90[picked], ratios[picked], s=14, color=colour, alpha=0.75, label=f"{label} ({picked.sum()})")
    for bound in SPREAD_BOUNDS:
        ax.axvline(bound, color="0.6", lw=0.8, ls=":")
    ax.axhline(3.0, color="tab:red", lw=1.0, ls="--", label="the bar (3x)")
    ratio = sum(r["model_distance"] for r in rows) / sum(r["noise_floor"] for r in rows)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("tracer r90: 90% quantile of the exits' distance from the entry (sigma_n)")
    ax.set_ylabel("energy distance / noise floor")
    ax.set_title(f"{len(rows)} configs, mean distance / mean floor {ratio:.2f}, median {np.median(ratios):.2f}")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    save_figure(fig, Path(target))


if __name__ == "__main__":
    main(*sys.argv[1:3])
