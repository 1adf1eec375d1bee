"""Slab reflectance and transmittance: tracer and model against adding-doubling.

    python bench/eval/slabs_ad.py [--paths 100000] [--model-paths 100000]
        [--iad-python out/bench-venv/bin/python] [--quick]

Over a grid of slabs (optical thickness tau = sigma_t T, albedo, HG g, eta;
normal collimated incidence, T = 1) it compares three answers for the total
reflected and transmitted fractions of scattered light:

- adding-doubling (iadpython, Prahl), the reference;
- `sss trace --slab 1` (the random walk in the exact slab polynomial), the
  control, which should agree with it within its standard error;
- `sss trace --slab 1 --model models` (the shipped learned model).

It runs the release `sss` of $CARGO_TARGET_DIR or target/ (built if missing)
and writes bench/results/slabs_ad.json and bench/results/slabs_ad.png
(deviations from adding-doubling per grid point; with --quick, a 24-slab
subset, out/slabs_ad/quick.json and .png). Every grid point's result
is cached in out/slabs_ad/cache.json as soon as it is computed, keyed by the
point, the path counts, the seed and the model's model.json, so an
interrupted run resumes where it stopped.

iadpython is a bench-only dependency: it runs in its own interpreter
(`--iad-python`, default out/bench-venv/bin/python), never the project's
.venv. Make that venv with

    python3 -m venv out/bench-venv && out/bench-venv/bin/pip install iadpython==0.5.3 scipy

(iadpython 0.5.3 imports scipy without declaring it).

Conventions (read from iadpython 0.5.3's ad.py, start.py, fresnel.py and
checked numerically at albedo 0; `iad_conventions_check` in the cache
records the check):

- `Sample(a, b, g, n, quad_pts).rt()` returns (UR1, UT1, URU, UTU); UR1 and
  UT1 are for normal collimated incidence from air (n_above = n_below = 1:
  no glass slides): the total flux reflected and transmitted by the whole
  slab, boundaries included, for light along the quadrature direction
  nu = 1 (the Radau rules include it). Its phase function is HG in the delta-M approximation with
  quad_pts terms.
- UR1 includes the specular reflection of the top face and the unscattered
  beam reflected back out by the bottom face; UT1 includes the unscattered
  beam. `Sample.unscattered_rt()` gives exactly those parts (for no slides:
  r_u = r + (1 - r)^2 r e^2 / (1 - r^2 e^2), t_u = (1 - r)^2 e / (1 - r^2 e^2),
  r the normal Fresnel reflectance ((eta - 1) / (eta + 1))^2, e = exp(-tau)),
  and at albedo 0 UR1 = r_u and UT1 = t_u.
- So light scattered at least once is 1 - r_u - t_u of the incident light,
  and the fractions of scattered light, which `sss trace` reports ("of
  scattered": paths that entered and had at least one collision; the walk
  always refracts in, so the specular part never enters its counts) and
  which the model is conditioned on, are

      R = (UR1 - r_u) / (1 - r_u - t_u),  T = (UT1 - t_u) / (1 - r_u - t_u).

Accuracy of the reference: iadpython's Radau rule loses precision as it
grows (its 32-point weights on [0, 1] sum to 0.99996, 36 points to 1.005),
and at eta = 1 all quadrature points are one Radau rule on [0, 1]: there 32
points move T by up to -0.011 from the value that 12 to 28 points agree on
(tau 16, albedo 0.999, g 0.95), and 36 or more give nonsense. At eta > 1 the
points are split in half, Gauss on [0, nu_c] and Radau on [nu_c, 1]. So the
reference uses 24 Radau points in either case (quad_pts 24 at eta = 1, 48 at
eta 1.5), and the change from two thirds of that (16 and 32) is kept per
grid point (`ad_*_change`) as an estimate of the reference's own error.

The model's training domain: g in [0, 0.95], eta in [1, 1.5], alpha_eff' in
[0, 1], shapes of R / sigma_n in [1, 64] (docs/dataset.md). The whole grid
is inside it in g and eta; not in shape: the slab's descriptor is
z + (sigma_n / T) z^2, and thin slabs (T < 2 sigma_n) have a larger
quadratic coefficient than the smallest training sphere (sigma_n / 2R <= 0.5).
Each row records T / sigma_n (`thickness_sigma_n`).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: bench, jax_train
from bench.common import ROOT, read_json, release_binary, run_json, save_figure, write_json  # noqa: E402

TAUS = (1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
ALBEDOS = (0.5, 0.8, 0.95, 0.99, 0.999)
GS = (0.0, 0.5, 0.9, 0.95)
ETAS = (1.0, 1.5)
SEED = 3

# Slabs thinner than this many sigma_n: where the model fails (the plot draws them hollow).
THIN = 0.5
# Thickness bins (in sigma_n) of the model's summary.
THICKNESS_BINS = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, np.inf)


def quad_pts(eta: float) -> tuple[int, int]:
    """Adding-doubling quadrature points: the reference and the check (24 and 16 Radau points on the last interval)."""
    return (24, 16) if eta == 1.0 else (48, 32)


def ad_keys(point: tuple) -> list[str]:
    """Cache keys of a point's adding-doubling results: the reference, then the check."""
    return [f"ad q={q}" for q in quad_pts(point[3])]


