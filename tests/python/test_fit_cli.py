"""`sss fit` end to end: the .npy it writes, checked against the closed form of a sphere.

In scaled coordinates b' = (p - x) / sigma_n around a point x on a sphere of
radius R, P(b') = n . b' + (sigma_n / 2R) |b'|^2 is the exact solution of the fit
(zero on the sphere, gradient equal to the normal everywhere on it), so every
row must show a unit linear part, an isotropic quadratic part of sigma_n / 2R
and no cubic part.
"""
import math
import subprocess

import numpy as np


def sigma_n(sigma_t, albedo, g):
    """Eqs. 12-16, reimplemented independently of the Rust code."""
    sigma_s, sigma_a = albedo * sigma_t, (1 - albedo) * sigma_t
    sigma_tr = sigma_a + (1 - g) * sigma_s
    alpha_r = (1 - g) * sigma_s / sigma_tr
    alpha_eff = 1 - math.log(math.exp(8) + alpha_r * (1 - math.exp(8))) / 8
    mad = g / 4 + alpha_r / 4 + alpha_eff
    return 2 * mad / sigma_tr


def test_sphere_coefficients_match_closed_form(sss_bin, tmp_path):
    radius, sigma_t, albedo, g = 1.0, 8.0, 0.9, 0.3
    out = tmp_path / "coeffs.npy"
    run = subprocess.run(
        [sss_bin, "fit", f"sphere:r={radius}", "--sigma-t", str(sigma_t), "--albedo", str(albedo),
         "--g", str(g), "--resolution", "48", "--out", str(out)],
        capture_output=True, text=True, check=True,
    )
    assert "fits/s" in run.stdout
    c = np.load(out)
    assert c.dtype == np.float32 and c.ndim == 2 and c.shape[1] == 20 and c.shape[0] > 1000
    assert np.all(np.isfinite(c))
    assert np.all(c[:, 0] == 0.0), "hard constraint c_1 = 0"
    np.testing.assert_allclose(np.linalg.norm(c[:, 1:4], axis=1), 1.0, atol=0.01)
    expected = sigma_n(sigma_t, albedo, g) / (2 * radius)
    for k in (4, 7, 9):  # x^2, y^2, z^2
        np.testing.assert_allclose(c[:, k], expected, atol=0.05 * expected)
    for k in (5, 6, 8):  # xy, xz, yz
        assert np.max(np.abs(c[:, k])) < 0.05 * expected
    assert np.max(np.abs(c[:, 10:])) < 0.05 * expected


def test_bad_input_is_a_clear_error(sss_bin, tmp_path):
    for args, needle in [
        (["no-such-mesh.obj"], "no-such-mesh.obj"),
        (["sphere:r=1", "--albedo", "1.5"], "albedo"),
        (["sphere:r=-1"], "sphere"),
    ]:
        run = subprocess.run([sss_bin, "fit", *args, "--sigma-t", "1", *([] if "--albedo" in args else ["--albedo", "0.5"])],
                             capture_output=True, text=True)
        assert run.returncode != 0
        assert needle in run.stderr, run.stderr
        assert "panicked" not in run.stderr
    bad = tmp_path / "open.obj"
    bad.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 1\nf 1 2 3\nf 1 2 4\n")
    run = subprocess.run([sss_bin, "fit", str(bad), "--sigma-t", "1", "--albedo", "0.5"], capture_output=True, text=True)
    assert run.returncode != 0 and "open.obj" in run.stderr and "non-finite" in run.stderr
