"""Quality of a shipped model against the polynomial tracer, on configs it never saw.

For every config of an evaluation set (`sss gen-data --evaluation ...`, which
holds 8192 tracer exits per config), draws 4096 exits from the model (ONNX
graphs through onnxruntime, then the model's surface steps onto P = 0: what
the renderer runs before its projection onto the mesh; half of them, as the
renderer does, from the config's mirror image y -> -y, mirrored back;
`--no-mirror` draws all from the config) and compares them
with the first 4096 tracer exits by the energy distance
    D^2(X, Y) = 2 E|X - Y| - E|X - X'| - E|Y - Y'|
(Szekely and Rizzo 2013; zero iff the distributions agree), and by the sliced
Wasserstein distance SW1 (the mean over 256 fixed directions of the 1D
Wasserstein-1 distance of the projections). The noise floor is the same
distance between the first and second 4096 tracer exits. D^2 is the square of
a metric D; D and SW1 are metrics in sigma_n, whose floors shrink as
1/sqrt(n) with the sample count n where D^2's shrinks as 1/n, so a ratio of
D^2 is about the square of a ratio of D. Each bucket's ratio is its mean
distance over its mean floor, for D^2, D and SW1. Absorption: mean absolute
error against the config's 1024-path estimate.

    python bench/eval/model_quality.py --model models --data data/eval-v1 [--out bench/results/model_quality.json]
    python bench/eval/model_quality.py --checkpoint data/runs/v2/checkpoint.npz --data data/eval-v1 --configs 80
    python bench/eval/model_quality.py --model models --data data/eval-v2 --start 240
    python bench/eval/model_quality.py --data data/seen-v2 --training-data data/v2 --plot-worst worst.png

`--plot PNG` draws tracer and model exits of the first configs of each material
bucket, seen along the incident frame's z (the refracted direction);
`--plot-worst PNG` the configs farthest from the tracer, along all three axes.
`--start N` skips the first N configs: where models were chosen on the first
240, the rest of the set confirms the choice without having steered it.
`--checkpoint` samples a training checkpoint (its moving average, where the
run kept one) in JAX instead (the exported graphs compute the same to
~1e-6): for comparing runs before exporting one.
`--surface-steps K` applies K surface steps instead of the model's (what
`export.py --surface-steps K` would ship). `--training-data DATA` (the
model's training set) adds buckets by whether a config's shape instance was
in DATA's training split: on an evaluation set made with the training seed
and shapes, most configs lie on shapes the model trained on, which tells what
it has not learned apart from what it does not generalise.

Prints a markdown table per material bucket, shape kind and exit spread (the
tracer's r90, the 90% quantile of the exits' distance from the entry point).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: bench, jax_train
from bench.common import save_figure, write_json  # noqa: E402
from bench.evaluation import (  # noqa: E402
    MESH_FAMILY,
    SAMPLES,
    checkpoint_sampler,
    floored_configs,
    mirror_symmetrized,
    onnx_sampler,
)
from bench.metrics import (  # noqa: E402
    SPREAD_BUCKETS,
    bucket_of,
    bucket_summary,
    energy_distance,
    mean_distance,
    radius_90,
    slice_directions,
    sliced_wasserstein,
    spread_bucket_of,
)
from jax_train import data as data_lib  # noqa: E402


PLOT_PER_BUCKET = 2


def plot_exits(path: Path, shown: list[dict]) -> None:
    """Rows of configs: tracer exits and model exits projected on the incident frame's xy plane."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    columns = 4
    rows = (len(shown) + columns - 1) // columns
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 3.3 * rows), squeeze=False)
    for ax, item in zip(axes.flat, shown):
        tracer, model, row = item["tracer"], item["model"], item["row"]
        lim = np.percentile(np.abs(np.concatenate([tracer[:, :2], model[:, :2]])), 98) * 1.1
        ax.scatter(tracer[:, 0], tracer[:, 1], s=1, alpha=0.25, color="tab:blue", label="tracer", rasterized=True)
        ax.scatter(model[:, 0], model[:, 1], s=1, alpha=0.25, color="tab:orange", label="model", rasterized=True)
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_title(f"a'={row['albedo_eff']:.2f} g={row['g']:.2f}\nED {row['model_distance']:.3f}, "
                     f"{row['model_distance'] / row['noise_floor']:.0f}x floor", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.flat[len(shown):]:
        ax.axis("off")
    axes.flat[0].legend(loc="upper right", fontsize=7, markerscale=6)
    fig.suptitle("exits in the scaled incident frame (x, y in sigma_n): polynomial tracer vs model", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)


WORST_SHOWN = 6


def plot_worst(path: Path, worst: list[dict]) -> None:
    """One row per config, worst first: tracer and model exits seen along each axis of the incident frame."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    views = ((0, 1), (0, 2), (1, 2))
    fig, axes = plt.subplots(len(worst), len(views), figsize=(9.6, 3.2 * len(worst)), squeeze=False)
    for axes_row, item in zip(axes, worst):
        tracer, model, row = item["tracer"], item["model"], item["row"]
        both = np.concatenate([tracer, model])
        lo, hi = np.percentile(both, 0.5, axis=0), np.percentile(both, 99.5, axis=0)
        for ax, (u, v) in zip(axes_row, views):
            ax.scatter(tracer[:, u], tracer[:, v], s=1, alpha=0.25, color="tab:blue", label="tracer", rasterized=True)
            ax.scatter(model[:, u], model[:, v], s=1, alpha=0.25, color="tab:orange", label="model", rasterized=True)
            ax.set_xlim(lo[u], hi[u])
            ax.set_ylim(lo[v], hi[v])
            ax.set_aspect("equal")
            ax.set_xlabel("xyz"[u], fontsize=8)
            ax.set_ylabel("xyz"[v], fontsize=8)
            ax.tick_params(labelsize=7)
        axes_row[0].set_title(f"config {row['config']}{' (mesh)' if row['mesh'] else ''}: a'={row['albedo_eff']:.2f} "
                              f"g={row['g']:.2f}, {row['model_distance'] / row['noise_floor']:.0f}x floor",
                              fontsize=8, loc="left")
    axes[0, 0].legend(loc="upper right", fontsize=7, markerscale=6)
    fig.suptitle("configs with the largest energy distance (scaled incident frame, sigma_n; z: refracted direction)",
                 fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.985))
    save_figure(fig, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=Path("models"))
    parser.add_argument("--checkpoint", type=Path, default=None, help="a training checkpoint instead of --model")
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--configs", type=int, default=None, help="evaluate only the first N configs")
    parser.add_argument("--start", type=int, default=0,
                        help="skip the first N configs (a part of the set that no choice was made on)")
    parser.add_argument("--every", type=int, default=1, help="evaluate only every K-th config (0, K, 2K, ...)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--surface-steps", type=int, default=None,
                        help="surface steps to apply (default: the model's, or the checkpoint's training count)")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--plot", type=Path, default=None, help="PNG of tracer vs model exits per bucket")
    parser.add_argument("--plot-worst", type=Path, default=None,
                        help=f"PNG of tracer vs model exits of the {WORST_SHOWN} configs farthest from the tracer")
    parser.add_argument("--no-mirror", action="store_true",
                        help="draw every sample from the config itself, not half from its mirror image "
                             "(the renderer draws half and half)")
    parser.add_argument("--no-scale", action="store_true",
                        help="leave out the model's scale net (jax_train/scale.py), where it has one")
    parser.add_argument("--training-data", type=Path, default=None,
                        help="the model's training set: adds buckets of configs on shape instances it trained on "
                             "and on the others (for an evaluation set made with the training seed)")
    args = parser.parse_args()
    if args.every < 1:
        parser.error("--every must be at least 1")
    if args.start < 0:
        parser.error("--start must not be negative")

    if args.checkpoint:
        sample, latent_z, model_frame = checkpoint_sampler(args.checkpoint, args.surface_steps)
    else:
        sample, latent_z, model_frame = onnx_sampler(args.model, args.surface_steps, not args.no_scale)
    if not args.no_mirror:
        sample = mirror_symmetrized(sample)
    rng = np.random.default_rng(args.seed)
    trained_on = data_lib.training_instances(args.training_data) if args.training_data else None

    directions = slice_directions()
    rows, shown, worst = [], [], []
    for config, features, a, b in floored_configs(args.data, model_frame, args.configs, args.start, args.every):
        z = rng.standard_normal((SAMPLES, latent_z)).astype(np.float32)
        model, absorption = sample(features, z)
        aa = mean_distance(a, a)
        rows.append(
            {
                "config": int(config["config"]),
                "mesh": bool(config["family"] == MESH_FAMILY),
                "albedo_eff": config["albedo_eff"],
                "g": config["g"],
                "model_distance": energy_distance(a, model, aa),
                "noise_floor": energy_distance(a, b, aa),
                "model_sliced_w1": sliced_wasserstein(a, model, directions),
                "floor_sliced_w1": sliced_wasserstein(a, b, directions),
                "absorption_error": abs(absorption - config["absorption"]),
                "tracer_r90": radius_90(a),
                "model_r90": radius_90(model),
            }
        )
        if trained_on is not None:
            rows[-1]["trained_on_shape"] = config["description"] in trained_on
        bucket = bucket_of(config["albedo_eff"], config["g"])
        if args.plot and sum(item["bucket"] == bucket for item in shown) < PLOT_PER_BUCKET:
            shown.append({"tracer": a, "model": model, "row": rows[-1], "bucket": bucket})
        if args.plot_worst:
            worst.append({"tracer": a, "model": model, "row": rows[-1]})
            worst = sorted(worst, key=lambda item: -item["row"]["model_distance"])[:WORST_SHOWN]
        print(f"\r{len(rows)} configs", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)

    buckets = [bucket_summary("all", rows), bucket_summary("meshes", [r for r in rows if r["mesh"]]),
               bucket_summary("procedural", [r for r in rows if not r["mesh"]])]
    if trained_on is not None:
        for seen, kind in ((True, "trained on"), (False, "not trained on")):
            buckets.append(bucket_summary(f"shapes {kind}", [r for r in rows if r["trained_on_shape"] == seen]))
            for mesh, shapes in ((True, "meshes"), (False, "procedural")):
                buckets.append(bucket_summary(f"{shapes} {kind}",
                                              [r for r in rows if r["trained_on_shape"] == seen and r["mesh"] == mesh]))
    for albedo in ("low", "high"):
        for g in ("low", "high"):
            name = f"{albedo} albedo, {g} g"
            buckets.append(bucket_summary(name, [r for r in rows if bucket_of(r["albedo_eff"], r["g"]) == name]))
    for name in SPREAD_BUCKETS:
        buckets.append(bucket_summary(name, [r for r in rows if spread_bucket_of(r["tracer_r90"]) == name]))
    buckets = [b for b in buckets if b]
    print("| bucket | configs | D^2 | floor | ratio of D^2 | ratio of D | SW1 | floor | ratio of SW1 | absorption MAE |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for b in buckets:
        print(f"| {b['bucket']} | {b['configs']} | {b['energy_distance']:.4f} | {b['noise_floor']:.4f} | "
              f"{b['ratio']:.2f} | {b['distance_ratio']:.2f} | {b['sliced_w1']:.4f} | {b['sliced_w1_floor']:.4f} | "
              f"{b['sliced_w1_ratio']:.2f} | {b['absorption_mae']:.4f} |")
    if args.plot:
        plot_exits(args.plot, sorted(shown, key=lambda item: item["bucket"]))
    if args.plot_worst:
        plot_worst(args.plot_worst, worst)
    if args.out:
        write_json(args.out, {"buckets": buckets, "configs": rows})


if __name__ == "__main__":
    main()
