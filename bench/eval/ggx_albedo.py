"""Reference albedos of the single-scattering GGX lobe, by quadrature.

    python bench/eval/ggx_albedo.py

For glTF roughness r (alpha = r^2) and cos theta_o, integrates over the
half-vector h, on a midpoint grid uniform in the GGX distribution's own
coordinates (x = the CDF of D cos theta_h, and phi), so that even roughness
0.05 is resolved:

    E1 = int f_ss(F = 1) cos theta_i dw_i
       = int G2(wo, wi) (wo.h) / (cos theta_o cos theta_h) [wi.z > 0] dx dphi / (2 pi)
    S  = the same, weighted by Schlick's (1 - wo.h)^5,

with wi = reflect(wo, h) and the height-correlated Smith G2. It shares no code
with the renderer, which tabulates the same integrals by sampling visible
normals: tests/reference/ggx_albedo.json, written here, is what
rust/render/metallic_roughness.rs's tests compare its table with.

E1 is also what single-scattering GGX keeps of the light: 1 - E1 is the loss
that the renderer's multiple-scattering compensation puts back.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root
from bench.common import ROOT, write_json  # noqa: E402

ROUGHNESS = [0.05, 0.1, 0.25, 0.5, 0.75, 1.0]
COS_THETA_O = [0.02, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0]
GRID = 2000


def smith_lambda(cos: np.ndarray, alpha: float) -> np.ndarray:
    cos2 = cos * cos
    tan2 = np.maximum(1.0 - cos2, 0.0) / np.maximum(cos2, 1e-300)
    return 0.5 * (np.sqrt(1.0 + alpha * alpha * tan2) - 1.0)


def albedo(roughness: float, cos_o: float) -> tuple[float, float]:
    alpha = roughness * roughness
    wo = np.array([np.sqrt(1.0 - cos_o * cos_o), 0.0, cos_o])
    x = (np.arange(GRID) + 0.5) / GRID
    phi = 2.0 * np.pi * (np.arange(GRID) + 0.5) / GRID
    # D(h) cos theta_h dw_h = dx dphi / (2 pi) with tan^2 theta_h = alpha^2 x / (1 - x).
    tan2 = alpha * alpha * x / (1.0 - x)
    cos_h = 1.0 / np.sqrt(1.0 + tan2)
    sin_h = np.sqrt(np.maximum(1.0 - cos_h * cos_h, 0.0))
    h = np.stack(
        [
            sin_h[:, None] * np.cos(phi)[None, :],
            sin_h[:, None] * np.sin(phi)[None, :],
            np.broadcast_to(cos_h[:, None], (GRID, GRID)),
        ],
        axis=-1,
    )
    o_h = h @ wo
    wi_z = 2.0 * o_h * h[..., 2] - cos_o
    ok = (o_h > 0.0) & (wi_z > 0.0)
    g2 = 1.0 / (1.0 + smith_lambda(np.array(cos_o), alpha) + smith_lambda(np.where(ok, wi_z, 1.0), alpha))
    weight = np.where(ok, g2 * o_h / (cos_o * h[..., 2]), 0.0)
    schlick = np.clip(1.0 - o_h, 0.0, 1.0) ** 5
    return float(weight.mean()), float((weight * schlick).mean())


def main() -> None:
    rows = []
    for r in ROUGHNESS:
        for mu in COS_THETA_O:
            e1, s = albedo(r, mu)
            rows.append({"roughness": r, "cos_theta_o": mu, "e1": round(e1, 6), "s": round(s, 6)})
            print(f"roughness {r:4.2f}  cos {mu:4.2f}  E1 {e1:.4f}  S {s:.4f}", flush=True)
    out = ROOT / "tests" / "reference" / "ggx_albedo.json"
    write_json(out, {"command": "python bench/eval/ggx_albedo.py", "grid": GRID, "points": rows})
    print(f"wrote {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
