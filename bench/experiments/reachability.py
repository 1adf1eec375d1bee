"""Whether the model's exits lie on the boundary that the tracer's walks can reach.

The polynomial tracer walks inside the component of P < 0 that holds the
point just inside the entry, so each of its exits lies on that component's
boundary. The model's surface steps pull a decoded exit onto the nearest
sheet of P = 0, which can bound another component (the far side of a thin
cubic, a sheet across a gap). Per config, this script labels the components
of P < 0 on a grid (scipy.ndimage.label) over a box that holds the tracer's
exits and 99% of the model's, finds the model's exits whose inner side lies
in another component (and the tracer's, which should be none), redraws
those up to --tries times as a renderer could, and scores both sets of
exits as `bench/eval/model_quality.py` does (4096 samples, half from the mirror image,
the scale net, the model's surface steps).

    python bench/experiments/reachability.py --model models --data data/eval-v2 --configs 240 \\
        --out docs/notebook/2026-12-18-against-the-bar/reachability.json
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: bench, jax_train
from bench.common import ROOT, write_json  # noqa: E402
from bench.evaluation import SAMPLES, decoded_exit_study  # noqa: E402
from bench.metrics import energy_distance, mean_distance, ratio_rows  # noqa: E402
from jax_train import model as model_lib  # noqa: E402

#: Grid cells per axis at most, and the finest spacing (sigma_n): the tracer
#: marches in steps of 0.02, so it also crosses gaps finer than a cell.
MAX_CELLS, MIN_SPACING = 201, 0.04
#: Half-width of the box at most (sigma_n); exits outside it count as reachable.
MAX_EXTENT = 8.0


def cubic(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """P at points x [..., 3], float64, one monomial at a time (a grid of millions of points)."""
    out = np.zeros(x.shape[:-1])
    for ck, (i, j, k) in zip(c, model_lib.MONOMIAL_EXPONENTS):
        out += ck * x[..., 0] ** int(i) * x[..., 1] ** int(j) * x[..., 2] ** int(k)
    return out


def gradient(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """grad P at points x [n, 3], float64, from the model's closed form (:func:`model.cubic`)."""
    return np.asarray(model_lib.cubic(c.astype(np.float32), x.astype(np.float32))[1], np.float64)


class EntryComponent:
    """The component of P < 0 that holds the point 0.03 sigma_n inside the entry, on a grid."""

    def __init__(self, c: np.ndarray, extent: float):
        self.c, self.extent = c, extent
        self.n = min(MAX_CELLS, int(np.ceil(2 * extent / MIN_SPACING)) + 1)
        self.h = 2 * extent / (self.n - 1)
        axis = np.linspace(-extent, extent, self.n)
        labels, _ = ndimage.label(cubic(c, np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1)) < 0)
        normal = gradient(c, np.zeros((1, 3)))[0]
        start = self._cell(-0.03 * normal[None, :] / np.linalg.norm(normal))[0]
        self.mask = labels == labels[tuple(start)] if labels[tuple(start)] else None

    def _cell(self, x: np.ndarray) -> np.ndarray:
        return np.round((x + self.extent) / self.h).astype(int)

    def bounds(self, x: np.ndarray) -> np.ndarray:
        """Per exit [n, 3] on P = 0: whether a point on its inner side, 0.5-2.5 cells along
        -grad P, lies in the component (or outside the box); all True where the grid
        missed the start point."""
        if self.mask is None:
            return np.ones(len(x), bool)
        g = gradient(self.c, x)
        inward = -g / (np.linalg.norm(g, axis=1, keepdims=True) + 1e-12)
        ok = np.zeros(len(x), bool)
        for depth in (0.5, 1.0, 1.5, 2.5):
            i = self._cell(x + depth * self.h * inward)
            inside_box = ((i >= 0) & (i < self.n)).all(1)
            i = np.clip(i, 0, self.n - 1)
            ok |= ~inside_box | self.mask[i[:, 0], i[:, 1], i[:, 2]]
        return ok


def main() -> None:
    args, configs, sample, latent_z, on_surface, rng = decoded_exit_study(
        __doc__,
        lambda p: p.add_argument("--tries", type=int, default=3, help="redraws of an exit off the entry's component (default 3)"),
    )

    def draw(features):
        z = rng.standard_normal((SAMPLES, latent_z)).astype(np.float32)
        return on_surface(features, sample(features, z)[0].astype(np.float32))

    distances: dict[str, list[float]] = {}
    per_config = []
    for config, features, a, b in configs:
        c = features[: model_lib.NUM_COEFFICIENTS].astype(np.float64)
        draws = [draw(features) for _ in range(args.tries + 1)]
        extent = min(MAX_EXTENT, 1.25 * max(np.abs(b).max(), np.quantile(np.abs(draws[0]), 0.99)))
        component = EntryComponent(c, extent)
        exits, ok = draws[0].copy(), component.bounds(draws[0])
        row = {"config": int(config["config"]), "albedo_eff": float(config["albedo_eff"]), "extent": extent,
               "model_off": float(1 - ok.mean()), "tracer_off": float(1 - component.bounds(b).mean())}
        for redraw in draws[1:]:
            swap = ~ok & component.bounds(redraw)
            exits[swap], ok = redraw[swap], ok | swap
        aa = mean_distance(a, a)
        for name, x in {"noise floor": b, "the model": draws[0], "redrawn off the entry's component": exits}.items():
            row[name] = energy_distance(a, x, aa)
            distances.setdefault(name, []).append(row[name])
        per_config.append(row)
        print(f"\r{len(per_config)} configs", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    rows = ratio_rows(distances, "noise floor", "exits")
    off = {k: float(np.mean([r[k] for r in per_config])) for k in ("model_off", "tracer_off")}
    print(f"exits off the entry's component: the model's {off['model_off']:.4%}, the tracer's {off['tracer_off']:.4%}")
    if args.out:
        write_json(args.out, {"model": str(args.model), "data": str(args.data), "start": args.start,
                              "tries": args.tries, "rows": rows, "off": off, "per_config": per_config})


if __name__ == "__main__":
    main()
