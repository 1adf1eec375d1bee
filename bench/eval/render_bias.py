"""Render-level bias of learned models at equal spp, against error_time.py's volpath reference.

    python bench/eval/render_bias.py --scene default --models models OTHER_MODEL_DIR [--spp 256] [--fresh]

The reference is error_time.py's (volpath in seeded chunks of 256 spp, cached
under out/eval/<scene>/; rendered here first where missing, with
--reference-spp). Each model renders the scene twice, --spp each, seeds 21
and 22 (native backend), and so do `auto` with the first model and
volpath-poly, the model's training target; these renders are cached under out/eval/<scene>/bias/ by method,
model metadata, resolution, spp and seed (`--fresh` re-renders them, e.g.
after a renderer change). Per pixel and channel, a method's squared bias is

    (mean of its two renders - reference)^2 - noise of that mean - noise of the reference

(a mean's noise, its variance, from the spread of its independent parts),
averaged over the image and divided by the reference's mean square (its own
noise taken out): the error that more samples would not remove, as a
relative L2 error once its square root is taken. The MSE is not weighted per
pixel (relMSE's 1 / (reference^2 + 0.01) would correlate the weights with the
reference's noise and bias the estimate upward). Two methods rendered with
the same seeds are also compared with each other directly, without the
reference: mean((a_1 - b_1) (a_2 - b_2)) estimates the squared distance
between their converged images, since the two seeds' differences are
independent. Standard errors come from the spread of the estimate over
8 x 8-pixel tiles. The control is volpath itself, the last two reference
chunks against the mean of the others: zero within its standard error.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: bench, jax_train
from bench.common import ROOT, machine, release_binary, write_json  # noqa: E402
from bench.eval.error_time import REFERENCE_CHUNK, read_exr, reference_chunks, render  # noqa: E402

SEEDS = (21, 22)
TILE = 8


def variance_of_mean(parts: np.ndarray) -> np.ndarray:
    """Per pixel and channel, the variance of the mean of ``parts`` (independent
    images, stacked on axis 0) from their spread."""
    return parts.var(axis=0, ddof=1) / len(parts)


def squared_bias(parts: np.ndarray, reference_parts: np.ndarray) -> np.ndarray:
    """Per pixel and channel, an unbiased estimate of (E[parts] - E[reference])^2,
    from independent renders of each."""
    error = parts.mean(axis=0) - reference_parts.mean(axis=0)
    return error**2 - variance_of_mean(parts) - variance_of_mean(reference_parts)


def squared_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per pixel and channel, an unbiased estimate of (E[a] - E[b])^2 from two
    renders of each method with the same two seeds: the seeds' differences are
    independent, so the mean of their product is the square of the mean."""
    return (a[0] - b[0]) * (a[1] - b[1])


def scale_of(reference_parts: np.ndarray) -> float:
    """The converged reference's mean square: the mean's, less its noise."""
    return float(np.mean(reference_parts.mean(axis=0) ** 2) - np.mean(variance_of_mean(reference_parts)))


