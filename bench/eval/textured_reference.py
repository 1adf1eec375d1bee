"""Mitsuba 3's render of the textured diffuse scene, the reference that
tests/render.rs compares `render` with (issue 37, bar 3).

    python3 -m venv out/mitsuba-venv && out/mitsuba-venv/bin/pip install mitsuba==3.9.1
    out/mitsuba-venv/bin/python bench/eval/textured_reference.py [--spp 4096]

Reads scenes/textured.gltf through bench/mitsuba_scene.py (the checker's
PNG becomes a `bitmap` reflectance, nearest-filtered and repeating, on the
floor's TEXCOORD_0), renders it with Mitsuba's volpath at 160 x 120 and
writes tests/reference/textured-mitsuba.exr, plus the block agreement with
`render --sss volpath` at the same spp in
bench/results/textured_reference.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from bench import mitsuba_scene as ms  # noqa: E402

SCENE = ROOT / "scenes" / "textured.gltf"
REFERENCE = ROOT / "tests" / "reference" / "textured-mitsuba.exr"
RESULT = ROOT / "bench" / "results" / "textured_reference.json"
WIDTH, HEIGHT, BLOCK = 160, 120, 12


def blocks(image: np.ndarray) -> np.ndarray:
    """Per 12 x 12 block and channel, the mean."""
    h, w = HEIGHT // BLOCK, WIDTH // BLOCK
    return image[: h * BLOCK, : w * BLOCK].reshape(h, BLOCK, w, BLOCK, 3).mean(axis=(1, 3))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--spp", type=int, default=4096)
    parser.add_argument("--variant", default="auto", help="a Mitsuba variant, or auto (llvm_ad_rgb where libLLVM 16-19 loads)")
    args = parser.parse_args()
    variant = ms.set_variant(args.variant)
    import mitsuba as mi

    scene = ms.read_gltf(SCENE)
    with tempfile.TemporaryDirectory() as folder:
        d = ms.mitsuba_dict(scene, Path(folder), WIDTH, HEIGHT, spp=args.spp)
        mitsuba = np.array(mi.render(mi.load_dict(d), spp=args.spp), dtype=np.float64)[..., :3]
        ours_path = Path(folder) / "ours"
        subprocess.run(
            [str(ROOT / "target/release/render"), str(SCENE), "--sss", "volpath", "--spp", str(args.spp),
             "--res", str(WIDTH), str(HEIGHT), "--out", str(ours_path)],
            check=True,
        )
        ours = ms.read_exr(ours_path.with_suffix(".exr")).astype(np.float64)
    ms.write_exr(REFERENCE, mitsuba.astype(np.float32))
    a, b = blocks(ours), blocks(mitsuba)
    relative = np.abs(a - b) / np.maximum(b, 1e-3)
    result = {
        "scene": str(SCENE.relative_to(ROOT)),
        "mitsuba_variant": variant,
        "spp": args.spp,
        "size": [WIDTH, HEIGHT],
        "block": BLOCK,
        "mean_ours": a.mean(axis=(0, 1)).tolist(),
        "mean_mitsuba": b.mean(axis=(0, 1)).tolist(),
        "block_relative_difference_median": float(np.median(relative)),
        "block_relative_difference_p95": float(np.percentile(relative, 95)),
        "block_relative_difference_max": float(relative.max()),
    }
    tmp = RESULT.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n")
    tmp.replace(RESULT)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
