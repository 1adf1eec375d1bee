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

    python bench/model_quality.py --model models --data data/eval-v1 [--out bench/results/model_quality.json]
    python bench/model_quality.py --checkpoint data/runs/v2/checkpoint.npz --data data/eval-v1 --configs 80
    python bench/model_quality.py --model models --data data/eval-v2 --start 240
    python bench/model_quality.py --data data/seen-v2 --training-data data/v2 --plot-worst worst.png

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
import functools
import os
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort
from common import ROOT, read_json, save_figure, write_json

sys.path.insert(0, str(ROOT))
from jax_train import data as data_lib  # noqa: E402

SAMPLES = 4096
MESH_FAMILY = 7  # configs.npy 'family' of user meshes (after the 7 procedural families)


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


def tracer_halves(exits: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The first and second SAMPLES tracer exits of a config, float64; None where it
    has fewer than 2 x SAMPLES (very low albedo): too few for a noise floor."""
    if len(exits) < 2 * SAMPLES:
        return None
    return np.asarray(exits[:SAMPLES], np.float64), np.asarray(exits[SAMPLES : 2 * SAMPLES], np.float64)


def load_eval_set(data: Path, model_frame: str | None = None):
    """(config row, features [23], tracer exits [n, 3]) per config of an evaluation set
    whose incident frame suits a model trained in ``model_frame`` (data.FRAMES; None:
    no model reads the features)."""
    try:
        # The reader training uses: the same version and column-layout checks.
        manifest, _ = data_lib.read_manifest(data)
    except data_lib.DataError as e:
        sys.exit(f"error: {e}")
    if not manifest["parameters"].get("evaluation"):
        sys.exit(f"{data}: not an evaluation set (make one with `sss gen-data --evaluation`)")
    frame = data_lib.FRAMES.get(manifest["version"])
    # A model of the authors' frame trained on every rotation about z: any frame suits it.
    if model_frame not in (None, "authors") and frame != model_frame:
        sys.exit(f"{data}: features in the {frame} frame; the model reads the {model_frame} frame "
                 f"(make the set with `sss gen-data --frame {model_frame}`)")
    columns = manifest["layout"]["configs"]
    for shard in manifest["shards"]:
        d = data / shard["name"]
        features = np.load(d / "features.npy", mmap_mode="r")
        exits = np.load(d / "exits.npy", mmap_mode="r")
        index = np.load(d / "config_index.npy")
        configs = np.load(d / "configs.npy")
        instances = data_lib.instance_descriptions(d)
        starts = np.searchsorted(index, configs[:, columns.index("config")])
        counts = np.diff(np.append(starts, len(index)))
        for row, start, count in zip(configs, starts, counts):
            config = dict(zip(columns, row))
            config["description"] = instances[int(config["instance"])]
            yield config, features[start], exits[start : start + count]


def floored_configs(data: Path, model_frame: str | None = None, stop: int | None = None, start: int = 0, every: int = 1):
    """``(config, features, a, b)`` of the configs n of :func:`load_eval_set` with start <= n < stop
    and n % every == 0 that have the tracer exits a noise floor needs (:func:`tracer_halves`: a is
    what a model is compared with, b the floor's second set)."""
    for n, (config, features, exits) in enumerate(load_eval_set(data, model_frame)):
        if stop is not None and n >= stop:
            break
        if n < start or n % every:
            continue
        halves = tracer_halves(exits)
        if halves is not None:
            yield config, features, *halves


def surface_stepper(steps: int):
    """``(features [23], exits [n, 3]) -> exits float64`` after the model's surface steps
    (model.json ``surface``); built once per sampler, importing JAX only when there are steps."""
    if steps == 0:
        return lambda features, exits: np.asarray(exits, np.float64)
    from jax_train import model as model_lib

    def apply(features, exits):
        coefficients = features[None, : model_lib.NUM_COEFFICIENTS].astype(np.float32)
        return np.asarray(model_lib.project_to_surface(coefficients, exits, steps), np.float64)

    return apply


def onnx_sampler(model: Path, steps: int | None, scale: bool = True):
    """(features [23], z [n, 4]) -> (exits [n, 3] float64, absorption) through the exported graphs,
    the scale net's factor where the model has one (``scale``) and ``steps`` surface steps (None:
    those that model.json prescribes); with the latent size and the model's incident frame
    (data.FRAMES)."""
    meta = read_json(model / "model.json")
    on_surface = surface_stepper(meta.get("surface", {}).get("steps", 0) if steps is None else steps)
    options = ort.SessionOptions()
    options.intra_op_num_threads = os.cpu_count() or 1
    features_graph = ort.InferenceSession(str(model / meta["graphs"]["features"]["file"]), options)
    decoder = ort.InferenceSession(str(model / meta["graphs"]["decoder"]["file"]), options)
    scale_graph = (
        ort.InferenceSession(str(model / meta["graphs"]["scale"]["file"]), options)
        if scale and "scale" in meta["graphs"] else None
    )

    def sample(features, z):
        row = {"features": features[None, :].astype(np.float32)}
        latent, absorption = features_graph.run(["latent", "absorption"], row)
        exits = decoder.run(["exit"], {"latent": np.repeat(latent, len(z), 0), "z": z})[0]
        if scale_graph is not None:
            exits = exits * np.exp(scale_graph.run(["log_scale"], {**row, "latent": latent})[0][0, 0])
        return on_surface(features, exits), float(absorption[0, 0])

    return sample, meta["latent_z"], meta["training"].get("frame", "authors")


def checkpoint_sampler(path: Path, steps: int | None):
    """The same from a training checkpoint: export's render-time functions, in JAX
    (None: the training run's surface steps)."""
    from jax_train import model as model_lib
    from jax_train import train as train_lib

    ckpt = train_lib.load_checkpoint(path)
    config = model_lib.ModelConfig.from_json(ckpt.meta["run"]["model"])
    stats = data_lib.Standardization.from_json(ckpt.meta["standardization"])
    sample = params_sampler(ckpt.model_params, stats, config.surface_steps if steps is None else steps)
    return sample, config.latent_dim, ckpt.meta["run"]["frame"]


@functools.cache
def _jitted_graphs():
    """export's render-time functions compiled once, parameters as arguments: a
    sampler of new parameters (``bench/capacity.py`` evaluates many) reuses them."""
    import jax

    from jax_train import export as export_lib

    features = jax.jit(lambda arrays, x: export_lib.features_fn(arrays)(x))
    decoder = jax.jit(lambda arrays, latent, z: export_lib.decoder_fn(arrays)(latent, z))
    return features, decoder


def params_sampler(params, stats: data_lib.Standardization, steps: int):
    """The sampler of parameters in memory (a run being trained), with ``steps`` surface steps."""
    import jax.numpy as jnp

    from jax_train import export as export_lib

    on_surface = surface_stepper(steps)
    arrays = export_lib.graph_params(params, stats)
    features_graph, decoder = _jitted_graphs()

    def sample(features, z):
        latent, absorption = features_graph(arrays["features"], features[None, :].astype(np.float32))
        exits = decoder(arrays["decoder"], jnp.repeat(latent, len(z), 0), z)
        return on_surface(features, exits), float(absorption[0, 0])

    return sample


def mirror_symmetrized(sample):
    """The sampler that draws half its exits from the config and half from its mirror
    image, mirrored back (model.MIRROR_FEATURE_SIGNS); absorption their mean."""
    from jax_train import model as model_lib

    def symmetric(features, z):
        half = len(z) // 2
        direct, absorption = sample(features, z[:half])
        mirrored, mirrored_absorption = sample(features * model_lib.MIRROR_FEATURE_SIGNS, z[half:])
        exits = np.concatenate([direct, mirrored * model_lib.MIRROR_EXIT_SIGNS])
        return exits, 0.5 * (absorption + mirrored_absorption)

    return symmetric


def decoded_exit_study(description: str, extra=None):
    """What the scripts that rework the shipped model's decoded exits per config share
    (moment_oracle.py, reachability.py): their command line (--model, --data, --configs,
    --start, --seed, --out, and what ``extra(parser)`` adds), parsed, with the model's
    mirrored sampler of decoded exits (the scale net in, no surface steps), its latent
    size, the model's surface steps and an rng of --seed."""
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, required=True, help="an exported model folder")
    parser.add_argument("--data", type=Path, required=True, help="an evaluation set (sss gen-data --evaluation)")
    parser.add_argument("--configs", type=int, default=240, help="only configs before N (default 240)")
    parser.add_argument("--start", type=int, default=0, help="skip the configs before this one")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    if extra is not None:
        extra(parser)
    args = parser.parse_args()
    sample, latent_z, frame = onnx_sampler(args.model, 0)
    on_surface = surface_stepper(read_json(args.model / "model.json")["surface"]["steps"])
    configs = floored_configs(args.data, frame, args.configs, args.start)
    return args, configs, mirror_symmetrized(sample), latent_z, on_surface, np.random.default_rng(args.seed)


def bucket_of(albedo_eff: float, g: float) -> str:
    return f"{'low' if albedo_eff < 0.5 else 'high'} albedo, {'low' if g < 0.475 else 'high'} g"


#: Spread buckets by the tracer's r90 (sigma_n), bounded about at eval-v1's
#: quartiles. Tight configs are those where the shape, not the material,
#: confines the exits (thin parts, mostly meshes).
SPREAD_BOUNDS = (1.4, 2.7, 3.6)
SPREAD_BUCKETS = ("tracer r90 < 1.4", "tracer r90 1.4-2.7", "tracer r90 2.7-3.6", "tracer r90 >= 3.6")


def spread_bucket_of(tracer_r90: float) -> str:
    return SPREAD_BUCKETS[int(np.searchsorted(SPREAD_BOUNDS, tracer_r90, side="right"))]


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