def estimate(per_pixel: np.ndarray, scale: float) -> dict:
    """The image mean of ``per_pixel`` over ``scale``, with the standard error from
    its spread over TILE x TILE tiles (pixel errors correlate within a tile)."""
    h, w = (s - s % TILE for s in per_pixel.shape[:2])
    tiles = per_pixel[:h, :w].reshape(h // TILE, TILE, w // TILE, TILE, -1).mean(axis=(1, 3, 4)).ravel()
    value = float(per_pixel.mean()) / scale
    return {"value": value, "standard_error": float(tiles.std(ddof=1) / np.sqrt(len(tiles))) / scale,
            "relative_l2": float(np.sqrt(max(value, 0.0)))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="default")
    parser.add_argument("--models", type=Path, nargs="+", default=[ROOT / "models"])
    parser.add_argument("--spp", type=int, default=256, help="spp of each of the two renders per method")
    parser.add_argument("--reference-spp", type=int, default=1024)
    parser.add_argument("--res", type=int, nargs=2, default=[160, 120])
    parser.add_argument("--fresh", action="store_true", help="re-render the methods' images (not the reference)")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "eval")
    parser.add_argument("--json", type=Path, default=None, help="default: bench/results/render_bias_<scene>.json")
    a = parser.parse_args()
    a.json = a.json or ROOT / "bench" / "results" / f"render_bias_{a.scene}.json"
    if a.reference_spp < 4 * REFERENCE_CHUNK:
        parser.error(f"--reference-spp must be at least {4 * REFERENCE_CHUNK}: the control needs four chunks")

    binary = release_binary("render")
    scene = ROOT / "scenes" / f"{a.scene}.gltf"
    folder = a.out / a.scene
    if a.fresh:
        shutil.rmtree(folder / "bias", ignore_errors=True)
    (folder / "bias").mkdir(parents=True, exist_ok=True)
    res = ["--res", *map(str, a.res)]
    refs = reference_chunks(binary, scene, folder, a.reference_spp // REFERENCE_CHUNK, res)
    chunks = np.stack([image for image, _ in refs])
    scale = scale_of(chunks)

    def two_renders(name: str, args: list[str]) -> np.ndarray:
        parts = []
        for seed in SEEDS:
            path = folder / "bias" / f"{name}-{a.res[0]}x{a.res[1]}-{a.spp}spp-{seed}.exr"
            render(binary, scene, path, [*args, "--spp", str(a.spp), "--seed", str(seed), *res])
            parts.append(read_exr(path))
        return np.stack(parts)

    poly = two_renders("volpath-poly", ["--sss", "volpath-poly"])
    models = []
    for model in a.models:
        text = (model / "model.json").read_bytes()
        tag = hashlib.sha256(text).hexdigest()[:12]  # model.json holds its graphs' hashes
        steps = json.loads(text).get("training", {}).get("steps")
        args = ["--sss", "learned", "--backend", "native", "--model", str(model)]
        models.append((str(model), steps, two_renders(f"learned-{tag}", args)))
    auto = two_renders(f"auto-{models[0][0].replace('/', '_')}", ["--sss", "auto", "--backend", "native",
                                                                   "--model", str(a.models[0])])

    rows = [("volpath (control: 2 reference chunks against the others)", "volpath",
             squared_bias(chunks[-2:], chunks[:-2]), scale_of(chunks[:-2])),
            ("volpath-poly (PT [poly], the model's training target)", "volpath", squared_bias(poly, chunks), scale)]
    for name, _, parts in models:
        rows.append((f"learned, {name}", "volpath", squared_bias(parts, chunks), scale))
    rows.append((f"auto, {models[0][0]}", "volpath", squared_bias(auto, chunks), scale))
    for name, _, parts in models:
        rows.append((f"learned, {name}", "volpath-poly", squared_distance(parts, poly), scale))
    (first, _, first_parts), others = models[0], models[1:]
    for name, _, parts in others:
        rows.append((f"learned, {name} less learned, {first}", "volpath (difference of squared biases)",
                     squared_bias(parts, chunks) - squared_bias(first_parts, chunks), scale))

    table = [{"method": method, "against": against, **estimate(q, s)} for method, against, q, s in rows]
    for r in table:
        if r["against"].endswith("(difference of squared biases)"):
            r["relative_l2"] = None  # a difference of squares has no root to take
    print(f"| {a.scene}, {a.res[0]}x{a.res[1]}, {len(SEEDS)} x {a.spp} spp | against | squared error "
          "(of the reference's mean square) | standard error | relative L2 |")
    print("|---|---|---|---|---|")
    for r in table:
        root = "-" if r["relative_l2"] is None else f"{r['relative_l2']:.4f}"
        print(f"| {r['method']} | {r['against']} | {r['value']:.2e} | {r['standard_error']:.1e} | {root} |")
    write_json(a.json, {"command": "python bench/eval/render_bias.py " + " ".join(sys.argv[1:]), "machine": machine(),
                        "scene": a.scene, "resolution": a.res, "spp": [a.spp] * len(SEEDS),
                        "reference_spp": a.reference_spp, "models": [{"dir": n, "training_steps": s}
                                                                     for n, s, _ in models],
                        "rows": table})


if __name__ == "__main__":
    main()
