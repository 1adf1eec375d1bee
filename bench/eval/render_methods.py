"""Samples/s of a scene per subsurface method and per inference backend.

    python bench/eval/render_methods.py [--scene scenes/default.gltf] [--spp 16] [--res 320 240]

Runs the release `render` binary once per (method, backend) at equal spp,
one after another on an otherwise idle machine, and writes
bench/results/render_methods.json plus a markdown table on stdout (the
table in docs/results.md). Speed-ups are ratios measured in the same run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: bench, jax_train
from bench.common import METHODS, ROOT, machine, release_binary, run_json, write_json  # noqa: E402


def run(binary: Path, scene: str, method: str, backend: str, args: argparse.Namespace, out: Path) -> dict:
    command = [
        str(binary),
        scene,
        "--sss",
        method,
        "--backend",
        backend,
        "--spp",
        str(args.spp),
        "--res",
        *map(str, args.res),
        "--seed",
        "1",
        "--json",
        "--out",
        str(out / f"{method}-{backend}.exr"),
    ]
    if args.threads:
        command += ["--threads", str(args.threads)]
    return run_json(command)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="scenes/default.gltf")
    parser.add_argument("--spp", type=int, default=16)
    parser.add_argument("--res", type=int, nargs=2, default=[320, 240])
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "bench-render")
    parser.add_argument("--json", type=Path, default=ROOT / "bench" / "results" / "render_methods.json")
    args = parser.parse_args()

    binary = release_binary("render")
    rows = [run(binary, args.scene, method, backend, args, args.out) for method, backend in METHODS]
    volpath = next(r for r in rows if r["method"] == "volpath")
    for r in rows:
        r["speedup_vs_volpath"] = volpath["seconds"] / r["seconds"]

    record = {
        "command": "python bench/eval/render_methods.py " + " ".join(sys.argv[1:]),
        "machine": machine(),
        "runs": rows,
    }
    write_json(args.json, record)

    print(f"| method | backend | render s | setup s | samples/s | inference | projection | walks | speed-up vs volpath |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        share = lambda key: f"{100 * r[key] / r['seconds']:.0f}%"
        backend = r["backend"] or "-"
        print(
            f"| {r['method']} | {backend} | {r['seconds']:.2f} | {r['setup_seconds']:.2f} | "
            f"{r['samples_per_second']:,.0f} | {share('inference_seconds')} | {share('projection_seconds')} | "
            f"{share('walk_seconds')} | {r['speedup_vs_volpath']:.2f}x |"
        )


if __name__ == "__main__":
    main()