# Runs in the iadpython interpreter: a JSON list of [tau, albedo, g, eta, quad_pts]
# on stdin, a JSON list of {ur1, ut1, r_u, t_u} on stdout.
_AD_PROGRAM = r"""
import json, sys
import numpy as np
import iadpython
out = []
for tau, a, g, eta, q in json.load(sys.stdin):
    s = iadpython.Sample(a=a, b=tau, g=g, n=eta, quad_pts=int(q))
    ur1, ut1, _, _ = s.rt()
    r_u, t_u = s.unscattered_rt()
    out.append({"ur1": float(ur1), "ut1": float(ut1), "r_u": float(r_u), "t_u": float(t_u)})
print(json.dumps({"version": iadpython.__version__, "results": out}))
"""


def thickness_in_sigma_n(tau: float, albedo: float, g: float) -> float:
    """The slab's thickness (1) in units of the model's length scale sigma_n (Eqs. 12-16, MAD floored at 0.01)."""
    sigma_tr = tau * (1 - albedo) + (1 - g) * albedo * tau
    alpha_r = (1 - g) * albedo * tau / sigma_tr
    alpha_eff = -np.log1p(-alpha_r * -np.expm1(-8.0)) / 8
    return sigma_tr / (2 * max(g / 4 + alpha_r / 4 + alpha_eff, 0.01))


def grid(quick: bool) -> list[tuple[float, float, float, float]]:
    if quick:
        return list(itertools.product((1.0, 8.0, 64.0), (0.5, 0.99), (0.0, 0.9), ETAS))
    return list(itertools.product(TAUS, ALBEDOS, GS, ETAS))


def key(point: tuple[float, float, float, float]) -> str:
    tau, albedo, g, eta = point
    return f"tau={tau:g} albedo={albedo:g} g={g:g} eta={eta:g}"


def run_ad(python: Path, rows: list[list[float]]) -> tuple[str, list[dict]]:
    """iadpython's UR1, UT1 and unscattered parts for each [tau, albedo, g, eta, quad_pts]."""
    if not python.exists():
        sys.exit(f"error: {python}: no iadpython interpreter (see this script's docstring, or pass --iad-python)")
    result = subprocess.run(
        [str(python), "-c", _AD_PROGRAM], input=json.dumps(rows), capture_output=True, text=True, cwd=ROOT
    )
    if result.returncode != 0:
        sys.exit(f"iadpython failed:\n{result.stderr}")
    answer = json.loads(result.stdout.strip().splitlines()[-1])
    return answer["version"], answer["results"]


def of_scattered(ad: dict) -> tuple[float, float]:
    """Adding-doubling's R and T as fractions of the light scattered at least once."""
    scattered = 1.0 - ad["r_u"] - ad["t_u"]
    return (ad["ur1"] - ad["r_u"]) / scattered, (ad["ut1"] - ad["t_u"]) / scattered


