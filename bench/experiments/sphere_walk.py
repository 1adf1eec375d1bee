"""Three volumetric path tracers on one sphere: the project's `render --sss
volpath` (on an icosphere), Mitsuba 3's volpath (on the same icosphere and on
its analytic sphere, in the scene's units and in units 100 times smaller) and
an exact walk in numpy (on the exact sphere).

    out/mitsuba-venv/bin/python bench/experiments/sphere_walk.py [--sigma-t 100] [--spp 2048] \\
        [--json docs/notebook/2026-12-22-mitsuba-reference/sphere_walk.json]

A sphere of radius 0.5 in a constant white environment, nothing else: index
matched (eta 1), isotropic (g 0), albedo (0.99, 0.9405, 0.891). A camera
sample that enters scores albedo^N for the N scattering events before its
walk leaves the sphere, so the object-mean radiance is a property of the
walk alone (no boundary, no lights, no phase function). Each is the mean
over the pixels the sphere covers whole, 48 x 48 pixels, with one standard
error from 8 chunks.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from bench import mitsuba_scene as ms  # noqa: E402
from bench.common import ROOT, write_json  # noqa: E402
from bench.eval.unseen_meshes import icosphere  # noqa: E402

SIZE = 48
RADIUS = 0.5
ALBEDO = (0.99, 0.99 * 0.95, 0.99 * 0.9)
CHUNKS = 8


def exact_walk(mask: np.ndarray, camera: ms.Camera, sigma_t: float, spp: int, seed: int) -> np.ndarray:
    """Chunk means of the exact walk: camera rays as `render` makes them
    (pixel + jitter, y up), the analytic sphere, expected-value absorption."""
    rng = np.random.default_rng(seed)
    albedo = np.array(ALBEDO)
    tan_half = math.tan(camera.yfov / 2)
    ys, xs = np.nonzero(mask)
    px = np.repeat(xs, spp) + rng.random(len(xs) * spp)
    py = np.repeat(ys, spp) + rng.random(len(xs) * spp)
    d = np.stack([(2 * px / SIZE - 1) * tan_half, (1 - 2 * py / SIZE) * tan_half, -np.ones_like(px)], axis=1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)  # the camera looks down -z from camera.origin
    o = np.array(camera.origin)
    b = d @ o
    t = -b - np.sqrt(np.maximum(b * b - (o @ o - RADIUS**2), 0.0))
    score = np.zeros((len(px), 3))
    idx = np.arange(len(px))
    p, w = o + t[:, None] * d, np.ones((len(px), 3))
    while len(idx):
        flight = -np.log1p(-rng.random(len(idx))) / sigma_t
        bb = np.einsum("ij,ij->i", p, d)
        exit_t = -bb + np.sqrt(np.maximum(bb * bb - (np.einsum("ij,ij->i", p, p) - RADIUS**2), 0.0))
        out = flight >= exit_t
        score[idx[out]] += w[out]
        keep = ~out & (w[:, 0] * albedo[0] > 1e-9)
        idx, p, w = idx[keep], p[keep] + flight[keep, None] * d[keep], w[keep] * albedo
        v = rng.normal(size=(len(idx), 3))
        d = v / np.linalg.norm(v, axis=1, keepdims=True)
    return score.reshape(len(xs), CHUNKS, spp // CHUNKS, 3).mean(axis=(0, 2))


def summary(chunks) -> dict:
    x = np.asarray(chunks)
    return {"mean": x.mean(0).tolist(), "se": (x.std(0, ddof=1) / math.sqrt(len(x))).tolist()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sigma-t", type=float, default=100.0)
    parser.add_argument("--spp", type=int, default=2048)
    parser.add_argument("--render", type=Path, default=ROOT / "target" / "release" / "render")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "eval" / "sphere_walk")
    parser.add_argument("--json", type=Path)
    a = parser.parse_args()
    variant = ms.set_variant("auto", threads=2)
    import mitsuba as mi

    folder = a.out / f"sigma-t-{a.sigma_t:g}"
    positions, indices = icosphere(4)
    camera = ms.Camera(origin=(0.0, 0.0, 2.2), forward=(0.0, 0.0, -1.0), up=(0.0, 1.0, 0.0), yfov=math.radians(30))
    medium = ms.Medium((a.sigma_t,) * 3, ALBEDO, 0.0, 1.0)
    scene = ms.Scene(
        meshes=[ms.Mesh("object", positions * RADIUS, indices, ms.Material("medium", "subsurface", medium=medium))],
        camera=camera,
        environment=(1.0, 1.0, 1.0),
    )
    gltf = folder / "scene.gltf"
    ms.write_gltf(scene, gltf)
    scene = ms.read_gltf(gltf)
    coverage = mi.render(mi.load_dict(ms.mitsuba_dict(scene, folder, SIZE, SIZE, mask=["object/object"])), spp=1024)
    mask = np.array(coverage)[..., 0] >= 1.0 - 1e-6
    chunk = a.spp // CHUNKS
    rows = {}
    for scale, shape in [(s, shape) for s in (1.0, 100.0) for shape in ("icosphere", "analytic sphere")]:
        d = ms.mitsuba_dict(scene, folder, SIZE, SIZE, scale=scale)
        if shape == "analytic sphere":
            mesh = d["shape000"]
            d["shape000"] = {"type": "sphere", "radius": RADIUS * scale, "center": [0, 0, 0],
                             "bsdf": mesh["bsdf"], "interior": mesh["interior"]}  # fmt: skip
        loaded = mi.load_dict(d)
        rows[f"Mitsuba {mi.__version__} volpath ({variant}), {shape}, units x{scale:g}"] = summary(
            [np.array(mi.render(loaded, spp=chunk, seed=k + 1))[mask].mean(0) for k in range(CHUNKS)]
        )
    project = []
    for k in range(CHUNKS):
        out = folder / f"volpath-{chunk}spp-{k}"
        command = [str(a.render), str(gltf), "--sss", "volpath", "--spp", str(chunk), "--seed", str(1000 * (k + 1)),
                   "--res", str(SIZE), str(SIZE), "--threads", "2", "--json", "--out", str(out)]  # fmt: skip
        if not out.with_suffix(".exr").exists():
            subprocess.run(command, check=True, capture_output=True)
        project.append(ms.read_exr(out.with_suffix(".exr"))[mask].mean(0))
    rows["project volpath, icosphere"] = summary(project)
    rows["exact walk (numpy), analytic sphere"] = summary(exact_walk(mask, camera, a.sigma_t, a.spp, seed=7))
    exact = np.array(rows["exact walk (numpy), analytic sphere"]["mean"])
    print(f"sigma_t {a.sigma_t:g} (x diameter {2 * RADIUS * a.sigma_t:g}), {mask.sum()} pixels, {a.spp} spp")
    print(f"{'':65s} R / G / B (relative to the exact walk)")
    for name, r in rows.items():
        rel = 100 * (np.array(r["mean"]) / exact - 1)
        r["vs_exact_percent"] = rel.tolist()
        cells = "  ".join(f"{m:.5f} +- {s:.5f} ({x:+.2f}%)" for m, s, x in zip(r["mean"], r["se"], rel))
        print(f"{name:65s} {cells}")
    if a.json:
        record = {"sigma_t": a.sigma_t, "albedo": ALBEDO, "spp": a.spp, "pixels": int(mask.sum()), "rows": rows}
        old = json.loads(a.json.read_text()) if a.json.exists() else {}
        old[f"sigma_t={a.sigma_t:g}"] = record
        write_json(a.json, old)


if __name__ == "__main__":
    main()
