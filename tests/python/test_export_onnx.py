"""jax_train/export.py: ONNX graphs vs JAX, metadata round trip, refusing bad models."""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
from pathlib import Path

import jax
import numpy as np
import onnx
import onnxruntime as ort
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from jax_train import checkpoint as checkpoint_lib  # noqa: E402
from jax_train import export as export_lib  # noqa: E402
from jax_train import loop as loop_lib  # noqa: E402
from jax_train import losses as losses_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402
from jax_train import model_folder as folder_lib  # noqa: E402
from jax_train import onnx_graphs as graphs_lib  # noqa: E402
from jax_train import step as step_lib  # noqa: E402
from jax_train import synthetic  # noqa: E402

jax.config.update("jax_compilation_cache_dir", str(REPO / "target" / "jax-compilation-cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A briefly trained checkpoint (the parameters are no longer the init's) and its export,
    with two surface steps."""
    root = tmp_path_factory.mktemp("export")
    data = synthetic.write_dataset(
        root / "data", synthetic.SyntheticSpec(shards=2, configs_per_shard=64, exits_per_config=4)
    )
    loop_lib.train(
        loop_lib.TrainOptions(
            data=data, out=root / "run", steps=60, batch=64, val_every=30, progress=False,
            model=model_lib.ModelConfig(surface_steps=2),
        )  # fmt: skip
    )
    ckpt = root / "run" / "checkpoint.npz"
    result = export_lib.export(ckpt, root / "models")
    return {"data": data, "checkpoint": ckpt, "models": root / "models", "result": result}


def reference(
    ckpt: checkpoint_lib.Checkpoint, features: np.ndarray, z: np.ndarray
) -> dict[str, np.ndarray]:
    """The render-time model straight from the checkpoint (not via export's own functions)."""
    s = ckpt.meta["standardization"]
    mean, std = np.float32(s["feature_mean"]), np.float32(s["feature_std"])
    latent = model_lib.feature_net(ckpt.params, losses_lib.standardize(features, mean, std))
    absorption = model_lib.absorption_net(ckpt.params, latent)
    exit_std = model_lib.decoder(ckpt.params, latent, z)
    exit_ = exit_std * np.float32(s["exit_std"]) + np.float32(s["exit_mean"])
    return {
        "latent": np.asarray(latent),
        "absorption": np.asarray(absorption),
        "exit": np.asarray(exit_),
    }


def sessions(models: Path):
    return {
        g: ort.InferenceSession(str(models / f), providers=["CPUExecutionProvider"])
        for g, f in (("features", "features.onnx"), ("decoder", "decoder.onnx"))
    }


def test_writes_the_four_files(trained):
    assert sorted(p.name for p in trained["models"].iterdir()) == [
        "decoder.onnx",
        "features.onnx",
        "model.json",
        "parity.npz",
    ]
    diffs = trained["result"].max_abs_diff
    assert set(diffs) == {"latent", "absorption", "exit"} and max(diffs.values()) <= 1e-5


def test_onnxruntime_matches_jax_on_10000_inputs(trained):
    ckpt = checkpoint_lib.load_checkpoint(trained["checkpoint"])
    config = model_lib.ModelConfig.from_json(ckpt.meta["run"]["model"])
    inputs = export_lib.random_inputs(ckpt.meta["dataset_statistics"], config, 10_000, seed=123)
    want = reference(ckpt, inputs["features"], inputs["z"])
    s = sessions(trained["models"])
    latent, absorption = s["features"].run(
        ["latent", "absorption"], {"features": inputs["features"]}
    )
    (exit_,) = s["decoder"].run(["exit"], {"latent": latent, "z": inputs["z"]})
    np.testing.assert_allclose(latent, want["latent"], rtol=0, atol=1e-5)
    np.testing.assert_allclose(absorption, want["absorption"], rtol=0, atol=1e-5)
    # The decoder fed ORT's own latent: end to end, as the renderer runs it.
    np.testing.assert_allclose(exit_, want["exit"], rtol=0, atol=1e-5)
    assert np.abs(want["exit"]).max() > 0.5  # not a trivially small output


def test_batch_dimension_is_dynamic(trained):
    s = sessions(trained["models"])
    for graph, names in (("features", ["features"]), ("decoder", ["latent", "z"])):
        for inp in s[graph].get_inputs():
            assert inp.shape[0] == "B", (graph, inp.name, inp.shape)
    for b in (1, 3, 257):
        features = np.zeros((b, 23), np.float32)
        latent, absorption = s["features"].run(None, {"features": features})
        assert latent.shape == (b, 64) and absorption.shape == (b, 1)
        (exit_,) = s["decoder"].run(None, {"latent": latent, "z": np.zeros((b, 4), np.float32)})
        assert exit_.shape == (b, 3)


def test_initializers_have_the_documented_names(trained):
    ckpt = checkpoint_lib.load_checkpoint(trained["checkpoint"])
    named = model_lib.named_arrays(ckpt.params)
    for file, nets, extra in (
        ("features.onnx", ("feature_net", "absorption_net"), ("features.mean", "features.std")),
        ("decoder.onnx", ("decoder",), ("exit.mean", "exit.std")),
    ):
        graph = onnx.load(str(trained["models"] / file)).graph
        inits = {i.name: onnx.numpy_helper.to_array(i) for i in graph.initializer}
        ours = {k for k in inits if "." in k}
        assert ours == {k for k in named if k.split(".")[0] in nets} | set(extra)
        for name in ours - set(extra):
            np.testing.assert_array_equal(inits[name], named[name])  # [in, out], as trained
        # The standardisation is the graph's first op.
        assert (graph.node[0].op_type, list(graph.node[0].input)) == (
            ("Sub", ["features", "features.mean"])
            if file == "features.onnx"
            else ("Concat", ["latent", "z"])
        )


def test_metadata_round_trip(trained):
    models = trained["models"]
    meta, params, stats = folder_lib.load_exported(models)
    ckpt = checkpoint_lib.load_checkpoint(trained["checkpoint"])
    # Parameters rebuilt from the ONNX initializers by the names in model.json are the checkpoint's.
    for net in ("feature_net", "absorption_net", "decoder"):
        for a, b in zip(params[net], ckpt.params[net], strict=True):
            np.testing.assert_array_equal(a.weight, b.weight)
            np.testing.assert_array_equal(a.bias, b.bias)
    assert [layer["activation"] for layer in meta["networks"]["decoder"]["layers"]] == [
        "relu",
        "relu",
        "relu",
        "linear",
    ]
    assert [layer["activation"] for layer in meta["networks"]["absorption_net"]["layers"]] == [
        "relu",
        "sigmoid",
    ]
    assert meta["networks"]["decoder"]["layers"][0]["weight_shape"] == [68, 64]
    s = ckpt.meta["standardization"]
    np.testing.assert_array_equal(stats.feature_std, np.float32(s["feature_std"]))
    np.testing.assert_array_equal(stats.exit_mean, np.float32(s["exit_mean"]))
    assert meta["latent_features"] == 64 and meta["latent_z"] == 4
    assert meta["features"]["names"][20:] == ["albedo_eff", "g", "eta_feature"]
    assert meta["graphs"]["features"]["outputs"] == [
        {"name": "latent", "shape": ["B", 64], "dtype": "float32"},
        {"name": "absorption", "shape": ["B", 1], "dtype": "float32"},
    ]
    manifest_sha = hashlib.sha256((trained["data"] / "manifest.json").read_bytes()).hexdigest()
    assert meta["training"]["manifest_sha256"] == manifest_sha
    assert meta["training"]["steps"] == 60 and meta["training"]["validation"]["step"] == 60
    assert meta["training"]["objective"] == {"kind": "vae", "samples": 8}
    assert meta["training"]["batch_unit"] == "exit"
    assert "recipe" not in meta["training"] and "recipe" not in ckpt.meta  # no --config: nothing recorded
    validation = meta["training"]["validation"]
    assert validation["exit_mse"] > 0 and validation["energy_score"] > 0  # VAE validation scores samples too
    for name, sha in meta["files_sha256"].items():
        assert hashlib.sha256((models / name).read_bytes()).hexdigest() == sha


def test_energy_objective_exports_strict_json(trained, tmp_path):
    # Terms the energy objective does not compute (exit MSE) are null, not NaN: model.json stays JSON.
    out = tmp_path / "run"
    loop_lib.train(
        loop_lib.TrainOptions(
            data=trained["data"], out=out, steps=20, batch=8, batch_unit="config", val_every=10,
            progress=False, objective=losses_lib.Objective("energy", 4),
        )
    )  # fmt: skip
    export_lib.export(out / "checkpoint.npz", tmp_path / "models")

    def refuse(constant):
        raise ValueError(f"model.json holds {constant}")

    meta = json.loads((tmp_path / "models" / "model.json").read_text(), parse_constant=refuse)
    assert meta["training"]["objective"] == {"kind": "energy", "samples": 4}
    assert meta["training"]["batch"] == 8 and meta["training"]["batch_unit"] == "config"
    assert meta["training"]["validation"]["exit_mse"] is None
    assert meta["training"]["validation"]["energy_score"] > 0


def test_parity_npz_reproduces(trained):
    models = trained["models"]
    with np.load(models / "parity.npz") as f:
        parity = {k: f[k] for k in f.files}
    meta = json.loads((models / "model.json").read_text())
    assert {k: list(v.shape) for k, v in parity.items()} == meta["parity"]["arrays"]
    assert all(v.dtype == np.float32 for v in parity.values())
    ckpt = checkpoint_lib.load_checkpoint(trained["checkpoint"])
    want = reference(ckpt, parity["features"], parity["z"])
    for k in ("latent", "absorption", "exit"):
        np.testing.assert_allclose(parity[k], want[k], rtol=0, atol=1e-6)
    # The surface steps that model.json prescribes, on the parity exits (what Rust checks).
    assert meta["surface"]["steps"] == 2 and meta["surface"]["damping"] == model_lib.SURFACE_DAMPING
    stepped = model_lib.project_to_surface(parity["features"][:, :20], parity["exit"], 2)
    np.testing.assert_allclose(parity["surface_exit"], stepped, rtol=0, atol=1e-6)
    assert np.abs(parity["surface_exit"] - parity["exit"]).max() > 1e-2
    s = sessions(models)
    latent, absorption = s["features"].run(None, {"features": parity["features"]})
    (exit_,) = s["decoder"].run(None, {"latent": parity["latent"], "z": parity["z"]})
    for have, k in ((latent, "latent"), (absorption, "absorption"), (exit_, "exit")):
        np.testing.assert_allclose(have, parity[k], rtol=0, atol=1e-5)
    # The inputs sit in the training range, with c1 = 0 as in real data.
    stats = ckpt.meta["dataset_statistics"]["features"]
    assert np.all(parity["features"] >= np.float32(stats["min"])) and np.all(
        parity["features"] <= np.float32(stats["max"])
    )
    assert not parity["features"][:, 0].any()


@pytest.fixture()
def model_copy(trained, tmp_path):
    dst = tmp_path / "models"
    shutil.copytree(trained["models"], dst)
    return dst


def edit_json(path: Path, fn) -> None:
    meta = json.loads(path.read_text())
    fn(meta)
    path.write_text(json.dumps(meta))


def test_mismatched_layer_shape_is_refused(model_copy):
    edit_json(
        model_copy / "model.json",
        lambda m: m["networks"]["decoder"]["layers"][0].update(weight_shape=[67, 64]),
    )
    with pytest.raises(
        folder_lib.ModelMismatchError,
        match=r"decoder\.onnx: initializer decoder\.0\.weight is float32 \[68, 64\]; model\.json says float32 \[67, 64\]",
    ):
        folder_lib.read_metadata(model_copy)


def test_missing_initializer_is_refused(model_copy):
    path = model_copy / "features.onnx"
    proto = onnx.load(str(path))
    for init in proto.graph.initializer:
        if init.name == "absorption_net.1.bias":
            init.name = "renamed"
    onnx.save(proto, str(path))
    with pytest.raises(
        folder_lib.ModelMismatchError,
        match=r"features\.onnx: no initializer absorption_net\.1\.bias",
    ):
        folder_lib.read_metadata(model_copy)


def test_mismatched_io_names_and_standardization_are_refused(model_copy):
    meta_path = model_copy / "model.json"
    original = meta_path.read_text()
    edit_json(meta_path, lambda m: m["graphs"]["decoder"]["outputs"][0].update(name="position"))
    with pytest.raises(folder_lib.ModelMismatchError, match=r"decoder\.onnx: graph outputs"):
        folder_lib.read_metadata(model_copy)
    meta_path.write_text(original)
    edit_json(meta_path, lambda m: m["standardization"]["features"]["mean"].__setitem__(3, 123.0))
    with pytest.raises(
        folder_lib.ModelMismatchError,
        match=r"features\.mean differs from standardization\.features\.mean",
    ):
        folder_lib.read_metadata(model_copy)
    meta_path.write_text(original)
    edit_json(meta_path, lambda m: m.update(version=99))
    with pytest.raises(folder_lib.ModelMismatchError, match="version 99"):
        folder_lib.read_metadata(model_copy)


def test_a_model_that_fails_verification_is_not_written(trained, tmp_path, monkeypatch):
    out = tmp_path / "models"
    shutil.copytree(trained["models"], out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    convert = graphs_lib.convert

    def broken_convert(graph, arrays, config):
        proto = convert(graph, arrays, config)
        if graph == "decoder":
            for init in proto.graph.initializer:
                if init.name == "decoder.3.bias":
                    value = onnx.numpy_helper.to_array(init) + np.float32(1e-3)
                    init.CopyFrom(onnx.numpy_helper.from_array(value, name=init.name))
        return proto

    monkeypatch.setattr(export_lib, "convert", broken_convert)
    with pytest.raises(graphs_lib.ExportError, match=r"onnxruntime and JAX disagree.*exit"):
        export_lib.export(trained["checkpoint"], out)
    assert {
        p.name: p.read_bytes() for p in out.iterdir()
    } == before  # untouched, no temp folder left


def test_surface_steps_override(trained, tmp_path):
    # --surface-steps sets the steps the model prescribes and the parity rows' surface_exit;
    # the training count stays on record. Beyond the renderer's limit nothing is written.
    out = tmp_path / "models"
    assert export_lib.main(["--checkpoint", str(trained["checkpoint"]), "--out", str(out), "--surface-steps", "5"]) == 0
    meta = json.loads((out / "model.json").read_text())
    assert meta["surface"]["steps"] == 5 and meta["surface"]["trained_steps"] == 2
    with np.load(out / "parity.npz") as f:
        coefficients = f["features"][:, : model_lib.NUM_COEFFICIENTS]
        stepped = model_lib.project_to_surface(coefficients, f["exit"], 5)
        np.testing.assert_allclose(f["surface_exit"], stepped, rtol=0, atol=1e-6)
        two = model_lib.project_to_surface(coefficients, f["exit"], 2)
        assert np.abs(f["surface_exit"] - two).max() > 1e-4
    refused = tmp_path / "refused"
    with pytest.raises(graphs_lib.ExportError, match="outside 0..16"):
        export_lib.export(trained["checkpoint"], refused, model_lib.MAX_SURFACE_STEPS + 1)
    assert not (refused / "model.json").exists()


def test_cli_exports(trained, tmp_path, capsys):
    # In-process main(): a subprocess would spend ~12 s importing jax2onnx's plugins again.
    out = tmp_path / "cli-models"
    assert export_lib.main(["--checkpoint", str(trained["checkpoint"]), "--out", str(out)]) == 0
    assert "max abs diff" in capsys.readouterr().out
    # Deterministic: the same checkpoint gives byte-identical graphs and equal parity arrays.
    for name in ("features.onnx", "decoder.onnx"):
        assert (out / name).read_bytes() == (trained["models"] / name).read_bytes()
    with np.load(out / "parity.npz") as a, np.load(trained["models"] / "parity.npz") as b:
        assert all(np.array_equal(a[k], b[k]) for k in b.files)
    assert export_lib.main(["--checkpoint", str(tmp_path / "missing.npz"), "--out", str(out)]) == 1
    assert "cannot read checkpoint" in capsys.readouterr().err
    # A file that is no archive, and an archive that is no checkpoint, say which.
    (tmp_path / "text.npz").write_text("not an archive")
    assert export_lib.main(["--checkpoint", str(tmp_path / "text.npz"), "--out", str(out)]) == 1
    assert "text.npz: cannot read checkpoint (not an .npz archive)" in capsys.readouterr().err
    assert export_lib.main(["--checkpoint", str(out / "parity.npz"), "--out", str(out)]) == 1
    assert "parity.npz: not a checkpoint of train.py" in capsys.readouterr().err


def test_a_run_with_a_moving_average_exports_the_average(trained, tmp_path):
    opts = dict(steps=3, batch=64, ema=0.5, model=model_lib.ModelConfig(surface_steps=2), progress=False)
    loop_lib.train(loop_lib.TrainOptions(data=trained["data"], out=tmp_path / "run", **opts))
    ckpt = checkpoint_lib.load_checkpoint(tmp_path / "run" / "checkpoint.npz")
    export_lib.export(tmp_path / "run" / "checkpoint.npz", tmp_path / "models")
    meta, params, _ = folder_lib.load_exported(tmp_path / "models")
    assert meta["training"]["ema"] == 0.5
    nets = [net for graph in folder_lib.GRAPH_NETS.values() for net in graph]
    exported, average, last = (
        [np.asarray(x) for net in nets for x in jax.tree_util.tree_leaves(p[net])] for p in (params, ckpt.ema, ckpt.params)
    )
    for a, b in zip(exported, average, strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in zip(exported, last))


def test_a_run_starts_from_an_exported_model(trained, tmp_path):
    # The ONNX initializers are the parameters: a run --init from the model folder starts
    # where the checkpoint ended (the encoder, which is not exported, starts fresh).
    tiny = step_lib.Schedule(lr=1e-12)
    opts = dict(steps=1, batch=64, schedule=tiny, model=model_lib.ModelConfig(surface_steps=2), progress=False)
    state, _ = loop_lib.train(
        loop_lib.TrainOptions(data=trained["data"], out=tmp_path / "run", init=trained["models"], **opts)
    )
    ckpt = checkpoint_lib.load_checkpoint(trained["checkpoint"])
    for net in ("feature_net", "absorption_net", "decoder"):
        for a, b in zip(jax.tree_util.tree_leaves(ckpt.params[net]), jax.tree_util.tree_leaves(state.params[net]), strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    run = checkpoint_lib.load_checkpoint(tmp_path / "run" / "checkpoint.npz").meta["run"]
    assert run["init"]["step"] == ckpt.step == 60
    other = synthetic.write_dataset(tmp_path / "other", synthetic.SyntheticSpec(shards=2, configs_per_shard=64, seed=1))
    with pytest.raises(ValueError, match="other data"):
        loop_lib.train(loop_lib.TrainOptions(data=other, out=tmp_path / "other-run", init=trained["models"], **opts))
    wide = dict(opts, model=model_lib.ModelConfig(feature_widths=(64, 64, 32)))
    with pytest.raises(ValueError, match="other networks"):
        loop_lib.train(loop_lib.TrainOptions(data=trained["data"], out=tmp_path / "wide", init=trained["models"], **wide))
