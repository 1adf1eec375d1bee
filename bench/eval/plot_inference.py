"""Log-log plot of samples/s against batch size for both backends.

    target/release/sss bench-infer --json > bench/results/inference.json
    python bench/eval/plot_inference.py bench/results/inference.json bench/results/inference.png
"""
import json
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main(source: str, target: str) -> None:
    data = json.load(open(source))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, mode in zip(axes, ("full", "shared")):
        for backend, colour in (("native", "tab:blue"), ("onnx", "tab:orange")):
            for threads, style in ((1, "--"), (2, "-")):
                rows = [r for r in data["rows"] if r["backend"] == backend and r["mode"] == mode and r["threads"] == threads]
                if rows:
                    ax.plot([r["batch"] for r in rows], [r["samples_per_second"] for r in rows], style, marker="o",
                            color=colour, label=f"{backend}, {threads} thread{'s' * (threads > 1)}")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ax.set_xlabel("batch size (samples)")
        ax.set_title(f"{mode} mode" + (" (decoder x8 per shading point)" if mode == "shared" else ""))
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("samples / s")
    axes[0].legend()
    fig.suptitle(f"learned BSSRDF inference; CPU peak {data['peak_gflops_per_core']:.0f} GFLOP/s per core ({data['peak_isa']})")
    fig.tight_layout()
    tmp = target + ".tmp.png"
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, target)


if __name__ == "__main__":
    main(*sys.argv[1:3])
