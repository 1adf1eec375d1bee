"""bench/vs_mitsuba.py and bench/image_error.py without Mitsuba: the torus
scene is a closed, outward volume of the stated medium, the chunk noise is
the variance of their mean, and the ladder interpolation recovers a known
error curve."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from bench import mitsuba_scene as ms
from bench.image_error import time_to_error
from bench.vs_mitsuba import chunk_stats, torus_scene


def test_the_torus_is_closed_and_outward():
    scene = torus_scene()
    torus = next(m for m in scene.meshes if m.material.kind == "subsurface")
    # Every directed edge once, and its reverse once: closed and consistently oriented.
    edges = Counter((int(a), int(b)) for f in torus.indices for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])))
    assert all(n == 1 and edges[(b, a)] == 1 for (a, b), n in edges.items())
    # Radii 1 and 0.35, its extent 2 (1 + 0.35) scaled to 1: volume 2 pi^2 R r^2 / 2.7^3,
    # a little less for the 96 x 48 facets.
    extent = torus.positions.max(0) - torus.positions.min(0)
    assert abs(extent.max() - 1) < 1e-9
    volume = ms.enclosed_volume(torus.positions, torus.indices)
    exact = 2 * math.pi**2 * 1.0 * 0.35**2 / 2.7**3
    assert 0.99 * exact < volume < exact
    m = torus.material.medium
    assert m.sigma_t == (100.0,) * 3 and m.albedo == (0.999,) * 3 and m.g == 0.5


def test_chunk_noise_is_the_variance_of_the_mean():
    rng = np.random.default_rng(1)
    truth = np.full((40, 30, 3), 0.5)
    sigma = 0.05
    chunks = [truth + rng.normal(0, sigma, truth.shape) for _ in range(4)]
    mean, noise = chunk_stats(chunks)
    np.testing.assert_allclose(mean, np.mean(chunks, axis=0))
    expected = sigma**2 / 4 / (0.5**2 + 1e-2)
    assert abs(noise / expected - 1) < 0.05


def test_time_to_error_recovers_a_power_law():
    # relMSE = 0.8 / t: the interpolation is exact in log-log.
    rows = [{"seconds": t, "rel_mse_corrected": 0.8 / t} for t in (1, 2, 4, 8, 16)]
    assert abs(time_to_error(rows, 0.8 / 5.0) - 5.0) < 1e-9
    assert time_to_error(rows, 0.01) is None
    assert time_to_error(rows, 2.0) == 1
