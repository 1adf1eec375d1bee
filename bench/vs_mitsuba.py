"""This project's renderer against Mitsuba 3 on the evaluation scenes: time
to equal error and samples/s at equal spp, in one run (issue 36).

    out/mitsuba-venv/bin/python bench/vs_mitsuba.py [--scenes default soap taper matrix torus] \\
        [--budgets 1 2 4 8 16] [--methods auto learned volpath] [--references-only]

Runs under a Python that has `mitsuba` and `matplotlib` (a bench-only venv:
`python3 -m venv out/mitsuba-venv && out/mitsuba-venv/bin/pip install mitsuba==3.9.1 matplotlib==3.11.2`);
the project's `render` is target/release/render (or $CARGO_TARGET_DIR, or --render).

Per scene (scenes/NAME.gltf; `torus` is written here: a tilted torus of
albedo 0.999, g 0.5 and sigma_t 100 across its unit extent, a moderate
density at which the walk is short enough to compete):
1. `bench/mitsuba_scene.py` turns the glTF into a Mitsuba scene with the same
   geometry, media, lights and camera, rendered --mitsuba-scale (100) times
   larger with sigma_t as many times smaller (the same image; Mitsuba's
   float32 ray offsets lose light in dense media at unit scale).
2. The reference: this project's volpath at --reference-spp (1024), in
   seeded chunks of 256 spp cached under out/vs_mitsuba/NAME/, the same
   command and files as bench/eval/error_time.py's. Its noise, from the
   chunks' spread, is subtracted from every error. Mitsuba's own volpath
   (no roulette) at --mitsuba-reference-spp checks its mean: Mitsuba is the
   independent renderer, but on the chromatic scenes its volpath is about 20
   times noisier per sample than this project's, too noisy to judge errors by.
3. The ladders, budgets in the outer loop so that machine noise falls on all
   alike: each project method with `--time-budget B`, and each Mitsuba
   integrator as passes of about half a second's worth of spp up to B (one
   spp compiles once; a new seed compiles nothing; the compile is set-up).
   Nothing but the references is cached: every run times both renderers
   side by side.
4. Samples/s at equal spp (--equal-spp), Mitsuba's kernels compiled first.

Mitsuba runs three integrators: `mitsuba`, its volpath as it ships (Russian
roulette from depth 5, where depth counts medium events, so that long walks
in bright media come back rarely and heavily weighted); `mitsuba-no-rr`, the
same with the roulette off, what a user would tune it to for such media; and
`mitsuba-mis-no-rr`, volpathmis (spectral MIS, meant for chromatic media)
with the roulette off. The target error is the best one's at the largest budget.

relMSE is mean((x - r)^2 / (r^2 + 0.01)) over pixels and channels, as in
bench/eval/error_time.py. "Time to Mitsuba's error" interpolates each ladder
(log-log) to that target; set-up (descriptor work, model load, the clearance
grids; Mitsuba's scene load and kernel compiles) is reported apart.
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
from bench.image_error import reach_error, rel_mse  # noqa: E402

CHUNK = 256  # reference spp per seeded chunk
TORUS = "torus"
# Mitsuba's integrators: volpath as it ships (Russian roulette from depth 5,
# where depth counts medium events), with the roulette off (the better choice
# for long walks in bright media; see mitsuba_scene.mitsuba_dict), and
# volpathmis (spectral MIS, for chromatic media) with the roulette off.
MITSUBA = {"mitsuba": ("volpath", 5), "mitsuba-no-rr": ("volpath", 2**30), "mitsuba-mis-no-rr": ("volpathmis", 2**30)}
# Mitsuba's ladders render passes of about this many seconds' worth of spp:
# one spp per configuration compiles once, and a new seed compiles nothing.
PASS_SECONDS = 0.5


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
    """One scene loaded in Mitsuba (one integrator configuration), with its
    load time and the compile time of each spp it has rendered."""

    def __init__(self, gltf: Path, folder: Path, config: tuple[str, int], a):
        import mitsuba as mi

        integrator, rr_depth = config
        start = time.time()
        d = ms.mitsuba_dict(ms.read_gltf(gltf), folder / "mitsuba", *a.res, scale=a.mitsuba_scale, rr_depth=rr_depth)
        d["integrator"]["type"] = integrator
        self.scene = mi.load_dict(d)
        self.load_seconds = time.time() - start
        # Per spp rendered: the first call's time less the timed call's, its compile.
        self.compiled: dict[int, float] = {}
        self.pass_spp: int | None = None

    def render(self, spp: int, seed: int) -> tuple[np.ndarray, float]:
        """One render, timed; its kernels compiled (and cached) first, untimed.
        A new seed at the same spp compiles nothing."""
        import mitsuba as mi

        first = None
        if spp not in self.compiled:
            start = time.time()
            np.array(mi.render(self.scene, spp=spp, seed=10_000 + spp))
            first = time.time() - start
        start = time.time()
        image = np.array(mi.render(self.scene, spp=spp, seed=seed), dtype=np.float64)
        seconds = time.time() - start
        if first is not None:
            self.compiled[spp] = max(first - seconds, 0.0)
        return image, seconds

    def setup_seconds(self) -> float:
        """Scene load and the compile of the ladders' pass kernel."""
        return self.load_seconds + self.compiled.get(self.pass_spp, 0.0)

    def progressive(self, seconds: float, rate: float, seed: int) -> tuple[np.ndarray, float, int]:
        """The mean of passes of PASS_SECONDS' worth of spp until `seconds`'
        worth at `rate` spp/s: (image, time, spp)."""
        spp = max(1, round(rate * PASS_SECONDS))
        self.pass_spp = spp
        passes = max(1, round(seconds * rate / spp))
        images, total = [], 0.0
        for i in range(passes):
            image, t = self.render(spp, seed * 1000 + i)
            images.append(image)
            total += t
        return np.mean(images, axis=0), total, spp * passes


