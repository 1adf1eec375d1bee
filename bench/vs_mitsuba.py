"""This project's renderer against Mitsuba 3's volpath on the evaluation
scenes: time to equal error and samples/s at equal spp, in one run (issue 36).

    out/mitsuba-venv/bin/python bench/vs_mitsuba.py [--scenes default soap taper matrix torus] \\
        [--budgets 1 2 4 8 16] [--methods auto learned volpath] [--reference-spp 512] [--references-only]

Runs under a Python that has `mitsuba` and `matplotlib` (a bench-only venv:
`python3 -m venv out/mitsuba-venv && out/mitsuba-venv/bin/pip install mitsuba==3.9.1 matplotlib==3.11.2`);
the project's `render` is target/release/render (or $CARGO_TARGET_DIR, or --render).

Per scene (scenes/NAME.gltf; `torus` is written here: a tilted torus of
albedo 0.999, g 0.5 and sigma_t 100 across its unit extent, the moderate
density at which the walk is short enough to compete):
1. `bench/mitsuba_scene.py` turns the glTF into a Mitsuba scene with the same
   geometry, media, lights and camera, rendered --mitsuba-scale (100) times
   larger with sigma_t as many times smaller (the same image; Mitsuba's
   float32 ray offsets lose light in dense media at unit scale).
2. The reference: Mitsuba volpath at --reference-spp, in seeded chunks of 256
   spp cached under out/vs_mitsuba/NAME/ (reruns resume; raising the count adds
   chunks). Its own noise, from the chunks' spread, is subtracted from every
   error below.
3. The ladders, budgets in the outer loop so that machine noise falls on all
   alike: each project method with `--time-budget B`, and Mitsuba at the spp
   that its measured rate fits into B (each spp rendered once untimed first,
   so that its kernels are compiled and cached; the compile time is Mitsuba's
   set-up). Nothing but the references is cached: every run times both
   renderers side by side.
4. Samples/s at equal spp (--equal-spp): each project method and Mitsuba.

Mitsuba runs twice: as it ships (`mitsuba`: Russian roulette from depth 5,
where its depth counts medium events, so that long walks in bright media come
back rarely and heavily weighted) and with the roulette off
(`mitsuba-no-rr`), which is what a user would tune it to for such media. The
reference is the latter; the target error is the better one's.

relMSE is mean((x - r)^2 / (r^2 + 0.01)) over pixels and channels, as in
bench/eval/error_time.py. "Time to Mitsuba's error" interpolates each ladder
(log-log) to Mitsuba's error at its largest budget; set-up (descriptor
work, model load; Mitsuba's scene load and kernel compile) is reported apart.
Writes bench/results/vs_mitsuba.{json,md,png}.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the repository root
from bench import mitsuba_scene as ms  # noqa: E402
from bench.common import ROOT, machine, save_figure, write_json, write_text  # noqa: E402
from bench.image_error import rel_mse, time_to_error  # noqa: E402

CHUNK = 256  # reference spp per seeded chunk
TORUS = "torus"
# Mitsuba's volpath as it ships (Russian roulette from depth 5, where depth
# counts medium events) and with the roulette off, the better choice for long
# walks in bright media (see mitsuba_scene.mitsuba_dict). The reference is the latter.
MITSUBA = {"mitsuba": 5, "mitsuba-no-rr": 2**30}
REFERENCE = "mitsuba-no-rr"


def log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def torus_scene() -> ms.Scene:
    """A torus (radii 1 and 0.35, tilted 35 degrees about x) on the unseen-mesh
    bench's floor, panel light and environment: albedo 0.999, g 0.5, eta 1.33,
    sigma_t 100 over the unit extent."""
    from bench.eval.unseen_meshes import object_scene

    major, minor, nu, nv = 1.0, 0.35, 96, 48
    u, v = np.meshgrid(np.arange(nu) * 2 * math.pi / nu, np.arange(nv) * 2 * math.pi / nv, indexing="ij")
    ring = major + minor * np.cos(v)
    p = np.stack([ring * np.cos(u), minor * np.sin(v), ring * np.sin(u)], axis=-1).reshape(-1, 3)
    tilt = math.radians(35)
    rot = np.array([[1, 0, 0], [0, math.cos(tilt), -math.sin(tilt)], [0, math.sin(tilt), math.cos(tilt)]])
    p = p @ rot.T
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    medium = ms.Medium((100.0,) * 3, (0.999,) * 3, 0.5, 1.33)
    return object_scene(p, faces.astype(np.int64), medium, (0.0, 0.6, 1.0))


def scene_file(name: str, folder: Path) -> Path:
    if name == TORUS:
        path = folder / "torus.gltf"
        ms.write_gltf(torus_scene(), path)
        return path
    path = ROOT / "scenes" / f"{name}.gltf"
    if not path.exists():
        sys.exit(f"--scenes {name}: no {path}")
    return path


class Mitsuba:
    """One scene loaded in Mitsuba, with its load and compile times."""

    def __init__(self, gltf: Path, folder: Path, rr_depth: int, a):
        import mitsuba as mi

        start = time.time()
        d = ms.mitsuba_dict(ms.read_gltf(gltf), folder / "mitsuba", *a.res, scale=a.mitsuba_scale, rr_depth=rr_depth)
        self.scene = mi.load_dict(d)
        self.load_seconds = time.time() - start
        self.compiled: dict[int, float] = {}

    def render(self, spp: int, seed: int) -> tuple[np.ndarray, float]:
        import mitsuba as mi

        if spp not in self.compiled:  # compile (and cache) this spp's kernels, untimed
            start = time.time()
            np.array(mi.render(self.scene, spp=spp, seed=10_000 + spp))
            self.compiled[spp] = time.time() - start
        start = time.time()
        image = np.array(mi.render(self.scene, spp=spp, seed=seed), dtype=np.float64)
        return image, time.time() - start


def reference(mitsuba: Mitsuba, folder: Path, chunks: int, a) -> tuple[np.ndarray, float, dict]:
    """The Mitsuba reference: the mean of `chunks` seeded chunks (cached), its
    noise as relMSE (the variance of the mean, from their spread) and its record."""
    images, seconds = [], 0.0
    for i in range(chunks):
        path = folder / f"reference-{REFERENCE}-x{a.mitsuba_scale:g}-{i}.exr"
        meta = path.with_suffix(".json")
        if not (path.exists() and meta.exists()):
            image, t = mitsuba.render(CHUNK, seed=1000 * (i + 1))
            ms.write_exr(path, image)
            write_json(meta, {"spp": CHUNK, "seed": 1000 * (i + 1), "seconds": t, "variant": a.variant_set})
            log(f"{folder.name}: reference chunk {i + 1}/{chunks} {t:.1f} s")
        images.append(ms.read_exr(path))
        seconds += json.loads(meta.read_text())["seconds"]
    stack = np.stack(images)
    mean = stack.mean(axis=0)
    noise = float(np.mean(stack.var(axis=0, ddof=1) / chunks / (mean**2 + 1e-2)))
    return mean, noise, {"spp": chunks * CHUNK, "seconds": seconds, "rel_mse_noise": noise, "variant": a.variant_set}


def project_render(a, gltf: Path, out: Path, args: list[str]) -> tuple[np.ndarray, dict]:
    command = [str(a.render), str(gltf), *args, "--res", *map(str, a.res), "--json", "--out", str(out)]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"{' '.join(command)} failed:\n{result.stderr}")
    stats = json.loads(result.stdout.strip().splitlines()[-1])
    return ms.read_exr(out), stats


def evaluate(name: str, a) -> dict:
    folder = a.out / name
    folder.mkdir(parents=True, exist_ok=True)
    gltf = scene_file(name, folder)
    mitsuba = {k: Mitsuba(gltf, folder, rr, a) for k, rr in MITSUBA.items()}
    ref, noise, ref_record = reference(mitsuba[REFERENCE], folder, max(2, a.reference_spp // CHUNK), a)
    ms.write_png(folder / "reference.png", ref)
    if a.references_only:
        return {"scene": name, "reference": ref_record}

    # Mitsuba's rates at a small spp, to size its ladders.
    rate = {}
    for k, m in mitsuba.items():
        _, t = m.render(4, seed=1)
        rate[k] = 4 / max(t, 1e-3)  # spp per second
    scratch = folder / "scratch"
    scratch.mkdir(exist_ok=True)
    runs = []
    for budget in a.budgets:
        for k, m in mitsuba.items():
            spp = max(1, round(budget * rate[k]))
            image, seconds = m.render(spp, seed=7)
            runs.append({"method": k, "budget": budget, "spp": spp, "seconds": seconds,
                         "setup_seconds": m.load_seconds + m.compiled[spp], "rel_mse": rel_mse(image, ref)})  # fmt: skip
            if budget == a.map_budget:
                ms.write_png(folder / f"{k}.png", image)
        for method in a.methods:
            image, stats = project_render(a, gltf, scratch / f"{method}.exr",
                                          ["--sss", method, "--backend", "native", "--time-budget", str(budget), "--seed", "7"])  # fmt: skip
            runs.append({"method": method, "budget": budget, "spp": stats["spp"], "seconds": stats["seconds"],
                         "setup_seconds": stats["setup_seconds"], "rel_mse": rel_mse(image, ref)})  # fmt: skip
            if budget == a.map_budget:
                ms.write_png(folder / f"{method}.png", image)
        log(f"{name}: {budget:g} s budget: " + ", ".join(f"{r['method']} {r['spp']} spp" for r in runs if r["budget"] == budget))
    for r in runs:
        r["rel_mse_corrected"] = r["rel_mse"] - noise

    # Samples/s at equal spp, back to back.
    pixels = a.res[0] * a.res[1]
    equal = {}
    for k, m in mitsuba.items():
        _, seconds = m.render(a.equal_spp, seed=3)
        equal[k] = {"seconds": seconds, "samples_per_second": pixels * a.equal_spp / seconds}
    for method in a.methods:
        _, stats = project_render(a, gltf, scratch / f"{method}-equal.exr", ["--sss", method, "--backend", "native", "--spp", str(a.equal_spp), "--seed", "3"])
        equal[method] = {"seconds": stats["seconds"], "setup_seconds": stats["setup_seconds"],
                         "samples_per_second": pixels * a.equal_spp / stats["seconds"]}  # fmt: skip

    # The target: the better Mitsuba's error at the largest budget.
    top = min((r for r in runs if r["method"] in MITSUBA and r["budget"] == max(a.budgets)),
              key=lambda r: r["rel_mse_corrected"])  # fmt: skip
    target = top["rel_mse_corrected"]
    reach = {}
    for method in [*MITSUBA, *a.methods]:
        rows = [r for r in runs if r["method"] == method]
        t = time_to_error(rows, target)
        setup = float(np.median([r["setup_seconds"] for r in rows]))
        reach[method] = {"seconds": t, "setup_seconds": setup,
                         "speed_up": None if t is None else top["seconds"] / t,
                         "speed_up_with_setup": None if t is None else (top["seconds"] + top["setup_seconds"]) / (t + setup)}  # fmt: skip
    return {"scene": name, "reference": ref_record, "target_method": top["method"], "target": target,
            "target_seconds": top["seconds"], "runs": runs, "equal_spp": equal, "reach": reach,
            "mitsuba_setup": {k: {"load_seconds": m.load_seconds, "compile_seconds": m.compiled} for k, m in mitsuba.items()}}  # fmt: skip


def markdown(results: list[dict], a) -> str:
    methods = [*MITSUBA, *a.methods]
    out = [
        f"{a.res[0]}x{a.res[1]}; Mitsuba {a.mitsuba_version} {a.variant_set}, {a.threads} threads, at "
        f"{a.mitsuba_scale:g}x scale; references: Mitsuba volpath without roulette, "
        f"{results[0]['reference']['spp']} spp; {machine()}. `mitsuba` is its volpath as it ships "
        "(roulette from depth 5), `mitsuba-no-rr` with the roulette off.\n",
        f"Time to reach the better Mitsuba's error at its {max(a.budgets):g} s budget (render time; the "
        "speed-up against that Mitsuba's time, then with each renderer's set-up added):\n",
        "| scene | target | " + " | ".join(methods) + " |",
        "|---|---|" + "---|" * len(methods),
    ]
    for s in results:
        cells = []
        for m in methods:
            r = s["reach"][m]
            cells.append("not reached" if r["seconds"] is None else
                         f"{r['seconds']:.2f} s ({r['speed_up']:.1f}x; {r['speed_up_with_setup']:.1f}x)")  # fmt: skip
        out.append(f"| {s['scene']} | {s['target_method']} {s['target']:.2e} | " + " | ".join(cells) + " |")
    out.append(f"\nSamples/s at {a.equal_spp} spp, back to back (in brackets: relative to `mitsuba`, then to `mitsuba-no-rr`):\n")
    out.append("| scene | " + " | ".join(methods) + " |")
    out.append("|---|" + "---|" * len(methods))
    for s in results:
        eq = s["equal_spp"]
        base = [eq[k]["samples_per_second"] for k in MITSUBA]
        out.append(f"| {s['scene']} | " + " | ".join(
            f"{eq[m]['samples_per_second']:,.0f} (" + "; ".join(f"{eq[m]['samples_per_second'] / b:.2f}x" for b in base) + ")"
            for m in methods) + " |")  # fmt: skip
    out.append("\nrelMSE per budget (reference noise subtracted):\n")
    out.append("| scene | method | " + " | ".join(f"{b:g} s" for b in a.budgets) + " | set-up s |")
    out.append("|---|---|" + "---|" * (len(a.budgets) + 1))
    for s in results:
        for m in methods:
            rows = {r["budget"]: r for r in s["runs"] if r["method"] == m}
            cells = " | ".join(f"{rows[b]['rel_mse_corrected']:.2e}" for b in a.budgets)
            out.append(f"| {s['scene']} | {m} | {cells} | {s['reach'][m]['setup_seconds']:.2f} |")
    return "\n".join(out) + "\n"


def plot(results: list[dict], path: Path, methods: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(3.8 * len(results), 3.4), squeeze=False)
    for ax, s in zip(axes[0], results):
        for m in [*MITSUBA, *methods]:
            rows = sorted((r for r in s["runs"] if r["method"] == m), key=lambda r: r["seconds"])
            style = {"mitsuba": ("k", "-"), "mitsuba-no-rr": ("k", "--")}.get(m, (None, "-"))
            ax.loglog([r["seconds"] for r in rows], [max(r["rel_mse_corrected"], 1e-6) for r in rows], marker="o",
                      ms=3, color=style[0], ls=style[1], label=m)  # fmt: skip
        ax.axhline(s["target"], color="grey", ls=":", lw=1)
        ax.set_title(s["scene"])
        ax.set_xlabel("render time (s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("relMSE vs Mitsuba reference")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", nargs="+", default=["default", "soap", "taper", "matrix", TORUS])
    parser.add_argument("--methods", nargs="+", default=["auto", "learned", "volpath"], help="--sss values")
    parser.add_argument("--budgets", type=float, nargs="+", default=[1, 2, 4, 8, 16])
    parser.add_argument("--map-budget", type=float, default=8)
    parser.add_argument("--res", type=int, nargs=2, default=[160, 120])
    parser.add_argument("--reference-spp", type=int, default=512)
    parser.add_argument("--equal-spp", type=int, default=16)
    parser.add_argument("--references-only", action="store_true", help="render (or resume) the references, then stop")
    parser.add_argument("--variant", default="auto", help="Mitsuba variant; auto: llvm_ad_rgb if LLVM loads, else scalar_rgb")
    parser.add_argument("--mitsuba-scale", type=float, default=100.0)
    parser.add_argument("--threads", type=int, default=os.cpu_count())
    parser.add_argument("--render", type=Path, help="the project's render binary")
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "vs_mitsuba")
    parser.add_argument("--json", type=Path, default=ROOT / "bench" / "results" / "vs_mitsuba.json")
    a = parser.parse_args()
    try:
        a.variant_set = ms.set_variant(a.variant, threads=a.threads)
    except ImportError:
        sys.exit("no `mitsuba` package: run under the bench venv (see this script's doc)")
    import mitsuba as mi

    a.mitsuba_version = mi.__version__
    a.render = a.render or Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "render"
    if not a.render.exists():
        sys.exit(f"{a.render}: no render binary (cargo build --release)")
    log(f"Mitsuba {mi.__version__} {a.variant_set}, {a.threads} threads; {a.render}; methods {a.methods}")
    results = [evaluate(name, a) for name in a.scenes]
    if a.references_only:
        return
    record = {"command": "bench/vs_mitsuba.py " + " ".join(sys.argv[1:]), "machine": machine(),
              "mitsuba": a.mitsuba_version, "variant": a.variant_set, "threads": a.threads, "res": a.res,
              "mitsuba_scale": a.mitsuba_scale, "scenes": results}  # fmt: skip
    write_json(a.json, record)
    write_text(a.json.with_suffix(".md"), markdown(results, a))
    plot(results, a.json.with_suffix(".png"), a.methods)
    print(markdown(results, a))


if __name__ == "__main__":
    main()
