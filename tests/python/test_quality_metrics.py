"""bench/metrics.py and bench/evaluation.py: the distances, the bucket summaries, the mirrored
sampler (half the samples from the config's mirror image, mirrored back) and the errors on
unreadable inputs."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT))
from bench import evaluation, metrics  # noqa: E402


def test_mirror_asks_about_the_mirrored_config_and_mirrors_the_exits_back():
    asked = []

    def sample(features, z):
        # A model that is exactly mirror-equivariant: the exit's y is offset by
        # c6 (the xy coefficient, odd in y); absorption reads c3 (odd in y).
        asked.append(features.copy())
        exits = np.stack([z[:, 0], z[:, 1] + features[5], z[:, 2] + 1.0], axis=1)
        return exits, float(features[2])

    features = np.arange(1, 24, dtype=np.float32)
    z = np.random.default_rng(0).standard_normal((64, 4)).astype(np.float32)
    exits, absorption = evaluation.mirror_symmetrized(sample)(features, z)
    direct, mirrored = asked
    np.testing.assert_array_equal(direct, features)
    odd_y = [2, 5, 8, 11, 14, 16, 18]
    np.testing.assert_array_equal(mirrored[odd_y], -features[odd_y])
    np.testing.assert_array_equal(np.delete(mirrored, odd_y), np.delete(features, odd_y))
    # Half from each; the mirrored half's y is -(z_y - c6): mirrored back, an
    # equivariant model's answer keeps the offset +c6.
    assert exits.shape == (64, 3)
    np.testing.assert_allclose(exits[:32, 1], z[:32, 1] + features[5])
    np.testing.assert_allclose(exits[32:, 1], -z[32:, 1] + features[5])
    np.testing.assert_allclose(exits[:, 2], z[:, 2] + 1.0)
    assert absorption == 0.0  # the mean of c3 and -c3


def test_unreadable_inputs_exit_naming_the_file(tmp_path):
    (tmp_path / "manifest.json").write_text('{"version": ')
    with pytest.raises(SystemExit, match=r"manifest\.json: not valid JSON"):
        next(evaluation.load_eval_set(tmp_path))
    # Read by training's reader: a set of another feature layout is refused, not fed to the model.
    manifest = {"version": 2, "layout": {"features": ["x"]}, "statistics": {"train": {}}, "shards": []}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(SystemExit, match=r"manifest\.json: layout\.features is \['x'\]"):
        next(evaluation.load_eval_set(tmp_path))
    with pytest.raises(SystemExit, match=r"model\.json: .*No such file"):
        evaluation.onnx_sampler(tmp_path, steps=0)


def test_sliced_wasserstein_of_a_shift_and_of_a_permutation():
    directions = metrics.slice_directions()
    assert directions.shape == (metrics.SLICES, 3)
    np.testing.assert_allclose(np.linalg.norm(directions, axis=1), 1.0)
    np.testing.assert_array_equal(directions, metrics.slice_directions())  # every call slices alike
    x = np.random.default_rng(1).standard_normal((4096, 3))
    assert metrics.sliced_wasserstein(x, x[::-1].copy(), directions) == pytest.approx(0.0, abs=1e-12)
    # A shift t e keeps each projection's order: exactly |t| mean_k |theta_k . e|, which is
    # |t| E|cos| = |t| / 2 for directions uniform on the sphere (the sd of a mean of 256 |cos| is 3.6%).
    e, t = np.array([0.0, 0.6, 0.8]), 0.3
    shifted = metrics.sliced_wasserstein(x, x + t * e, directions)
    assert shifted == pytest.approx(t * np.abs(directions @ e).mean(), rel=1e-9)
    assert shifted == pytest.approx(t / 2, rel=0.1)
    with pytest.raises(ValueError, match="4096 and 10"):
        metrics.sliced_wasserstein(x, x[:10], directions)


def test_bucket_ratios_of_the_squared_distance_its_root_and_sliced_w1():
    rows = [
        {"model_distance": 9.0, "noise_floor": 1.0, "model_sliced_w1": 0.5, "floor_sliced_w1": 0.25, "absorption_error": 0.1},
        {"model_distance": 16.0, "noise_floor": 4.0, "model_sliced_w1": 1.0, "floor_sliced_w1": 0.25, "absorption_error": 0.3},
    ]
    b = metrics.bucket_summary("all", rows)
    assert b["configs"] == 2
    assert b["ratio"] == pytest.approx(25 / 5)  # mean D^2 over mean floor
    assert b["distance_ratio"] == pytest.approx((3 + 4) / (1 + 2))  # the same of D = sqrt(D^2)
    assert b["sliced_w1_ratio"] == pytest.approx(0.75 / 0.25)
    assert b["absorption_mae"] == pytest.approx(0.2)
    assert metrics.bucket_summary("none", []) is None


def test_floors_of_d_squared_shrink_as_one_over_n_and_of_sliced_w1_as_one_over_root_n():
    # D^2 of a V-statistic between independent samples of one distribution has the mean
    # 2 E|X - X'| / n, with E|X - X'| = 4 / sqrt(pi) for standard normals in 3D; SW1 shrinks
    # as 1 / sqrt(n). So a ratio of D^2 to its floor is about the square of a ratio of D or
    # SW1. 40 pairs per n: the means scatter by ~7% (D^2) and ~3% (sqrt(n) SW1) over seeds.
    rng = np.random.default_rng(3)
    directions = metrics.slice_directions()
    scaled_sw = []
    for n in (256, 1024):
        trials = [(rng.standard_normal((n, 3)), rng.standard_normal((n, 3))) for _ in range(40)]
        d2 = np.mean([metrics.energy_distance(a, b) for a, b in trials])
        assert d2 == pytest.approx(2 * 4 / np.sqrt(np.pi) / n, rel=0.25)
        scaled_sw.append(np.sqrt(n) * np.mean([metrics.sliced_wasserstein(a, b, directions) for a, b in trials]))
    assert scaled_sw[0] == pytest.approx(scaled_sw[1], rel=0.12)
