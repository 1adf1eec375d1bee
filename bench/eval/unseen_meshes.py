"""Object-mean radiance of the project's methods against an independent
volumetric reference, Mitsuba 3's volpath (issue 34's bar, issue 36).

    out/mitsuba-venv/bin/python bench/eval/unseen_meshes.py --meshes $MESHES/eval \\
        [--objects sphere rocker-arm spot] [--methods volpath learned auto] \\
        [--scenes sphere tiny] [--reference-spp 4096] [--spp 2048]

Runs under a Python that has the `mitsuba` package (a bench-only venv:
`python3 -m venv out/mitsuba-venv && out/mitsuba-venv/bin/pip install mitsuba`);
the project's `render` is `target/release/render` (or $CARGO_TARGET_DIR).

Per object, one scene is described once (`bench/mitsuba_scene.py`) and
written as glTF (out/eval/unseen/<object>/scene.gltf); `render` renders that
file and Mitsuba renders what `read_gltf` makes of it. The scene: the object
normalised to a largest extent of 1, resting on a grey (0.5) diffuse floor,
under a 2 x 2 emissive panel (radiance 4) up and to one side, in a constant
environment (0.3); one homogeneous medium (--sigma-t, --albedo per channel,
--g, --eta) inside a smooth dielectric boundary. `sphere` is a procedural
icosphere of diameter 1, the check that both volumetric path tracers agree;
`rocker-arm` and `spot` are $MESHES/eval/<name>.obj, meshes the model never
saw (skipped without --meshes). `--scenes NAME...` adds the project's own
scenes/NAME.gltf as they are (the converter's check).

Mitsuba renders the scene --mitsuba-scale (100) times larger, with sigma_t as
many times smaller: the same image, but at unit scale its float32 ray offsets
lose 0.6-0.9% of the light of a medium 100 mean free paths across
(bench/experiments/sphere_walk.py). Each renderer renders in chunks of --chunk
spp with different seeds, cached (out/eval/unseen/<object>/mitsuba-x<scale>-<i>.exr,
<method>-<i>.exr), so the command
resumes and raising --reference-spp or --spp adds chunks. The object mask is
the pixels that the object covers whole (a Mitsuba coverage render). Per
method and channel: the object-mean radiance relative to Mitsuba's, with one
standard error of the ratio from the chunks' spread. Writes
bench/results/unseen_meshes.{json,md} and unseen_meshes.png (per row:
Mitsuba, then each method, in --methods order).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root
from bench import mitsuba_scene as ms  # noqa: E402
from bench.common import ROOT, machine, write_json, write_text  # noqa: E402

UNSEEN = ("rocker-arm", "spot")
# Where the camera looks from (toward the object's centre), per object.
VIEWS = {"sphere": (0.0, 0.5, 1.0), "rocker-arm": (1.0, 0.35, 0.3), "spot": (1.0, 0.5, 0.7)}
OBJECT = "object"  # the SSS mesh's name in the written scenes (node/mesh: "object/object")


def log(message: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {message}", flush=True)


# --- the scenes ---------------------------------------------------------------


def quad(center, size: float, normal_up: bool) -> tuple[np.ndarray, np.ndarray]:
    """A horizontal square, wound so that its normal points up or down."""
    cx, cy, cz = center
    h = size / 2
    p = np.array([[cx - h, cy, cz - h], [cx + h, cy, cz - h], [cx + h, cy, cz + h], [cx - h, cy, cz + h]])
    i = np.array([[0, 2, 1], [0, 3, 2]])
    if (np.cross(p[2] - p[0], p[1] - p[0])[1] > 0) != normal_up:
        i = i[:, ::-1]
    return p, i


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """A unit icosphere, wound outward."""
    t = (1 + 5**0.5) / 2
    v = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
         [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]]  # fmt: skip
    f = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]  # fmt: skip
    verts = [np.array(x, float) / np.linalg.norm(x) for x in v]
    for _ in range(subdivisions):
        cache: dict = {}

        def middle(a: int, b: int) -> int:
            key = (min(a, b), max(a, b))
            if key not in cache:
                m = verts[a] + verts[b]
                verts.append(m / np.linalg.norm(m))
                cache[key] = len(verts) - 1
            return cache[key]

        f = [
            tri
            for a, b, c in f
            for tri in ([a, middle(a, b), middle(c, a)], [b, middle(b, c), middle(a, b)],
                        [c, middle(c, a), middle(b, c)], [middle(a, b), middle(b, c), middle(c, a)])
        ]  # fmt: skip
    return np.array(verts), np.array(f, np.int64)


def object_scene(positions: np.ndarray, indices: np.ndarray, medium: ms.Medium, view) -> ms.Scene:
    """The bench scene around an object (see the module doc)."""
    if ms.enclosed_volume(positions, indices) < 0:
        indices = indices[:, ::-1]
    lo, hi = positions.min(0), positions.max(0)
    p = (positions - [(lo[0] + hi[0]) / 2, lo[1], (lo[2] + hi[2]) / 2]) / (hi - lo).max()
    height = p[:, 1].max()
    floor = quad((0.0, -0.002, 0.0), 8.0, True)
    panel = quad((-0.6, 2.0, 0.6), 2.0, False)
    v = np.array(view, float) / np.linalg.norm(view)
    target = np.array([0.0, height / 2, 0.0])
    camera = ms.Camera(origin=tuple(target + 2.6 * v), forward=tuple(-v), up=(0.0, 1.0, 0.0), yfov=math.radians(30))
    return ms.Scene(
        meshes=[
            ms.Mesh(OBJECT, p, indices, ms.Material("medium", "subsurface", medium=medium)),
            ms.Mesh("floor", *floor, ms.Material("floor", "diffuse", albedo=(0.5, 0.5, 0.5))),
            ms.Mesh("light", *panel, ms.Material("light", "diffuse", albedo=(0, 0, 0), emission=(4.0, 4.0, 4.0))),
        ],
        camera=camera,
        environment=(0.3, 0.3, 0.3),
    )


# --- rendering ----------------------------------------------------------------


def mitsuba_chunks(scene: ms.Scene, folder: Path, a, count: int) -> list[tuple[np.ndarray, dict]]:
    import mitsuba as mi

    loaded = None
    out = []
    for i in range(count):
        path = folder / f"mitsuba-x{a.mitsuba_scale:g}-{i}.exr"
        meta_path = path.with_suffix(".json")
        if not (path.exists() and meta_path.exists()):
            if loaded is None:
                loaded = mi.load_dict(ms.mitsuba_dict(scene, folder / "mitsuba", *a.res, scale=a.mitsuba_scale))
            start, cpu = time.time(), time.process_time()
            image = np.array(mi.render(loaded, spp=a.chunk, seed=i + 1), dtype=np.float64)
            seconds, cpu = time.time() - start, time.process_time() - cpu
            ms.write_exr(path, image)
            meta = {"spp": a.chunk, "seed": i + 1, "variant": a.variant_set, "scale": a.mitsuba_scale,
                    "seconds": seconds, "cpu_seconds": cpu}  # fmt: skip
            write_json(meta_path, meta)
            log(f"{folder.name}: mitsuba chunk {i + 1}/{count} ({a.chunk} spp) {seconds:.1f} s, {cpu:.1f} s CPU")
        out.append((ms.read_exr(path), json.loads(meta_path.read_text())))
    return out


def mask_of(scene: ms.Scene, names: list[str], folder: Path, a) -> np.ndarray:
    """Pixels that the named meshes cover whole (a 256-spp Mitsuba coverage render)."""
    import mitsuba as mi

    path = folder / "coverage.exr"
    if not path.exists():
        d = ms.mitsuba_dict(scene, folder / "mitsuba", *a.res, mask=names)
        ms.write_exr(path, np.array(mi.render(mi.load_dict(d), spp=256, seed=0), dtype=np.float64))
    coverage = ms.read_exr(path)[..., 0]
    return coverage >= 1.0 - 1e-6


def project_chunks(gltf: Path, method: str, folder: Path, a, count: int) -> list[tuple[np.ndarray, dict]]:
    out = []
    for i in range(count):
        path = folder / f"{method}-{i}.exr"
        stats_path = path.with_suffix(".json")
        if not (path.exists() and stats_path.exists()):
            command = [
                str(a.render), str(gltf), "--sss", method, "--backend", a.backend, "--model", str(a.model),
                "--spp", str(a.chunk), "--seed", str(1000 * (i + 1)), "--res", *map(str, a.res),
                "--threads", str(a.threads), "--json", "--out", str(path),
            ]  # fmt: skip
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            if result.returncode != 0:
                sys.exit(f"{' '.join(command)} failed:\n{result.stderr}")
            stats = json.loads(result.stdout.strip().splitlines()[-1])
            stats["command"] = " ".join(command)
            stats["render_sha256"] = a.render_sha
            stats["cpu_seconds"] = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
            write_json(stats_path, stats)
            log(
                f"{folder.name}: {method} chunk {i + 1}/{count} ({a.chunk} spp) "
                f"{stats['seconds']:.1f} s, {stats['cpu_seconds']:.1f} s CPU"
            )
        out.append((ms.read_exr(path), json.loads(stats_path.read_text())))
    return out


def means(chunks: list[tuple[np.ndarray, dict]], mask: np.ndarray) -> dict:
    """Object and image means per channel over the chunks, with standard errors from their spread."""
    obj = np.array([image[mask].mean(axis=0) for image, _ in chunks])
    img = np.array([image.mean(axis=(0, 1)) for image, _ in chunks])
    k = len(chunks)

    def summary(x: np.ndarray) -> dict:
        return {"mean": x.mean(axis=0).tolist(), "se": (x.std(axis=0, ddof=1) / math.sqrt(k)).tolist()}

    return {"chunks": k, "object": summary(obj), "image": summary(img)}


def relative(m: dict, ref: dict) -> dict:
    """m / ref - 1 per channel, with one standard error (independent errors)."""
    mm, ms_, rm, rs = (np.array(x) for x in (m["mean"], m["se"], ref["mean"], ref["se"]))
    ratio = mm / rm
    return {"rel": (ratio - 1).tolist(), "se": (ratio * np.hypot(ms_ / mm, rs / rm)).tolist()}


def supported_methods(render: Path) -> list[str]:
    """The --sss values that the binary lists."""
    text = subprocess.run([str(render), "--help"], capture_output=True, text=True).stdout
    line = next((ln for ln in text.splitlines() if ln.strip().startswith("--sss")), "")
    if "possible values:" not in line:
        return []
    return [v.strip(" ]") for v in line.split("possible values:")[1].split(",")]


# --- the report -----------------------------------------------------------------


def fingerprint(gltf: Path, a) -> str:
    h = hashlib.sha256(gltf.read_bytes())
    h.update(gltf.with_suffix(".bin").read_bytes() if gltf.with_suffix(".bin").exists() else b"")
    h.update(json.dumps([a.res, a.chunk]).encode())
    return h.hexdigest()[:16]


def check_cache(folder: Path, key: str) -> None:
    """Refuses a cache folder made for another scene, resolution or chunk size."""
    path = folder / "settings.json"
    if path.exists():
        old = json.loads(path.read_text()).get("key")
        if old != key:
            sys.exit(
                f"{folder}: cached renders are of another scene, resolution or chunk size "
                f"(key {old}, now {key}); remove the folder or give another --out"
            )
    else:
        write_json(path, {"key": key})


def evaluate(name: str, kind: str, gltf: Path, scene: ms.Scene, sss_meshes: list[str], folder: Path, a) -> dict:
    check_cache(folder, fingerprint(gltf, a))
    mask = mask_of(scene, sss_meshes, folder, a)
    if mask.sum() < 16:
        sys.exit(f"{name}: the object covers {mask.sum()} whole pixels; the view misses it")
    ref_chunks = mitsuba_chunks(scene, folder, a, max(2, a.reference_spp // a.chunk))
    reference = means(ref_chunks, mask)
    reference["spp"] = reference["chunks"] * a.chunk
    reference["seconds"] = sum(m["seconds"] for _, m in ref_chunks)
    reference["cpu_seconds"] = sum(m.get("cpu_seconds", 0.0) for _, m in ref_chunks)
    reference["variant"] = sorted({m["variant"] for _, m in ref_chunks})
    images = {"mitsuba": np.mean([x for x, _ in ref_chunks], axis=0)}
    methods = {}
    for method in a.methods:
        chunks = project_chunks(gltf, method, folder, a, max(2, a.spp // a.chunk))
        m = means(chunks, mask)
        m["spp"] = m["chunks"] * a.chunk
        m["seconds"] = sum(s["seconds"] + s.get("setup_seconds", 0.0) for _, s in chunks)
        m["cpu_seconds"] = sum(s.get("cpu_seconds", 0.0) for _, s in chunks)
        m["render_sha256"] = sorted({s.get("render_sha256", "?") for _, s in chunks})
        m["object_rel"] = relative(m["object"], reference["object"])
        m["image_rel"] = relative(m["image"], reference["image"])
        m["projection_misses"] = sum(s.get("projection_misses", 0) for _, s in chunks)
        m["bssrdf_queries"] = sum(s.get("bssrdf_queries", 0) for _, s in chunks)
        m["command"] = chunks[0][1].get("command")
        methods[method] = m
        images[method] = np.mean([x for x, _ in chunks], axis=0)
    ms.write_png(folder / "montage.png", np.concatenate(list(images.values()), axis=1))
    return {
        "kind": kind,
        "scene": str(gltf.relative_to(ROOT) if gltf.is_relative_to(ROOT) else gltf),
        "mask_pixels": int(mask.sum()),
        "reference": reference,
        "methods": methods,
        "images": images,
        "mask": mask,
    }


def pct(x: float, se: float) -> str:
    return f"{100 * x:+.2f}% +- {100 * se:.2f}"


def markdown(results: dict, a) -> str:
    rows = [
        "| object | kind | method | spp | R | G | B | all channels within 2% |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results["cases"].items():
        ref = r["reference"]["object"]
        rows.append(
            f"| {name} | {r['kind']} | Mitsuba volpath (object mean) | {r['reference']['spp']} | "
            + " | ".join(f"{m:.4f} +- {s:.4f}" for m, s in zip(ref["mean"], ref["se"]))
            + " | |"
        )
        for method, m in r["methods"].items():
            rel = m["object_rel"]
            ok = all(abs(x) <= 0.02 for x in rel["rel"])
            rows.append(
                f"| {name} | {r['kind']} | {method} | {m['spp']} | "
                + " | ".join(pct(x, s) for x, s in zip(rel["rel"], rel["se"]))
                + f" | {'yes' if ok else '**no**'} |"
            )
    image_rows = ["| object | method | R | G | B |", "|---|---|---|---|---|"]
    for name, r in results["cases"].items():
        for method, m in r["methods"].items():
            rel = m["image_rel"]
            image_rows.append(
                f"| {name} | {method} | " + " | ".join(pct(x, s) for x, s in zip(rel["rel"], rel["se"])) + " |"
            )
    s = results["settings"]
    return "\n".join(
        [
            "# Object-mean radiance against Mitsuba 3 volpath",
            "",
            f"Written by `{results['command']}`.",
            "",
            f"{s['res'][0]}x{s['res'][1]} pixels, chunks of {s['chunk']} spp; medium sigma_t {s['sigma_t']} "
            f"(per unit of the object's largest extent), albedo {s['albedo']}, g {s['g']}, eta {s['eta']}; "
            f"Mitsuba {s['mitsuba']} ({', '.join(s['variants'])}, the scene {s['mitsuba_scale']:g} times larger "
            f"and sigma_t as many times smaller); {s['machine']}.",
            "",
            "Object mean (the pixels the object covers whole), relative to Mitsuba's, +- one standard error:",
            "",
            *rows,
            "",
            "Whole-image mean relative to Mitsuba's (floor, light and object together):",
            "",
            *image_rows,
            "",
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--meshes", type=Path, help="folder with rocker-arm.obj and spot.obj ($MESHES/eval)")
    parser.add_argument("--objects", nargs="*", default=["sphere", *UNSEEN])
    parser.add_argument("--scenes", nargs="*", default=[], help="project scenes (scenes/NAME.gltf) to add as they are")
    parser.add_argument("--methods", nargs="+", help="--sss values (default: volpath, learned, and auto if listed)")
    parser.add_argument("--reference-spp", type=int, default=4096)
    parser.add_argument("--spp", type=int, default=2048, help="spp of each project method")
    parser.add_argument("--chunk", type=int, default=256, help="spp per seeded chunk (both renderers)")
    parser.add_argument("--res", type=int, nargs=2, default=[128, 96])
    parser.add_argument("--sigma-t", type=float, default=100.0)
    parser.add_argument("--albedo", type=float, nargs=3, default=[0.99, 0.95, 0.9])
    parser.add_argument("--g", type=float, default=0.3)
    parser.add_argument("--eta", type=float, default=1.33)
    parser.add_argument(
        "--variant", default="auto", help="Mitsuba variant; auto: llvm_ad_rgb if LLVM loads, else scalar_rgb"
    )
    parser.add_argument(
        "--mitsuba-scale", type=float, default=100.0,
        help="Mitsuba renders the scene this many times larger (sigma_t as many times smaller): its float32 "
        "ray offsets lose light in dense media at unit scale",
    )  # fmt: skip
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--backend", default="native", help="inference backend of learned (and auto)")
    parser.add_argument("--model", type=Path, default=ROOT / "models")
    parser.add_argument("--render", type=Path, help="the project's render binary (default: target/release/render)")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "eval" / "unseen")
    parser.add_argument("--results", type=Path, default=ROOT / "bench" / "results", help="where the json/md/png go")
    parser.add_argument("--name", default="unseen_meshes", help="file name of the results")
    a = parser.parse_args()

    try:
        a.variant_set = ms.set_variant(a.variant, threads=a.threads)
    except ImportError:
        sys.exit(
            "no `mitsuba` package: run under a bench venv that has it, e.g.\n"
            "  python3 -m venv out/mitsuba-venv && out/mitsuba-venv/bin/pip install mitsuba\n"
            "  out/mitsuba-venv/bin/python bench/eval/unseen_meshes.py ..."
        )
    import mitsuba as mi

    a.render = a.render or Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "render"
    if not a.render.exists():
        sys.exit(f"{a.render}: no render binary (cargo build --release)")
    a.render_sha = hashlib.sha256(a.render.read_bytes()).hexdigest()[:16]
    listed = supported_methods(a.render)
    if a.methods is None:
        a.methods = ["volpath", "learned"] + (["auto"] if "auto" in listed else [])
    for m in a.methods:
        if m not in listed:
            sys.exit(f"--methods {m}: {a.render} knows {listed}")
    log(f"Mitsuba {mi.__version__} {a.variant_set}, {a.threads} threads; methods {a.methods}")

    medium = ms.Medium((a.sigma_t,) * 3, tuple(a.albedo), a.g, a.eta)
    cases = {}
    for name in a.objects:
        if name == "sphere":
            positions, indices = icosphere(4)
            kind = "check (icosphere)"
        elif name in UNSEEN:
            if a.meshes is None or not (a.meshes / f"{name}.obj").exists():
                log(f"{name}: skipped (no {name}.obj: give --meshes $MESHES/eval)")
                continue
            positions, indices = ms.read_obj(a.meshes / f"{name}.obj")
            kind = "unseen mesh"
        else:
            sys.exit(f"--objects {name}: expected sphere, rocker-arm or spot")
        folder = a.out / name
        gltf = folder / "scene.gltf"
        ms.write_gltf(object_scene(positions, indices, medium, VIEWS[name]), gltf)
        scene = ms.read_gltf(gltf)
        log(f"{name}: {len(indices)} triangles, {gltf}")
        cases[name] = evaluate(name, kind, gltf, scene, [f"{OBJECT}/{OBJECT}"], folder, a)
    for name in a.scenes:
        gltf = ROOT / "scenes" / f"{name}.gltf"
        scene = ms.read_gltf(gltf)
        sss = [m.name for m in scene.meshes if m.material.kind == "subsurface"]
        folder = a.out / f"scene-{name}"
        cases[f"scene {name}"] = evaluate(f"scene {name}", "project scene", gltf, scene, sss, folder, a)

    if not cases:
        log("nothing rendered")
        return
    montage = []
    for r in cases.values():
        images = r.pop("images")
        row = [images[k] for k in ["mitsuba", *a.methods]]
        r.pop("mask")
        montage.append(np.concatenate(row, axis=1))
    width = max(x.shape[1] for x in montage)
    montage = [np.pad(x, ((0, 0), (0, width - x.shape[1]), (0, 0))) for x in montage]
    results = {
        "command": "bench/eval/unseen_meshes.py " + " ".join(sys.argv[1:]),
        "settings": {
            "res": a.res,
            "chunk": a.chunk,
            "sigma_t": a.sigma_t,
            "albedo": a.albedo,
            "g": a.g,
            "eta": a.eta,
            "methods": a.methods,
            "backend": a.backend,
            "mitsuba": mi.__version__,
            "mitsuba_scale": a.mitsuba_scale,
            "variants": sorted({v for r in cases.values() for v in r["reference"]["variant"]}),
            "machine": machine(),
        },
        "cases": cases,
    }
    a.results.mkdir(parents=True, exist_ok=True)
    write_json(a.results / f"{a.name}.json", results)
    write_text(a.results / f"{a.name}.md", markdown(results, a))
    ms.write_png(a.results / f"{a.name}.png", np.concatenate(montage, axis=0))
    print(markdown(results, a))


if __name__ == "__main__":
    main()
