"""bench/model_quality.py: its mirror (half the samples from the config's mirror image, mirrored back)
and its errors on unreadable inputs."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT / "bench"))
import model_quality  # noqa: E402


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
    exits, absorption = model_quality.mirror_symmetrized(sample)(features, z)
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
        next(model_quality.load_eval_set(tmp_path))
    # Read by training's reader: a set of another feature layout is refused, not fed to the model.
    manifest = {"version": 2, "layout": {"features": ["x"]}, "statistics": {"train": {}}, "shards": []}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(SystemExit, match=r"manifest\.json: layout\.features is \['x'\]"):
        next(model_quality.load_eval_set(tmp_path))
    with pytest.raises(SystemExit, match=r"model\.json: .*No such file"):
        model_quality.onnx_sampler(tmp_path, steps=0)