def check_conventions(python: Path) -> dict:
    """At albedo 0, UR1 and UT1 are the unscattered parts and these are the closed forms."""
    points = [(tau, eta) for tau in (1.0, 4.0) for eta in ETAS]
    _, results = run_ad(python, [[tau, 0.0, 0.5, eta, 16] for tau, eta in points])
    worst = 0.0
    for (tau, eta), ad in zip(points, results):
        r, e = ((eta - 1) / (eta + 1)) ** 2, np.exp(-tau)
        r_u = r + (1 - r) ** 2 * r * e * e / (1 - r * r * e * e)
        t_u = (1 - r) ** 2 * e / (1 - r * r * e * e)
        worst = max(worst, abs(ad["ur1"] - r_u), abs(ad["ut1"] - t_u), abs(ad["r_u"] - r_u), abs(ad["t_u"] - t_u))
    if worst > 1e-5:
        sys.exit(f"error: iadpython's conventions are not the ones this script assumes (worst {worst:.2e})")
    return {"points": len(points), "worst_abs_difference": worst}


def trace(binary: Path, point: tuple, paths: int, threads: int, model: Path | None) -> dict:
    tau, albedo, g, eta = point
    command = [str(binary), "trace", "--slab", "1", "--sigma-t", str(tau), "--albedo", str(albedo), "--g", str(g)]
    command += ["--eta", str(eta), "--paths", str(paths), "--seed", str(SEED), "--threads", str(threads), "--json"]
    if model is not None:
        command += ["--model", str(model), "--backend", "native"]
    t0 = time.perf_counter()
    out = run_json(command)
    if model is None:
        fr, sc = out["fractions"], out["of_scattered"]
        result = {k: sc[k]["fraction"] for k in ("reflected", "transmitted", "absorbed")}
        result |= {f"{k}_se": sc[k]["stderr"] for k in ("reflected", "transmitted")}
        result |= {"capped": fr["capped"]["count"], "unscattered": fr["unscattered"]["count"]}
        result["mean_bounces"] = out["mean_bounces"]
    else:
        fr = out["fractions"]
        result = {k: fr[k]["fraction"] for k in ("reflected", "transmitted", "absorbed", "missed")}
        result |= {f"{k}_se": fr[k]["stderr"] for k in ("reflected", "transmitted")}
    result["seconds"] = time.perf_counter() - t0
    return result


def worst(rows: list[dict], who: str, what: str) -> dict:
    row = max(rows, key=lambda r: abs(r[f"{who}_{what}_dev"]))
    out = {k: row[k] for k in ("tau", "albedo", "g", "eta")}
    out |= {"deviation": row[f"{who}_{what}_dev"], "ad": row[f"ad_{what}"], who: row[f"{who}_{what}"]}
    if who == "tracer":
        out["z"] = row[f"tracer_{what}_z"]
    return out


def compare(p: tuple, ads: list[dict], t: dict, m: dict, paths: int) -> dict:
    """One slab's row from its AD results (reference, check), tracer and model: R, T and deviations from AD."""
    tau, albedo, g, eta = p
    ad, ad_check = (of_scattered(a) for a in ads)
    scattered = paths - t["unscattered"]
    row = {"tau": tau, "albedo": albedo, "g": g, "eta": eta}
    row["thickness_sigma_n"] = thickness_in_sigma_n(tau, albedo, g)
    for j, what in enumerate(("reflected", "transmitted")):
        row[f"ad_{what}"] = ad[j]
        row[f"ad_{what}_change"] = abs(ad[j] - ad_check[j])
        for who, res in (("tracer", t), ("model", m)):
            row[f"{who}_{what}"] = res[what]
            row[f"{who}_{what}_se"] = res[f"{what}_se"]
            row[f"{who}_{what}_dev"] = res[what] - ad[j]
        # The tracer's standard error, or where it saw no such path, the one AD's fraction would give.
        se = max(t[f"{what}_se"], np.sqrt(ad[j] * (1 - ad[j]) / scattered), 1e-12)
        row[f"tracer_{what}_z"] = row[f"tracer_{what}_dev"] / se
    row["ad_quad_pts"] = quad_pts(eta)[0]
    row |= {"tracer_capped": t["capped"], "tracer_mean_bounces": t["mean_bounces"], "model_missed": m["missed"]}
    return row


