"""Slabs under a collimated beam, tracer against model (the paper's Fig. 12).

    python bench/eval/slabs.py [--paths 200000]

For slabs of several optical thicknesses and anisotropies, at normal and
oblique (60 degree) incidence, runs `sss trace --slab` (the random walk in the
exact slab polynomial) and `sss trace --slab --model` (the learned model on the
same configuration, weighted by one minus its absorption) and compares:
reflected / transmitted / absorbed fractions among scattered light, and
histograms of exit x on the top and bottom faces. Writes
bench/results/slabs.json and bench/results/slabs.png.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: bench, jax_train
from bench.common import ROOT, release_binary, run_json, save_figure, write_json  # noqa: E402

# (optical thickness sigma_t * T, g, theta degrees); albedo 0.99, eta 1.33, T = 1.
CONFIGS = [(tau, g, theta) for tau in (2.0, 8.0, 32.0) for g in (0.0, 0.9) for theta in (0.0, 60.0)]
ALBEDO = 0.99
ETA = 1.33


def trace(binary: Path, tau: float, g: float, theta: float, paths: int, npy: Path, model: bool) -> dict:
    command = [
        str(binary),
        "trace",
        "--slab",
        "1",
        "--sigma-t",
        str(tau),
        "--albedo",
        str(ALBEDO),
        "--g",
        str(g),
        "--eta",
        str(ETA),
        "--theta",
        str(theta),
        "--paths",
        str(paths),
        "--seed",
        "3",
        "--json",
        "--out",
        str(npy),
    ]
    if model:
        command += ["--model", str(ROOT / "models"), "--backend", "native"]
    return run_json(command)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--paths", type=int, default=200_000)
    parser.add_argument("--json", type=Path, default=ROOT / "bench" / "results" / "slabs.json")
    args = parser.parse_args()
    binary = release_binary("sss")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = []
    fig, axes = plt.subplots(len(CONFIGS) // 2, 4, figsize=(16, 2.4 * len(CONFIGS) // 2), squeeze=False)
    with tempfile.TemporaryDirectory() as tmp:
        for i, (tau, g, theta) in enumerate(CONFIGS):
            tracer_npy, model_npy = Path(tmp) / "t.npy", Path(tmp) / "m.npy"
            t = trace(binary, tau, g, theta, args.paths, tracer_npy, model=False)
            m = trace(binary, tau, g, theta, args.paths, model_npy, model=True)
            tracer_exits, model_exits = np.load(tracer_npy), np.load(model_npy)
            row = {"tau": tau, "g": g, "theta": theta, "albedo": ALBEDO, "eta": ETA}
            for key in ("reflected", "transmitted", "absorbed"):
                row[f"tracer_{key}"] = t["of_scattered"][key]["fraction"]
                row[f"tracer_{key}_se"] = t["of_scattered"][key]["stderr"]
                row[f"model_{key}"] = m["fractions"][key]["fraction"]
                row[f"model_{key}_se"] = m["fractions"][key]["stderr"]
            row["model_missed"] = m["fractions"]["missed"]["fraction"]
            rows.append(row)
            # Exit x histograms per face, weighted to fractions of the entering paths.
            scattered = t["paths"] - t["fractions"]["unscattered"]["count"]
            for face, sign in (("top", 1), ("bottom", -1)):
                ax = axes[i // 2][2 * (i % 2) + (0 if face == "top" else 1)]
                tz = tracer_exits[:, 2]
                t_sel = tracer_exits[(tz > -0.5) if sign > 0 else (tz <= -0.5)]
                mz = model_exits[:, 2]
                m_sel = model_exits[(mz > -0.5) if sign > 0 else (mz <= -0.5)]
                bins = np.linspace(-3, 3, 61)
                ax.hist(t_sel[:, 0], bins=bins, weights=np.full(len(t_sel), 1.0 / max(scattered, 1)),
                        histtype="step", label="tracer", color="k")
                ax.hist(m_sel[:, 0], bins=bins, weights=m_sel[:, 3] / max(m["paths"], 1),
                        histtype="step", label="model", color="C3")
                ax.set_title(f"tau {tau:g}, g {g:g}, {theta:g} deg: {face}", fontsize=8)
                ax.set_yscale("log")
                ax.tick_params(labelsize=6)
            print(
                f"tau {tau:>4g} g {g:<3g} theta {theta:>2g}: reflected {row['tracer_reflected']:.4f} vs "
                f"{row['model_reflected']:.4f}, transmitted {row['tracer_transmitted']:.4f} vs "
                f"{row['model_transmitted']:.4f}",
                flush=True,
            )
    axes[0][0].legend(fontsize=7)
    fig.suptitle("exit x histograms (fraction of scattered light per bin), slab T = 1", fontsize=10)
    fig.tight_layout()
    png = args.json.with_suffix(".png")
    save_figure(fig, png)
    record = {"command": "python bench/eval/slabs.py " + " ".join(sys.argv[1:]), "paths": args.paths, "rows": rows}
    write_json(args.json, record)
    print(f"wrote {args.json} and {png}")


if __name__ == "__main__":
    main()
