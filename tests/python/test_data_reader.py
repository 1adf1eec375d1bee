"""jax_train/data.py: reading `sss gen-data` output, batch order, and refusing bad data."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from jax_train import data as data_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402
from jax_train import synthetic  # noqa: E402


@pytest.fixture(scope="module")
def gen_data(sss_bin, tmp_path_factory) -> Path:
    """A real (tiny) data set with a validation split: 16 instances of 16 configs."""
    out = tmp_path_factory.mktemp("gen") / "data"
    subprocess.run(
        [str(sss_bin), "gen-data", "--configs", "256", "--seed", "3", "--configs-per-instance", "16",
         "--shard-configs", "128", "--threads", "2", "--out", str(out)],
        check=True, capture_output=True,
    )  # fmt: skip
    return out


@pytest.fixture()
def synth(tmp_path) -> Path:
    return synthetic.write_dataset(
        tmp_path / "synth", synthetic.SyntheticSpec(shards=2, configs_per_shard=32)
    )


def edit_manifest(root: Path, fn) -> None:
    path = root / "manifest.json"
    manifest = json.loads(path.read_text())
    fn(manifest)
    path.write_text(json.dumps(manifest))


def test_reads_gen_data_output(gen_data):
    ds = data_lib.load_dataset(gen_data)
    m = ds.manifest
    assert ds.train.size == m["counts"]["train_samples"] > 0
    assert ds.validation.size == m["counts"]["validation_samples"] > 0
    assert ds.train.features.shape == (ds.train.size, 23) and ds.train.features.dtype == np.float32
    assert ds.train.exits.shape == (ds.train.size, 3)
    assert ds.validation.absorption.shape == (ds.validation.size,)
    assert len(ds.manifest_sha256) == 64


def test_standardization_is_the_training_split_statistics(gen_data):
    ds = data_lib.load_dataset(gen_data)
    stats = ds.standardization
    train = ds.manifest["statistics"]["train"]
    np.testing.assert_array_equal(stats.feature_mean, np.float32(train["features"]["mean"]))
    assert train["features"]["std"][0] == 0 and stats.feature_std[0] == 1  # c1 is always 0
    # c3 is 0 too in the normal-aligned frame (up to rounding of the rotation)
    assert ds.manifest["version"] == 2 and train["features"]["std"][2] < 1e-12 and stats.feature_std[2] == 1
    np.testing.assert_array_equal(stats.feature_std[3:], np.float32(train["features"]["std"][3:]))
    np.testing.assert_array_equal(stats.feature_std[1], np.float32(train["features"]["std"][1]))
    np.testing.assert_array_equal(stats.exit_std, np.float32(train["exits"]["std"]))
    # The manifest's statistics are those of the training rows, not of all rows.
    np.testing.assert_allclose(
        ds.train.features.mean(0, dtype=np.float64), train["features"]["mean"], atol=1e-5
    )
    np.testing.assert_allclose(
        ds.train.exits.std(0, dtype=np.float64), train["exits"]["std"], rtol=1e-4
    )
    everything = np.concatenate([ds.train.exits, ds.validation.exits]).mean(0, dtype=np.float64)
    assert not np.allclose(everything, train["exits"]["mean"], atol=1e-5)
    back = data_lib.Standardization.from_json(json.loads(json.dumps(stats.to_json())))
    for a, b in zip(back, stats):
        np.testing.assert_array_equal(a, b)


def test_batch_order_is_a_function_of_seed_and_step(synth):
    split = data_lib.load_dataset(synth).train
    a = data_lib.BatchStream(split, seed=7, batch_size=50)
    b = data_lib.BatchStream(split, seed=7, batch_size=50)
    bpe = a.order.batches_per_epoch
    assert bpe == split.size // 50
    for step in (0, 1, bpe - 1, bpe, 3 * bpe + 2):
        # b jumps straight to the step (as a resumed run does); a walks through epochs.
        for s in range(step + 1):
            batch = a.batch(s)
        for x, y in zip(batch, b.batch(step)):
            np.testing.assert_array_equal(x, y)
    # One epoch visits distinct rows, and the next epoch is a different permutation.
    perm = a.order.permutation(0)
    assert np.unique(perm).size == split.size
    assert not np.array_equal(perm, a.order.permutation(1))
    assert not np.array_equal(perm, data_lib.BatchOrder(8, 50, split.size).permutation(0))
    assert a.order.position(2 * bpe + 3) == (2, 3)


def test_group_by_config_holds_each_configs_exits_together(gen_data):
    split = data_lib.load_dataset(gen_data).train
    grouped = data_lib.group_by_config(split)
    configs = np.unique(split.config)
    assert grouped.size == configs.size and grouped.count.sum() == split.size
    assert grouped.exits.shape == (configs.size, 16, 3) and grouped.count.max() == 16
    for c, index in enumerate(split.config[np.r_[True, split.config[1:] != split.config[:-1]]]):
        rows = split.config == index
        n = int(grouped.count[c])
        assert n == rows.sum()
        np.testing.assert_array_equal(grouped.exits[c, :n], split.exits[rows])
        assert not grouped.exits[c, n:].any()  # padding
        assert (split.features[rows] == grouped.features[c]).all()
        assert (split.absorption[rows] == grouped.absorption[c]).all()
    # Batches of whole configs, in the same (seed, step) order as rows.
    batch = data_lib.BatchStream(grouped, seed=1, batch_size=8).batch(3)
    assert isinstance(batch, data_lib.ConfigBatch) and batch.exits.shape == (8, 16, 3)
    # Rows of a config that are not consecutive are not gen-data's output.
    swapped = data_lib.Split(*(a[np.r_[0, 16, 1:16, 17:split.size]] for a in split))
    with pytest.raises(data_lib.DataError, match="not consecutive"):
        data_lib.group_by_config(swapped)
    with pytest.raises(data_lib.DataError, match="no rows"):
        data_lib.group_by_config(data_lib.Split(*(a[:0] for a in split)))
    with pytest.raises(data_lib.DataError, match=f"holds {grouped.size} configs, fewer than one batch"):
        data_lib.BatchStream(grouped, 0, grouped.size + 1)


def test_too_small_split_is_refused(synth):
    split = data_lib.load_dataset(synth).train
    with pytest.raises(data_lib.DataError, match=f"holds {split.size} samples, fewer than one batch"):
        data_lib.BatchStream(split, 0, split.size + 1)


def test_fixed_batches_cover_the_split(synth):
    val = data_lib.load_dataset(synth).validation
    batches = data_lib.fixed_batches(val, 16, 10_000)
    assert len(batches) == val.size // 16
    assert all(b.features.shape == (16, 23) for b in batches)
    assert len(data_lib.fixed_batches(val, 16, 40)) == 2


def test_wrong_version_is_refused(synth):
    edit_manifest(synth, lambda m: m.update(version=3))
    with pytest.raises(data_lib.DataError, match=r"manifest version 3; this reader reads \[1, 2\]"):
        data_lib.load_dataset(synth)


def test_wrong_feature_layout_is_refused(synth):
    def swap(m):
        names = m["layout"]["features"]
        names[20], names[21] = names[21], names[20]

    edit_manifest(synth, swap)
    with pytest.raises(data_lib.DataError, match="layout.features"):
        data_lib.load_dataset(synth)


def test_missing_statistics_are_refused(synth):
    edit_manifest(synth, lambda m: m["statistics"]["train"]["exits"].update(std=[1.0, 1.0]))
    with pytest.raises(
        data_lib.DataError, match=r"statistics\.train\.exits\.std must be 3 finite numbers"
    ):
        data_lib.load_dataset(synth)


def test_sample_count_mismatch_names_the_shard(synth):
    edit_manifest(synth, lambda m: m["shards"][1].update(samples=m["shards"][1]["samples"] + 1))
    with pytest.raises(
        data_lib.DataError, match=r"^shard-00001: features\.npy has 512 rows; the manifest says 513"
    ):
        data_lib.load_dataset(synth)


def test_split_count_mismatch_names_the_shard(synth):
    edit_manifest(synth, lambda m: m["shards"][0].update(validation_samples=0))
    with pytest.raises(
        data_lib.DataError,
        match=r"^shard-00000: split\.npy has \d+ validation_samples; the manifest says 0",
    ):
        data_lib.load_dataset(synth)


def test_corrupt_array_file_names_the_shard(synth):
    (synth / "shard-00001" / "exits.npy").write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(data_lib.DataError, match=r"^shard-00001: cannot read exits\.npy"):
        data_lib.load_dataset(synth)


def test_truncated_array_file_names_the_shard(synth):
    path = synth / "shard-00000" / "features.npy"
    path.write_bytes(path.read_bytes()[:-100])
    with pytest.raises(data_lib.DataError, match=r"^shard-00000: cannot read features\.npy"):
        data_lib.load_dataset(synth)


def test_wrong_dtype_or_shape_names_the_shard(synth):
    path = synth / "shard-00000" / "exits.npy"
    np.save(path, np.load(path).astype(np.float64))
    with pytest.raises(
        data_lib.DataError, match=r"^shard-00000: exits\.npy has dtype float64; expected float32"
    ):
        data_lib.load_dataset(synth)
    np.save(path, np.zeros((512, 2), np.float32))
    with pytest.raises(
        data_lib.DataError,
        match=r"^shard-00000: exits\.npy has shape \(512, 2\); expected \('n', 3\)",
    ):
        data_lib.load_dataset(synth)


def test_missing_shard_folder_is_refused(synth):
    shutil.rmtree(synth / "shard-00001")
    with pytest.raises(data_lib.DataError, match="shard-00001: listed in the manifest"):
        data_lib.load_dataset(synth)


@pytest.mark.parametrize("file", ["features.npy", "exits.npy", "absorption.npy"])
def test_non_finite_rows_name_the_shard_and_row(synth, file):
    path = synth / "shard-00001" / file
    array = np.load(path)
    array[17] = np.nan
    array[40] = np.inf
    np.save(path, array)
    with pytest.raises(
        data_lib.DataError,
        match=rf"^shard-00001: 2 row\(s\) with non-finite values in {file} \(first: row 17\)",
    ):
        data_lib.load_dataset(synth)


def test_bad_split_codes_and_absorption_are_refused(synth):
    path = synth / "shard-00000" / "split.npy"
    split = np.load(path)
    split[3] = 2
    np.save(path, split)
    with pytest.raises(data_lib.DataError, match="shard-00000: split.npy holds codes other than 0"):
        data_lib.load_dataset(synth)
    split[3] = 0
    np.save(path, split)
    path = synth / "shard-00001" / "absorption.npy"
    np.save(path, np.load(path) + 1.0)
    with pytest.raises(
        data_lib.DataError, match=r"shard-00001: absorption.npy has values outside \[0, 1\]"
    ):
        data_lib.load_dataset(synth)


def test_statistics_count_must_match_the_training_rows(synth):
    edit_manifest(synth, lambda m: m["statistics"]["train"]["features"].update(count=3))
    with pytest.raises(data_lib.DataError, match="statistics.train count 3"):
        data_lib.load_dataset(synth)


def test_an_evaluation_set_loads_but_does_not_train(tmp_path):
    root = synthetic.write_dataset(
        tmp_path / "eval",
        synthetic.SyntheticSpec(shards=1, configs_per_shard=8, validation_every=1),
    )
    ds = data_lib.load_dataset(root)
    assert ds.train.size == 0 and ds.validation.size == 128
    from jax_train import loop as loop_lib

    with pytest.raises(data_lib.DataError, match="the training split is empty"):
        loop_lib.train(
            loop_lib.TrainOptions(data=root, out=tmp_path / "run", steps=1, progress=False)
        )


def eval_set(sss_bin, out: Path, seed: int) -> Path:
    """A tiny evaluation set: 10 instances of 4 configs."""
    subprocess.run(
        [str(sss_bin), "gen-data", "--evaluation", "--configs", "40", "--seed", str(seed),
         "--configs-per-instance", "4", "--shard-configs", "40", "--exits", "4", "--absorption-paths", "16",
         "--threads", "2", "--out", str(out)],
        check=True, capture_output=True,
    )  # fmt: skip
    return out


def test_training_instances_are_recognised_in_a_set_of_the_same_seed(gen_data, sss_bin, tmp_path):
    trained_on = data_lib.training_instances(gen_data)
    # 16 instances, every 10th (index 9) held out for validation.
    assert len(trained_on) == 15
    same_seed = data_lib.instance_descriptions(eval_set(sss_bin, tmp_path / "same", 3) / "shard-00000")
    assert sorted(same_seed) == list(range(10))
    assert [same_seed[i] in trained_on for i in range(10)] == [True] * 9 + [False]
    other_seed = data_lib.instance_descriptions(eval_set(sss_bin, tmp_path / "other", 4) / "shard-00000")
    assert not any(d in trained_on for d in other_seed.values())


def test_missing_or_malformed_instances_name_the_file(gen_data, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(gen_data, root)
    (root / "shard-00001" / "instances.tsv").write_text("7\tsphere:r=1\t[1]\nnot a line\n")
    with pytest.raises(data_lib.DataError, match=r"shard-00001/instances.tsv:2"):
        data_lib.training_instances(root)
    (root / "shard-00001" / "instances.tsv").unlink()
    with pytest.raises(data_lib.DataError, match=r"shard-00001/instances.tsv: cannot read"):
        data_lib.training_instances(root)


def _eval_set(sss_bin, out: Path, frame: str) -> Path:
    subprocess.run(
        [str(sss_bin), "gen-data", "--evaluation", "--configs", "32", "--seed", "5", "--exits", "32",
         "--absorption-paths", "32", "--configs-per-instance", "8", "--shard-configs", "32",
         "--threads", "2", "--frame", frame, "--out", str(out)],
        check=True, capture_output=True,
    )  # fmt: skip
    return out


def test_the_frames_differ_by_a_rotation_about_z(sss_bin, tmp_path):
    """Both frames of the same configs: z-only terms agree, the normal frame has c3 = 0,
    c2 >= 0 and the same tangential gradient length, and exits lie on P = 0 in each;
    bench/evaluation.py refuses the authors' frame for a normal-frame model."""
    normal = _eval_set(sss_bin, tmp_path / "normal", "normal")
    authors = _eval_set(sss_bin, tmp_path / "authors", "authors")
    sets = {}
    for root, version in ((normal, 2), (authors, 1)):
        assert data_lib.read_manifest(root)[0]["version"] == version
        shard = root / "shard-00000"
        features, exits = np.load(shard / "features.npy"), np.load(shard / "exits.npy")
        index = np.load(shard / "config_index.npy")
        first = np.searchsorted(index, np.unique(index))
        sets[version] = (features, exits, first)
        # Exits lie on the cubic's zero set (the tracer's roots, stored in f32).
        with jax.enable_x64(True):
            p, _ = model_lib.cubic(features[:, :20].astype(np.float64), exits.astype(np.float64))
        assert np.max(np.abs(np.asarray(p))) < 1e-3
    fn, _, first_n = sets[2]
    fa, _, first_a = sets[1]
    cn, ca = fn[first_n], fa[first_a]
    assert len(cn) == len(ca) == 32
    np.testing.assert_array_equal(cn[:, 20:], ca[:, 20:])  # material
    for k in (0, 3, 9, 19):  # 1, z, z^2, z^3: unchanged by a rotation about z
        np.testing.assert_allclose(cn[:, k], ca[:, k], rtol=0, atol=1e-5)
    assert np.max(np.abs(cn[:, 2])) < 1e-6 and np.min(cn[:, 1]) > 0
    np.testing.assert_allclose(cn[:, 1], np.hypot(ca[:, 1], ca[:, 2]), rtol=0, atol=1e-5)

    from bench import evaluation

    assert len(list(evaluation.load_eval_set(normal, "normal"))) == 32
    assert len(list(evaluation.load_eval_set(authors, "authors"))) == 32
    with pytest.raises(SystemExit, match="authors frame; the model reads the normal frame"):
        next(evaluation.load_eval_set(authors, "normal"))
