"""Render-level bias of learned models at equal spp, against error_time.py's volpath reference.

    python bench/render_bias.py --scene default --models models OTHER_MODEL_DIR [--spp 256]

The reference is error_time.py's (volpath in seeded chunks of 256 spp, cached
under out/eval/<scene>/; rendered here first where missing, with
--reference-spp). Each model renders the scene twice, --spp each, seeds 21
and 22 (native backend, cached under out/eval/<scene>/bias/), and so does
volpath-poly, the model's training target. Its squared bias
is

    MSE(mean of the two, reference) - noise of that mean - noise of the reference

(a mean's noise, its variance, from the spread of its independent parts; all
per pixel and channel, averaged), relative to the reference's mean square: the
error that more samples would not remove, as a relative L2 error once its
square root is taken. The MSE is not weighted per pixel (relMSE's
1 / (reference^2 + 0.01) would correlate the weights with the reference's noise
and bias the estimate upward), so the estimate is unbiased. The control is the
same estimate for volpath itself, the last two reference chunks against the
mean of the others: zero within the estimate's scatter.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
from common import ROOT, machine, release_binary, write_json
from error_time import REFERENCE_CHUNK, read_exr, render

SEEDS = (21, 22)


def noise(parts: np.ndarray) -> float:
    """The variance of the mean of ``parts`` (independent images) from their spread,
    averaged over pixels and channels."""
    return float(np.mean(parts.var(axis=0, ddof=1) / len(parts)))


def bias(parts: np.ndarray, reference: np.ndarray, reference_noise: float) -> dict:
    """The squared bias of the mean of ``parts`` against ``reference`` (whose own noise
    is ``reference_noise``), relative to the reference's mean square."""
    scale = float(np.mean(reference**2))
    mse = float(np.mean((parts.mean(axis=0) - reference) ** 2))
    squared = (mse - noise(parts) - reference_noise) / scale
    return {"mse": mse / scale, "image_noise": noise(parts) / scale, "reference_noise": reference_noise / scale,
            "squared_bias": squared, "relative_bias": float(np.sqrt(max(squared, 0.0)))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="default")
    parser.add_argument("--models", type=Path, nargs="+", default=[ROOT / "models"])
    parser.add_argument("--spp", type=int, default=256, help="spp of each of the two renders per model")
    parser.add_argument("--reference-spp", type=int, default=1024)
    parser.add_argument("--res", type=int, nargs=2, default=[160, 120])
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "eval")
    parser.add_argument("--json", type=Path, default=None, help="default: bench/results/render_bias_<scene>.json")
    a = parser.parse_args()
    a.json = a.json or ROOT / "bench" / "results" / f"render_bias_{a.scene}.json"
    if a.reference_spp < 4 * REFERENCE_CHUNK:
        parser.error(f"--reference-spp must be at least {4 * REFERENCE_CHUNK}: the control needs four chunks")

    binary = release_binary("render")
    scene = ROOT / "scenes" / f"{a.scene}.gltf"
    folder = a.out / a.scene
    (folder / "bias").mkdir(parents=True, exist_ok=True)
    res = ["--res", *map(str, a.res)]
    chunks = []
    for i in range(a.reference_spp // REFERENCE_CHUNK):
        path = folder / f"reference-{i}.exr"
        seed = str(1000 * (i + 1))  # error_time.py's chunk seeds: the same cached images
        render(binary, scene, path, ["--sss", "volpath", "--spp", str(REFERENCE_CHUNK), "--seed", seed, *res])
        chunks.append(read_exr(path))
    chunks = np.stack(chunks)
    reference = chunks.mean(axis=0)
    others = chunks[:-2].mean(axis=0)
    rows = [{"model": "volpath (control: 2 reference chunks against the others)",
             **bias(chunks[-2:], others, noise(chunks[:-2]))}]

    def two_renders(name: str, args: list[str]) -> np.ndarray:
        parts = []
        for seed in SEEDS:
            path = folder / "bias" / f"{name}-{a.spp}spp-{seed}.exr"
            render(binary, scene, path, [*args, "--spp", str(a.spp), "--seed", str(seed), *res])
            parts.append(read_exr(path))
        return np.stack(parts)

    # The model's training target: the walk in the local cubic, then the same projection.
    rows.append({"model": "volpath-poly (PT [poly], the model's target)",
                 **bias(two_renders("volpath-poly", ["--sss", "volpath-poly"]), reference, noise(chunks))})
    for model in a.models:
        text = (model / "model.json").read_bytes()
        meta = json.loads(text)
        tag = hashlib.sha256(text).hexdigest()[:12]  # the cache tells models apart by their metadata
        parts = two_renders(f"learned-{tag}", ["--sss", "learned", "--backend", "native", "--model", str(model)])
        rows.append({"model": str(model), "training_steps": meta["training"].get("steps"),
                     **bias(parts, reference, noise(chunks))})
        print(f"{model}: relative bias {rows[-1]['relative_bias']:.4f}", file=sys.stderr)

    print(f"| {a.scene}, {a.res[0]}x{a.res[1]} (relative to the reference's mean square) | MSE | image noise "
          "| reference noise | squared bias | relative bias |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['model']} | {r['mse']:.2e} | {r['image_noise']:.2e} | {r['reference_noise']:.2e} | "
              f"{r['squared_bias']:.2e} | **{r['relative_bias']:.4f}** |")
    write_json(a.json, {"command": "python bench/render_bias.py " + " ".join(sys.argv[1:]), "machine": machine(),
                        "scene": a.scene, "spp": [a.spp] * len(SEEDS), "reference_spp": a.reference_spp,
                        "rows": rows})


if __name__ == "__main__":
    main()
