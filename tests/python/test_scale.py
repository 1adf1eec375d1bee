"""jax_train/scale.py: the scale net's regressions, its known answer, install and refusal."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import jax
import numpy as np
import onnxruntime as ort
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from jax_train import data as data_lib  # noqa: E402
from jax_train import export as export_lib  # noqa: E402
from jax_train import loop as loop_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402
from jax_train import model_folder as folder_lib  # noqa: E402
from jax_train import scale as scale_lib  # noqa: E402
from jax_train import synthetic  # noqa: E402
from jax_train import warm_start  # noqa: E402

jax.config.update("jax_compilation_cache_dir", str(REPO / "target" / "jax-compilation-cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)

SPEC = synthetic.SyntheticSpec(shards=2, configs_per_shard=128, exits_per_config=8, radius=2.0)
TEACHER = scale_lib.Fit((16,), 300, batch=128, lr=3e-3)
STUDENT = scale_lib.Fit((16, 16), 1500, batch=128, lr=3e-3)
BOUND = 3.0


@pytest.fixture(scope="module")
def scaled(tmp_path_factory):
    """A briefly trained model (its exit scale is off) on exits on a sphere of radius 2,
    exported, and the same model with a scale net installed."""
    root = tmp_path_factory.mktemp("scale")
    data = synthetic.write_dataset(root / "data", SPEC)
    loop_lib.train(
        loop_lib.TrainOptions(
            data=data, out=root / "run", steps=40, batch=64, val_every=40, progress=False,
            model=model_lib.ModelConfig(surface_steps=2),
        )  # fmt: skip
    )
    export_lib.export(root / "run" / "checkpoint.npz", root / "plain")
    shutil.copytree(root / "plain", root / "models")
    # The model is off by more than the shipped clip allows: a wider one.
    arrays, numbers = scale_lib.train_scale(
        root / "models", data, root / "work", TEACHER, STUDENT, samples=64, min_exits=4, seed=0, progress=False,
        bound=BOUND,
    )
    meta = scale_lib.install(root / "models", arrays, numbers)
    return {"root": root, "data": data, "models": root / "models", "plain": root / "plain",
            "arrays": arrays, "numbers": numbers, "meta": meta}  # fmt: skip


def test_log_mean_distance_of_runs():
    exits = np.array([[3, 4, 0], [0, 0, 1], [2, 0, 0], [0, 6, 8]], np.float32)
    s, count = scale_lib.log_mean_distance(exits, np.array([0, 2]))
    np.testing.assert_allclose(s, np.log([3.0, 6.0]), rtol=1e-12)
    np.testing.assert_array_equal(count, [2, 2])


def test_fit_recovers_a_known_function_and_the_shrink_weight_is_least_squares():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((4096, 3)).astype(np.float32)
    y = (0.5 * x[:, 0] - 0.25 * x[:, 1] + 0.1).astype(np.float32)
    # No hidden layer: least squares of a linear function, recovered to its float32 rounding.
    layers = scale_lib.fit(x, y, scale_lib.Fit((), 3000, batch=256, lr=1e-2), progress=False)
    np.testing.assert_allclose(layers[0].weight[:, 0], [0.5, -0.25, 0.0], atol=1e-3)
    np.testing.assert_allclose(layers[0].bias, [0.1], atol=1e-3)
    p = rng.standard_normal(1000)
    assert scale_lib.shrink_weight(p, 0.7 * p) == pytest.approx(0.7, rel=1e-12)
    assert scale_lib.shrink_weight(np.zeros(3), np.ones(3)) == 0.0


def test_the_scale_net_brings_the_models_scale_to_the_known_radius(scaled):
    # Every exit of the data lies at |x| = 2: s_tracer = log 2 exactly. The model,
    # trained for 40 steps, is off; its exits scaled by the installed net and put
    # through the same surface steps, as bench/evaluation.py samples them,
    # are at least 4x closer to log 2 in rms over the validation configs.
    from bench import evaluation

    t = np.load(scaled["root"] / "work" / "targets.npz")
    np.testing.assert_allclose(t["s_tracer"], np.log(2.0), rtol=1e-6)
    v = scaled["numbers"]["validation"]
    assert v["corrected_rms"] < 0.25 * v["model_rms"], v
    features = t["features"][t["split"] == 1][:24]
    z = np.random.default_rng(1).standard_normal((2048, 4)).astype(np.float32)
    errors = {}
    for scale in (False, True):
        sample, _, _ = evaluation.onnx_sampler(scaled["models"], None, scale)
        errors[scale] = scale_lib.rms(
            np.array([np.log(np.linalg.norm(sample(f, z)[0], axis=1).mean()) for f in features]) - np.log(2.0)
        )
    assert errors[False] > 0.02, "the briefly trained model should be off in scale"
    assert errors[True] < 0.25 * errors[False], errors


def test_install_writes_a_graph_that_onnxruntime_and_jax_agree_on(scaled):
    models, meta = scaled["models"], scaled["meta"]
    assert (models / scale_lib.SCALE_FILE).is_file()
    assert meta["graphs"]["scale"]["outputs"] == [{"name": "log_scale", "shape": ["B", 1], "dtype": "float32"}]
    assert meta["scale"]["onnxruntime_max_abs_diff"] <= 1e-5
    assert folder_lib.read_metadata(models)["scale"]["weight"] == scaled["numbers"]["weight"]
    parity = np.load(models / folder_lib.PARITY_FILE)
    session = ort.InferenceSession(str(models / scale_lib.SCALE_FILE), providers=["CPUExecutionProvider"])
    (have,) = session.run(["log_scale"], {"features": parity["features"], "latent": parity["latent"]})
    np.testing.assert_allclose(have, parity["log_scale"], atol=1e-5)
    # The VAE's graphs are the plain export's, byte for byte.
    for name in (folder_lib.FEATURES_FILE, folder_lib.DECODER_FILE):
        assert (models / name).read_bytes() == (scaled["plain"] / name).read_bytes()
    # The weight is folded into the exported last layer.
    folded = scaled["arrays"][f"{scale_lib.NET}.2.bias"]
    student = np.load(scaled["root"] / "work" / "student.npz")[f"{scale_lib.NET}.2.bias"]  # unfolded
    np.testing.assert_allclose(folded, student * meta["scale"]["weight"], rtol=1e-6)
    # Far outside the training features the net extrapolates; the graph clips it.
    far = (parity["features"] * 100).astype(np.float32)
    (latent,) = ort.InferenceSession(
        str(models / folder_lib.FEATURES_FILE), providers=["CPUExecutionProvider"]
    ).run(["latent"], {"features": far})
    (clipped,) = session.run(["log_scale"], {"features": far, "latent": latent})
    assert np.abs(clipped).max() == pytest.approx(BOUND) and meta["scale"]["bound"] == BOUND
    # The round trip rebuilds the scale net from the initializers.
    _, params, _ = folder_lib.load_exported(models)
    assert len(params[scale_lib.NET]) == 3


def test_a_rerun_resumes_from_the_phases_files(scaled):
    work = scaled["root"] / "work"
    stamps = {p.name: p.stat().st_mtime_ns for p in work.iterdir()}
    arrays, numbers = scale_lib.train_scale(
        scaled["plain"], scaled["data"], work, TEACHER, STUDENT, samples=64, min_exits=4, seed=0, progress=False,
        bound=BOUND,
    )
    assert {p.name: p.stat().st_mtime_ns for p in work.iterdir()} == stamps
    assert numbers == scaled["numbers"]
    for k, v in scaled["arrays"].items():
        np.testing.assert_array_equal(arrays[k], v)


def test_targets_of_another_data_set_are_refused(scaled, tmp_path):
    work = tmp_path / "work"
    shutil.copytree(scaled["root"] / "work", work)
    other = synthetic.write_dataset(tmp_path / "other", SPEC._replace(seed=5))
    with pytest.raises(data_lib.DataError, match="targets.npz: made from other inputs"):
        scale_lib.train_scale(scaled["plain"], other, work, TEACHER, STUDENT, 64, 4, 0, False, BOUND)
    # Another student setting: the targets and the teacher stand, the student is refused.
    work = tmp_path / "work2"
    shutil.copytree(scaled["root"] / "work", work)
    wider = STUDENT._replace(widths=(32, 32))
    with pytest.raises(data_lib.DataError, match="student.npz: made from other inputs"):
        scale_lib.train_scale(scaled["plain"], scaled["data"], work, TEACHER, wider, 64, 4, 0, False, BOUND)


def test_a_scale_graph_without_its_file_is_refused(scaled, tmp_path):
    models = tmp_path / "models"
    shutil.copytree(scaled["models"], models)
    (models / scale_lib.SCALE_FILE).unlink()
    with pytest.raises(folder_lib.ModelMismatchError, match="scale.onnx"):
        folder_lib.read_metadata(models)


def test_a_new_export_drops_the_old_models_scale_net(scaled, tmp_path):
    models = tmp_path / "models"
    shutil.copytree(scaled["models"], models)
    export_lib.export(scaled["root"] / "run" / "checkpoint.npz", models)
    assert not (models / scale_lib.SCALE_FILE).exists()
    assert "scale" not in json.loads((models / folder_lib.METADATA_FILE).read_text())["graphs"]


def test_metadata_without_the_whole_scale_entry_or_with_a_bad_or_other_bound_is_refused(scaled, tmp_path):
    for name, edit, match in (
        ("network", lambda m: m["networks"].pop(scale_lib.NET), "must come together"),
        ("bound", lambda m: m["scale"].update(bound=-1.0), "scale.bound"),
        ("bound of another clip", lambda m: m["scale"].update(bound=BOUND / 2), "clips log_scale"),
        ("stats", lambda m: m["standardization"]["features"]["std"].__setitem__(1, 9.0), "features.std"),
    ):
        models = tmp_path / name
        shutil.copytree(scaled["models"], models)
        meta = json.loads((models / folder_lib.METADATA_FILE).read_text())
        edit(meta)
        (models / folder_lib.METADATA_FILE).write_text(json.dumps(meta))
        with pytest.raises(folder_lib.ModelMismatchError, match=match):
            folder_lib.read_metadata(models)


def test_a_run_started_from_a_model_with_a_scale_net_takes_the_vae_only(scaled):
    meta = json.loads((scaled["models"] / folder_lib.METADATA_FILE).read_text())
    config = model_lib.ModelConfig.from_json(meta["model"])
    params, _ = warm_start.init_source(scaled["models"], config, meta["training"]["manifest_sha256"], seed=0)
    assert set(params) == set(model_lib.NET_NAMES)
