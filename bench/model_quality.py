"""Quality of a shipped model against the polynomial tracer, on configs it never saw.

For every config of an evaluation set (`sss gen-data --evaluation ...`, which
holds 8192 tracer exits per config), draws 4096 exits from the model (ONNX
graphs through onnxruntime: the artifact the renderer runs) and compares them
with the first 4096 tracer exits by the energy distance
    D^2(X, Y) = 2 E|X - Y| - E|X - X'| - E|Y - Y'|
(Szekely and Rizzo 2013; zero iff the distributions agree). The noise floor is
the same distance between the first and second 4096 tracer exits. Absorption:
mean absolute error against the config's 1024-path estimate.

    python bench/model_quality.py --model models --data data/eval-v1 [--out bench/results/model_quality.json]

Prints a markdown table per material bucket and shape kind.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort

SAMPLES = 4096
MESH_FAMILY = 7  # configs.npy 'family' of user meshes (after the 7 procedural families)


def mean_distance(a: np.ndarray, b: np.ndarray) -> float:
    """E|a_i - b_j| over all pairs, float64: |a - b|^2 = |a|^2 + |b|^2 - 2 a.b by one matrix product."""
    squared = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * (a @ b.T)
    return float(np.sqrt(np.maximum(squared, 0.0)).mean())


def energy_distance(x: np.ndarray, y: np.ndarray, xx: float | None = None) -> float:
    xx = mean_distance(x, x) if xx is None else xx
    return 2 * mean_distance(x, y) - xx - mean_distance(y, y)


def load_eval_set(data: Path):
    manifest = json.loads((data / "manifest.json").read_text())
    if not manifest["parameters"].get("evaluation"):
        sys.exit(f"{data}: not an evaluation set (make one with `sss gen-data --evaluation`)")
    columns = manifest["layout"]["configs"]
    for shard in manifest["shards"]:
        d = data / shard["name"]
        features = np.load(d / "features.npy", mmap_mode="r")
        exits = np.load(d / "exits.npy", mmap_mode="r")
        index = np.load(d / "config_index.npy")
        configs = np.load(d / "configs.npy")
        starts = np.searchsorted(index, configs[:, columns.index("config")])
        counts = np.diff(np.append(starts, len(index)))
        for row, start, count in zip(configs, starts, counts):
            yield dict(zip(columns, row)), features[start], exits[start : start + count]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, default=Path("models"))
    parser.add_argument("--data", type=Path, required=True)
    parser.add_argument("--configs", type=int, default=None, help="evaluate only the first N configs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()

    meta = json.loads((args.model / "model.json").read_text())
    options = ort.SessionOptions()
    options.intra_op_num_threads = os.cpu_count() or 1
    features_graph = ort.InferenceSession(str(args.model / meta["graphs"]["features"]["file"]), options)
    decoder = ort.InferenceSession(str(args.model / meta["graphs"]["decoder"]["file"]), options)
    rng = np.random.default_rng(args.seed)

    rows = []
    for n, (config, features, exits) in enumerate(load_eval_set(args.data)):
        if args.configs is not None and n >= args.configs:
            break
        if len(exits) < 2 * SAMPLES:
            continue  # too few tracer exits for a noise floor (very low albedo)
        latent, absorption = features_graph.run(["latent", "absorption"], {"features": features[None, :].astype(np.float32)})
        z = rng.standard_normal((SAMPLES, meta["latent_z"])).astype(np.float32)
        model = decoder.run(["exit"], {"latent": np.repeat(latent, SAMPLES, 0), "z": z})[0].astype(np.float64)
        a, b = np.asarray(exits[:SAMPLES], np.float64), np.asarray(exits[SAMPLES : 2 * SAMPLES], np.float64)
        aa = mean_distance(a, a)
        rows.append(
            {
                "config": int(config["config"]),
                "mesh": bool(config["family"] == MESH_FAMILY),
                "albedo_eff": config["albedo_eff"],
                "g": config["g"],
                "model_distance": energy_distance(a, model, aa),
                "noise_floor": energy_distance(a, b, aa),
                "absorption_error": abs(float(absorption[0, 0]) - config["absorption"]),
            }
        )
        print(f"\r{len(rows)} configs", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)

    def summary(name, selected):
        if not selected:
            return None
        model = float(np.mean([r["model_distance"] for r in selected]))
        floor = float(np.mean([r["noise_floor"] for r in selected]))
        mae = float(np.mean([r["absorption_error"] for r in selected]))
        return {"bucket": name, "configs": len(selected), "energy_distance": model, "noise_floor": floor,
                "ratio": model / floor, "absorption_mae": mae}

    buckets = [summary("all", rows), summary("evaluation meshes", [r for r in rows if r["mesh"]]),
               summary("procedural (unseen instances)", [r for r in rows if not r["mesh"]])]
    for albedo in ("low", "high"):
        for g in ("low", "high"):
            buckets.append(summary(f"{albedo} albedo, {g} g", [
                r for r in rows
                if (r["albedo_eff"] < 0.5) == (albedo == "low") and (r["g"] < 0.475) == (g == "low")]))
    buckets = [b for b in buckets if b]
    print("| bucket | configs | energy distance | noise floor | ratio | absorption MAE |")
    print("|---|---|---|---|---|---|")
    for b in buckets:
        print(f"| {b['bucket']} | {b['configs']} | {b['energy_distance']:.4f} | {b['noise_floor']:.4f} | "
              f"{b['ratio']:.2f} | {b['absorption_mae']:.4f} |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_suffix(".tmp")
        tmp.write_text(json.dumps({"buckets": buckets, "configs": rows}, indent=1))
        os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