def chunk_stats(images: list[np.ndarray]) -> tuple[np.ndarray, float]:
    """The mean of independent chunks and its noise as relMSE (the variance of
    the mean, from their spread)."""
    stack = np.stack(images)
    mean = stack.mean(axis=0)
    return mean, float(np.mean(stack.var(axis=0, ddof=1) / len(images) / (mean**2 + 1e-2)))


def cached_chunks(folder: Path, stem: str, spp: int, what: str, render) -> tuple[list[np.ndarray], float]:
    """max(2, spp // CHUNK) chunks of CHUNK spp, chunk i seeded 1000 (i + 1)
    and cached as folder/<stem>-<i>.exr beside its .json: `render(path, seed)`
    writes the image and returns the record (with "seconds") to keep. The
    images, and the seconds they took."""
    images, seconds = [], 0.0
    chunks = max(2, spp // CHUNK)
    for i in range(chunks):
        path = folder / f"{stem}-{i}.exr"
        meta = path.with_suffix(".json")
        if not (path.exists() and meta.exists()):
            record = render(path, 1000 * (i + 1))
            write_json(meta, record)
            log(f"{folder.name}: {what} reference chunk {i + 1}/{chunks} {record['seconds']:.1f} s")
        images.append(ms.read_exr(path))
        seconds += json.loads(meta.read_text())["seconds"]
    return images, seconds


def project_reference(gltf: Path, folder: Path, a) -> tuple[np.ndarray, float, dict]:
    """This project's volpath at --reference-spp in chunks of 256 spp seeded
    1000 (i + 1), cached as folder/reference-<i>.exr: the same command and
    files as bench/eval/error_time.py's references."""

    def render(path: Path, seed: int) -> dict:
        return project_render(a, gltf, path, ["--sss", "volpath", "--spp", str(CHUNK), "--seed", str(seed)])[1]

    images, seconds = cached_chunks(folder, "reference", a.reference_spp, "volpath", render)
    mean, noise = chunk_stats(images)
    return mean, noise, {"renderer": "volpath (this project)", "spp": len(images) * CHUNK, "seconds": seconds, "rel_mse_noise": noise}


def mitsuba_reference(mitsuba: Mitsuba, folder: Path, a) -> tuple[np.ndarray, float, dict]:
    """Mitsuba's volpath without roulette at --mitsuba-reference-spp, in seeded
    chunks (cached): the independent check of the reference's mean."""

    def render(path: Path, seed: int) -> dict:
        image, t = mitsuba.render(CHUNK, seed=seed)
        ms.write_exr(path, image)
        return {"spp": CHUNK, "seed": seed, "seconds": t, "variant": a.variant_set}

    stem = f"reference-mitsuba-no-rr-x{a.mitsuba_scale:g}"
    images, seconds = cached_chunks(folder, stem, a.mitsuba_reference_spp, "Mitsuba", render)
    mean, noise = chunk_stats(images)
    return mean, noise, {"renderer": "Mitsuba volpath, no roulette", "spp": len(images) * CHUNK, "seconds": seconds,
                         "rel_mse_noise": noise, "variant": a.variant_set}  # fmt: skip


def project_render(a, gltf: Path, out: Path, args: list[str]) -> tuple[np.ndarray, dict]:
    command = [str(a.render), str(gltf), *args, "--res", *map(str, a.res), "--json", "--out", str(out)]
    result = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    if result.returncode != 0:
        sys.exit(f"{' '.join(command)} failed:\n{result.stderr}")
    stats = json.loads(result.stdout.strip().splitlines()[-1])
    stats["command"] = " ".join(command)
    return ms.read_exr(out), stats


def image_means(image: np.ndarray) -> list[float]:
    return [float(x) for x in image.mean(axis=(0, 1))]


def evaluate(name: str, a) -> dict:
    folder = a.out / name
    folder.mkdir(parents=True, exist_ok=True)
    gltf = scene_file(name, folder)
    mitsuba = {k: Mitsuba(gltf, folder, config, a) for k, config in MITSUBA.items()}
    ref, noise, ref_record = project_reference(gltf, folder, a)
    check, _, check_record = mitsuba_reference(mitsuba["mitsuba-no-rr"], folder, a)
    # Whole-image mean per channel of Mitsuba's reference over this project's.
    check_record["mean_ratio"] = [m / r for m, r in zip(image_means(check), image_means(ref))]
    ms.write_png(folder / "reference.png", ref)
    ms.write_png(folder / "reference-mitsuba.png", check)
    if a.references_only:
        return {"scene": name, "reference": ref_record, "mitsuba_reference": check_record}

    # Mitsuba's rates at a small spp, to size its passes.
    rate = {}
    for k, m in mitsuba.items():
        _, t = m.render(2, seed=1)
        rate[k] = 2 / max(t, 1e-3)  # spp per second
    scratch = folder / "scratch"
    scratch.mkdir(exist_ok=True)
    runs = []
    for budget in a.budgets:
        for k, m in mitsuba.items():
            image, seconds, spp = m.progressive(budget, rate[k], seed=int(budget * 10))
            setup = m.setup_seconds()
            runs.append({"method": k, "budget": budget, "spp": spp, "seconds": seconds, "setup_seconds": setup,
                         "rel_mse": rel_mse(image, ref)})  # fmt: skip
            if budget == a.map_budget:
                ms.write_png(folder / f"{k}.png", image)
        for method in a.methods:
            args = ["--sss", method, "--backend", "native", "--time-budget", str(budget), "--seed", "7"]
            image, stats = project_render(a, gltf, scratch / f"{method}.exr", args)
            runs.append({"method": method, "budget": budget, "spp": stats["spp"], "seconds": stats["seconds"],
                         "setup_seconds": stats["setup_seconds"], "rel_mse": rel_mse(image, ref)})  # fmt: skip
            if budget == a.map_budget:
                ms.write_png(folder / f"{method}.png", image)
        log(f"{name}: {budget:g} s budget: " + ", ".join(f"{r['method']} {r['spp']} spp" for r in runs if r["budget"] == budget))
    for r in runs:
        r["rel_mse_corrected"] = r["rel_mse"] - noise

    # Samples/s at equal spp, back to back (Mitsuba's kernels compiled first).
    pixels = a.res[0] * a.res[1]
    equal = {}
    for k, m in mitsuba.items():
        _, seconds = m.render(a.equal_spp, seed=3)
        equal[k] = {"seconds": seconds, "samples_per_second": pixels * a.equal_spp / seconds}
    for method in a.methods:
        args = ["--sss", method, "--backend", "native", "--spp", str(a.equal_spp), "--seed", "3"]
        _, stats = project_render(a, gltf, scratch / f"{method}-equal.exr", args)
        equal[method] = {"seconds": stats["seconds"], "setup_seconds": stats["setup_seconds"],
                         "samples_per_second": pixels * a.equal_spp / stats["seconds"],
                         "projection_share": stats.get("projection_seconds", 0.0) / stats["seconds"]}  # fmt: skip

    # The target: the best Mitsuba's error at the largest budget.
    top = min((r for r in runs if r["method"] in MITSUBA and r["budget"] == max(a.budgets)),
              key=lambda r: r["rel_mse_corrected"])  # fmt: skip
    # Noise subtraction can take an error to or below 0, where log-log
    # interpolation has no meaning: floor it.
    target = max(top["rel_mse_corrected"], 1e-6)
    reach = {}
    for method in [*MITSUBA, *a.methods]:
        rows = [r for r in runs if r["method"] == method]
        t, bound = reach_error(rows, target)
        setup = float(np.median([r["setup_seconds"] for r in rows]))
        reach[method] = {"seconds": t, "setup_seconds": setup, "bound": bound,
                         "speed_up": None if t is None else top["seconds"] / t,
                         "speed_up_with_setup": None if t is None else (top["seconds"] + top["setup_seconds"]) / (t + setup)}  # fmt: skip
    return {"scene": name, "reference": ref_record, "mitsuba_reference": check_record, "target_method": top["method"],
            "target": target, "target_seconds": top["seconds"], "runs": runs, "equal_spp": equal, "reach": reach,
            "mitsuba_setup": {k: {"load_seconds": m.load_seconds, "compile_seconds": m.compiled} for k, m in mitsuba.items()}}  # fmt: skip


def markdown(results: list[dict], a) -> str:
    methods = [*MITSUBA, *a.methods]
    out = [
        f"{a.res[0]}x{a.res[1]}; Mitsuba {a.mitsuba_version} {a.variant_set}, {a.threads} threads, at "
        f"{a.mitsuba_scale:g}x scale; reference: this project's volpath, {results[0]['reference']['spp']} spp; "
        f"{machine()}.\n",
        "Mitsuba's reference (volpath without roulette) against this project's, whole-image mean per channel, "
        "and the two references' own noise (relMSE of the mean):\n",
        "| scene | Mitsuba / project R | G | B | Mitsuba spp | Mitsuba noise | project noise |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in results:
        c, r = s["mitsuba_reference"], s["reference"]
        out.append(f"| {s['scene']} | " + " | ".join(f"{x:.4f}" for x in c["mean_ratio"])
                   + f" | {c['spp']} | {c['rel_mse_noise']:.2e} | {r['rel_mse_noise']:.2e} |")  # fmt: skip
    out += [
        f"\nTime to reach the best Mitsuba's error at its {max(a.budgets):g} s budget (render time; the "
        "speed-up against that Mitsuba's time, then with each renderer's set-up added; <= and >= where a "
        "method was below the target at its smallest budget already):\n",
        "| scene | target | " + " | ".join(methods) + " |",
        "|---|---|" + "---|" * len(methods),
    ]
    for s in results:
        cells = []
        for m in methods:
            r = s["reach"][m]
            le, ge = ("<= ", ">= ") if r.get("bound") else ("", "")
            cells.append("not reached" if r["seconds"] is None else
                         f"{le}{r['seconds']:.2f} s ({ge}{r['speed_up']:.1f}x; {ge}{r['speed_up_with_setup']:.1f}x)")  # fmt: skip
        out.append(f"| {s['scene']} | {s['target_method']} {s['target']:.2e} | " + " | ".join(cells) + " |")
    out.append(f"\nSamples/s at {a.equal_spp} spp, back to back (in brackets: relative to each Mitsuba integrator, in the order of the columns):\n")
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
            style = {"mitsuba": ("k", "-"), "mitsuba-no-rr": ("k", "--"), "mitsuba-mis-no-rr": ("k", ":")}.get(m, (None, "-"))
            ax.loglog([r["seconds"] for r in rows], [max(r["rel_mse_corrected"], 1e-6) for r in rows], marker="o",
                      ms=3, color=style[0], ls=style[1], label=m)  # fmt: skip
        ax.axhline(s["target"], color="grey", ls=":", lw=1)
        ax.set_title(s["scene"])
        ax.set_xlabel("render time (s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0][0].set_ylabel("relMSE vs the volpath reference")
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
    parser.add_argument("--reference-spp", type=int, default=1024, help="spp of this project's volpath reference")
    parser.add_argument("--mitsuba-reference-spp", type=int, default=512, help="spp of Mitsuba's check of it")
    parser.add_argument("--equal-spp", type=int, default=8)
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
