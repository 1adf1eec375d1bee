"""A run's record for people: ``log.csv`` and ``loss.png`` in the run folder.

Both are rewritten whole from the log history at every checkpoint (atomically,
``files.py``): train rows every ``--log-every`` steps, validation rows every
``--val-every`` steps. The checkpoint holds the same history, so a resumed
run's log continues where it stopped.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from jax_train.files import atomic_write_bytes

LOG_NAME = "log.csv"
PLOT_NAME = "loss.png"

LOG_COLUMNS = (
    "step",
    "split",
    "loss",
    "kl",
    "exit_mse",
    "energy_score",
    "absorption_mse",
    "absorption_mae",
    "grad_norm",
    "lr",
    "samples_per_s",
)


def write_log(path: Path, history: list[dict]) -> None:
    """Atomically writes the history as CSV (LOG_COLUMNS; blank where n/a)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(
        buffer, LOG_COLUMNS, restval="", extrasaction="ignore", lineterminator="\n"
    )
    writer.writeheader()
    writer.writerows(history)
    atomic_write_bytes(path, buffer.getvalue().encode())


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def write_plot(path: Path, history: list[dict]) -> None:
    """Atomically writes the loss curves (train and validation, log scale) as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    terms = (
        ("loss", "total loss"),
        ("kl", "KL (VAE)"),
        ("exit_mse", "exit MSE, standardised (VAE)"),
        ("energy_score", "energy score of prior samples, standardised"),
        ("absorption_mse", "absorption MSE"),
    )
    # Terms an objective does not compute are NaN (or a zero KL): no panel.
    series = {
        key: {split: [(r["step"], r[key]) for r in history if r["split"] == split and _positive(r.get(key))]
              for split in ("train", "validation")}
        for key, _ in terms
    }  # fmt: skip
    shown = [(key, title) for key, title in terms if any(series[key].values())] or list(terms[:1])
    columns = min(3, len(shown))
    rows = -(-len(shown) // columns)
    # A fixed layout: constrained_layout costs ~1 s per plot on 2 cores.
    height = 3.5 * rows
    fig, axes = plt.subplots(rows, columns, figsize=(4.7 * columns, height), squeeze=False)
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.5 / height, top=1 - 0.3 / height, wspace=0.22, hspace=0.4)
    for ax in axes.flat[len(shown):]:
        ax.axis("off")
    for ax, (key, title) in zip(axes.flat, shown):
        for split, style in (("train", "-"), ("validation", "o-")):
            if series[key][split]:
                steps, values = zip(*series[key][split])
                ax.plot(steps, values, style, label=split, markersize=3)
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())