def summarise(rows: list[dict]) -> dict:
    """Worst and mean deviations of tracer and model, the model's by thickness, the tracer's z-scores."""
    summary = {}
    for who in ("tracer", "model"):
        for what in ("reflected", "transmitted"):
            summary[f"{who}_{what}_worst"] = worst(rows, who, what)
            for eta in ETAS:
                sub = [r for r in rows if r["eta"] == eta]
                summary[f"{who}_{what}_worst_eta{eta:g}"] = worst(sub, who, what)
            devs = np.array([r[f"{who}_{what}_dev"] for r in rows])
            summary[f"{who}_{what}_mean_abs"] = float(np.mean(np.abs(devs)))
    summary["model_by_thickness_sigma_n"] = []
    for lo, hi in zip(THICKNESS_BINS[:-1], THICKNESS_BINS[1:]):
        sub = [r for r in rows if lo <= r["thickness_sigma_n"] < hi]
        if not sub:
            continue
        entry = {"from": lo, "to": None if np.isinf(hi) else hi, "points": len(sub)}
        for what in ("reflected", "transmitted"):
            entry[f"{what}_worst"] = worst(sub, "model", what)
            entry[f"{what}_mean_abs"] = float(np.mean([abs(r[f"model_{what}_dev"]) for r in sub]))
        summary["model_by_thickness_sigma_n"].append(entry)
    for what in ("reflected", "transmitted"):
        z = np.array([r[f"tracer_{what}_z"] for r in rows])
        summary[f"tracer_{what}_beyond_3se"] = int(np.sum(np.abs(z) > 3))
        summary[f"tracer_{what}_rms_z"] = float(np.sqrt(np.mean(z * z)))
        summary[f"ad_{what}_change_max"] = max(r[f"ad_{what}_change"] for r in rows)
    return summary


def plot(rows: list[dict], png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(16, 7.5), sharex=True, squeeze=False)
    for col, eta in enumerate(ETAS):
        sub = [r for r in rows if r["eta"] == eta]
        sub.sort(key=lambda r: (r["g"], r["albedo"], r["tau"]))
        x = np.arange(len(sub))
        for row_i, what in enumerate(("reflected", "transmitted")):
            ax = axes[row_i][col]
            band = np.array([r[f"ad_{what}_change"] for r in sub])
            ax.fill_between(x, -band, band, color="0.85", step="mid", label="AD change from 2/3 of its points")
            ax.errorbar(x, [r[f"tracer_{what}_dev"] for r in sub], yerr=[2 * r[f"tracer_{what}_se"] for r in sub],
                        fmt="o", ms=2.5, color="k", elinewidth=0.6, label="tracer - AD (+- 2 se)")
            thin = np.array([r["thickness_sigma_n"] < THIN for r in sub])
            dev = np.array([r[f"model_{what}_dev"] for r in sub])
            ax.plot(x[~thin], dev[~thin], "o", ms=3, color="C3", label="model - AD")
            ax.plot(x[thin], dev[thin], "o", ms=3, mfc="none", color="C3", label=f"model - AD, T < {THIN:g} sigma_n")
            ax.set_yscale("symlog", linthresh=0.01, linscale=1.5)
            ax.set_ylim(-0.6, 0.6)
            ax.grid(axis="y", color="0.9", lw=0.5)
            ax.axhline(0, color="0.5", lw=0.5)
            # Blocks of constant g, and within them of constant albedo (tau 1..64 inside).
            for i in range(1, len(sub)):
                if sub[i]["g"] != sub[i - 1]["g"]:
                    ax.axvline(i - 0.5, color="0.3", lw=0.8)
                elif sub[i]["albedo"] != sub[i - 1]["albedo"]:
                    ax.axvline(i - 0.5, color="0.7", lw=0.4, ls=":")
            ax.set_title(f"eta {eta:g}: {what}", fontsize=9)
            ax.set_ylabel("deviation from AD (fraction of scattered light)", fontsize=7)
            ax.tick_params(labelsize=6)
            if row_i == 1:
                starts = [i for i in range(len(sub)) if i == 0 or sub[i]["albedo"] != sub[i - 1]["albedo"]]
                ax.set_xticks(starts)
                ax.set_xticklabels([f"g {sub[i]['g']:g}\na {sub[i]['albedo']:g}" for i in starts], fontsize=5)
    axes[0][1].legend(fontsize=7, loc="upper left", ncol=2)
    fig.suptitle(
        "slab (T = 1, normal incidence) against adding-doubling, y linear within +-0.01 and logarithmic beyond: "
        "each block of one g and albedo runs tau = " + ", ".join(f"{t:g}" for t in sorted({r["tau"] for r in rows})),
        fontsize=10,
    )
    fig.tight_layout()
    save_figure(fig, png)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--paths", type=int, default=100_000, help="tracer paths per grid point")
    parser.add_argument("--model-paths", type=int, default=100_000, help="model paths per grid point")
    parser.add_argument("--iad-python", type=Path, default=ROOT / "out" / "bench-venv" / "bin" / "python")
    parser.add_argument("--threads", type=int, default=1, help="threads of each sss run")
    parser.add_argument("--model", type=Path, default=ROOT / "models")
    parser.add_argument("--cache", type=Path, default=ROOT / "out" / "slabs_ad" / "cache.json")
    parser.add_argument(
        "--json", type=Path, help="default bench/results/slabs_ad.json; with --quick, out/slabs_ad/quick.json"
    )
    parser.add_argument("--quick", action="store_true", help="a 24-point subset of the grid")
    args = parser.parse_args()
    if args.json is None:
        args.json = ROOT / ("out/slabs_ad/quick.json" if args.quick else "bench/results/slabs_ad.json")
    binary = release_binary("sss")
    model_id = hashlib.sha256((args.model / "model.json").read_bytes()).hexdigest()[:16]
    cache = read_json(args.cache) if args.cache.exists() else {}
    points = grid(args.quick)

    # Adding-doubling for every point at once (about half a minute), the reference and the check.
    missing = [p for p in points if any(k not in cache.get(key(p), {}) for k in ad_keys(p))]
    if missing:
        cache["iad_conventions_check"] = check_conventions(args.iad_python)
        rows = [[*p, q] for p in missing for q in quad_pts(p[3])]
        version, results = run_ad(args.iad_python, rows)
        cache["iadpython"] = version
        for i, p in enumerate(missing):
            entry = cache.setdefault(key(p), {})
            for j, k in enumerate(ad_keys(p)):
                entry[k] = results[2 * i + j]
        write_json(args.cache, cache)
        print(f"adding-doubling: {len(missing)} points (iadpython {version})", flush=True)

    tracer_key = f"tracer paths={args.paths} seed={SEED}"
    model_key = f"model {model_id} paths={args.model_paths} seed={SEED}"
    t_start = time.perf_counter()
    for i, p in enumerate(points):
        entry = cache[key(p)]
        fresh = tracer_key not in entry or model_key not in entry
        if tracer_key not in entry:
            entry[tracer_key] = trace(binary, p, args.paths, args.threads, None)
        if model_key not in entry:
            entry[model_key] = trace(binary, p, args.model_paths, args.threads, args.model)
        if fresh:
            write_json(args.cache, cache)
            ad_r, ad_t = of_scattered(entry[ad_keys(p)[0]])
            t, m = entry[tracer_key], entry[model_key]
            print(
                f"[{i + 1}/{len(points)} {time.perf_counter() - t_start:6.0f} s] {key(p)}: R AD {ad_r:.4f} tracer "
                f"{t['reflected']:.4f} model {m['reflected']:.4f} | T AD {ad_t:.4f} tracer {t['transmitted']:.4f} "
                f"model {m['transmitted']:.4f}",
                flush=True,
            )

    rows = []
    for p in points:
        entry = cache[key(p)]
        rows.append(compare(p, [entry[k] for k in ad_keys(p)], entry[tracer_key], entry[model_key], args.paths))
    summary = summarise(rows)
    record = {
        "command": "python bench/eval/slabs_ad.py " + " ".join(sys.argv[1:]),
        "iadpython": cache.get("iadpython"),
        "quad_pts": {f"eta {eta:g}": quad_pts(eta) for eta in ETAS},
        "paths": args.paths,
        "model_paths": args.model_paths,
        "seed": SEED,
        "model": str(args.model.relative_to(ROOT)) if args.model.is_relative_to(ROOT) else str(args.model),
        "model_json_sha256_16": model_id,
        "summary": summary,
        "rows": rows,
    }
    png = args.json.with_suffix(".png")
    plot(rows, png)
    write_json(args.json, record)
    for name, w in summary.items():
        if name.endswith("_worst"):
            extra = f", z {w['z']:+.1f}" if "z" in w else ""
            print(f"{name}: {w['deviation']:+.4f} at tau {w['tau']:g} albedo {w['albedo']:g} g {w['g']:g} "
                  f"eta {w['eta']:g} (AD {w['ad']:.4f}{extra})")
    print(f"wrote {args.json} and {png}")


if __name__ == "__main__":
    main()
