"""jax_train/train.py: learning a known answer, exact resumption, outputs and the CLI."""

from __future__ import annotations

import csv
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from jax_train import checkpoint as checkpoint_lib  # noqa: E402
from jax_train import data as data_lib  # noqa: E402
from jax_train import loop as loop_lib  # noqa: E402
from jax_train import losses as losses_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402
from jax_train import step as step_lib  # noqa: E402
from jax_train import synthetic  # noqa: E402
from jax_train import train as train_lib  # noqa: E402

PYTHON = sys.executable
# Each train() call builds new closures and so compiles its step again; the
# persistent cache turns the repeats (same data, same shapes: same HLO) and
# the CLI subprocesses into cache hits.
JAX_CACHE = REPO / "target" / "jax-compilation-cache"
jax.config.update("jax_compilation_cache_dir", str(JAX_CACHE))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


@pytest.fixture(scope="module")
def sphere(tmp_path_factory):
    """Exits on a sphere of radius 2, absorption 0.25 + 0.5 alpha_eff'; 8192 configs x 2 exits."""
    spec = synthetic.SyntheticSpec(shards=2, configs_per_shard=4096, exits_per_config=2, radius=2.0)
    return spec, synthetic.write_dataset(tmp_path_factory.mktemp("sphere") / "data", spec)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """A few hundred samples: many epochs in few steps."""
    return synthetic.write_dataset(
        tmp_path_factory.mktemp("small") / "data",
        synthetic.SyntheticSpec(shards=2, configs_per_shard=40, exits_per_config=8),
    )


def options(data: Path, out: Path, steps: int, **kw) -> loop_lib.TrainOptions:
    kw.setdefault("progress", False)
    return loop_lib.TrainOptions(data=data, out=out, steps=steps, **kw)


def test_learns_the_known_answer(sphere, tmp_path):
    spec, root = sphere
    state, history = loop_lib.train(
        options(root, tmp_path / "run", 1000, batch=256, val_every=1000)
    )
    val = [r for r in history if r["split"] == "validation"]
    train_rows = [r for r in history if r["split"] == "train"]
    assert train_rows[-1]["loss"] < 0.2 * train_rows[0]["loss"]
    assert val[-1]["step"] == 1000

    ds = data_lib.load_dataset(root)
    s, v = ds.standardization, ds.validation  # held-out configs
    latent = model_lib.feature_net(
        state.params, losses_lib.standardize(v.features, s.feature_mean, s.feature_std)
    )
    absorption = np.asarray(model_lib.absorption_net(state.params, latent))[:, 0]
    error = np.abs(absorption - synthetic.true_absorption(v.features, spec))
    assert error.mean() < 0.02 and error.max() < 0.1, (error.mean(), error.max())

    # Render-time sampling: z ~ N(0, I) through the decoder lands near the sphere.
    z = jax.random.normal(jax.random.key(5), (v.size, 4))
    exits = np.asarray(model_lib.decoder(state.params, latent, z)) * s.exit_std + s.exit_mean
    radius = np.linalg.norm(exits, axis=1)
    assert abs(np.median(radius) - spec.radius) < 0.15 * spec.radius, np.median(radius)
    assert np.linalg.norm(exits.mean(0)) < 0.25 * spec.radius
    # Reconstructions through the encoder's mean are much tighter.
    exits_std = losses_lib.standardize(v.exits, s.exit_mean, s.exit_std)
    mean, _ = model_lib.encoder(state.params, exits_std, latent)
    recon = np.asarray(model_lib.decoder(state.params, latent, mean)) * s.exit_std + s.exit_mean
    assert np.median(np.linalg.norm(recon - v.exits, axis=1)) < 0.1 * spec.radius


def sphere_score_floor(ds: data_lib.Dataset, spec: synthetic.SyntheticSpec) -> float:
    """The score of the true distribution (uniform on the sphere) on the validation exits."""
    s, v = ds.standardization, ds.validation
    true = np.random.default_rng(0).standard_normal((v.size, 8, 3))
    true *= spec.radius / np.linalg.norm(true, axis=-1, keepdims=True)
    return float(np.mean(losses_lib.energy_score(
        jnp.asarray((true - s.exit_mean) / s.exit_std, jnp.float32),
        losses_lib.standardize(jnp.asarray(v.exits), s.exit_mean, s.exit_std),
    )))  # fmt: skip


@pytest.mark.parametrize("unit, configs_per_shard, batch", [("exit", 512, 256), ("config", 2048, 32)])
def test_energy_objective_samples_the_known_answer(tmp_path, unit, configs_per_shard, batch):
    # Without an encoder: the score of prior draws alone puts them on the sphere, uniformly.
    # 16 exits per config, so that the decoder cannot memorise each config's exits. Whole
    # configs (32 of them, 512 exits against 256 draws a batch) need more configs: a batch
    # sees 16 times the exits per draw, and 1024 configs would be memorised in these steps.
    spec = synthetic.SyntheticSpec(shards=2, configs_per_shard=configs_per_shard, exits_per_config=16, radius=2.0)
    root = synthetic.write_dataset(tmp_path / "data", spec)
    objective = losses_lib.Objective("energy", samples=8)
    state, history = loop_lib.train(
        options(root, tmp_path / "run", 2000, batch=batch, batch_unit=unit, val_every=1000, objective=objective)
    )
    ds = data_lib.load_dataset(root)
    s, v = ds.standardization, ds.validation
    floor = sphere_score_floor(ds, spec)
    train_rows = [r for r in history if r["split"] == "train"]
    val = [r for r in history if r["split"] == "validation"]
    assert train_rows[0]["energy_score"] > floor + 0.05
    assert val[-1]["energy_score"] < floor + 0.03, (val[-1]["energy_score"], floor)

    latent = model_lib.feature_net(
        state.params, losses_lib.standardize(v.features, s.feature_mean, s.feature_std)
    )
    z = jax.random.normal(jax.random.key(5), (v.size, 4))
    exits = np.asarray(model_lib.decoder(state.params, latent, z)) * s.exit_std + s.exit_mean
    radius = np.linalg.norm(exits, axis=1)
    assert abs(np.median(radius) - spec.radius) < 0.05 * spec.radius, np.median(radius)
    directions = exits / radius[:, None]
    assert np.linalg.norm(directions.mean(0)) < 0.1  # uniform: mean of unit vectors ~ 0
    absorption = np.asarray(model_lib.absorption_net(state.params, latent))[:, 0]
    assert np.abs(absorption - synthetic.true_absorption(v.features, spec)).mean() < 0.03


def test_surface_steps_land_samples_on_the_polynomial(tmp_path):
    # The features carry the cubic of the sphere the exits lie on: after training with
    # two surface steps, every draw sits on the sphere, spread uniformly over it.
    spec = synthetic.SyntheticSpec(
        shards=2, configs_per_shard=256, exits_per_config=16, radius=2.0, sphere_polynomial=True
    )
    root = synthetic.write_dataset(tmp_path / "data", spec)
    objective = losses_lib.Objective("energy", samples=8)
    stepped = model_lib.ModelConfig(surface_steps=2)
    state, history = loop_lib.train(
        options(root, tmp_path / "run", 800, batch=256, val_every=800, objective=objective, model=stepped)
    )
    ds = data_lib.load_dataset(root)
    s, v = ds.standardization, ds.validation
    latent = model_lib.feature_net(
        state.params, losses_lib.standardize(v.features, s.feature_mean, s.feature_std)
    )
    z = jax.random.normal(jax.random.key(5), (v.size, 4))
    decoded = np.asarray(model_lib.decoder(state.params, latent, z)) * s.exit_std + s.exit_mean
    exits = np.asarray(model_lib.project_to_surface(v.features[:, :20], decoded, 2))
    radius = np.linalg.norm(exits, axis=1)
    assert np.percentile(np.abs(radius - spec.radius), 90) < 0.01 * spec.radius
    assert np.linalg.norm((exits / radius[:, None]).mean(0)) < 0.1
    # The validation score is the loss's own, surface steps included.
    rows = [r for r in history if r["split"] == "train"]
    assert rows[-1]["energy_score"] < rows[0]["energy_score"]


def _leaves(state: step_lib.TrainState) -> list[np.ndarray]:
    trees = (state.params, state.opt_state, state.ema)
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(trees)] + [np.asarray(jax.random.key_data(state.key))]


@pytest.mark.parametrize(
    ("unit", "ema", "mirror"), [("exit", None, False), ("config", None, False), ("exit", 0.9, False), ("config", None, True)]
)
def test_resume_is_bit_for_bit(small, tmp_path, unit, ema, mirror):
    # 40 steps of batch 64 over 512 training rows (or 5 of the 64 training configs of
    # 8 exits): the break at step 13 is mid-epoch.
    common = dict(batch=64, val_every=10, log_every=5, checkpoint_minutes=60.0, ema=ema, mirror=mirror)
    if unit == "config":
        common.update(batch=5, batch_unit=unit, objective=losses_lib.Objective("energy", 4))
    whole, whole_history = loop_lib.train(options(small, tmp_path / "whole", 40, **common))
    loop_lib.train(options(small, tmp_path / "split", 13, **common))
    resumed, resumed_history = loop_lib.train(
        options(small, tmp_path / "split", 40, resume=True, **common)
    )
    assert resumed.step == whole.step == 40
    for a, b in zip(_leaves(whole), _leaves(resumed), strict=True):
        np.testing.assert_array_equal(a, b)
    # The logged numbers agree too (validation rows at 10, 20, 30, 40 and the end).
    pick = lambda h: [
        (r["step"], r["split"], r["loss"]) for r in h if r["step"] % 10 == 0
    ]  # noqa: E731
    assert pick(resumed_history) == pick(whole_history)
    # The checkpoint holds the final state exactly.
    ckpt = checkpoint_lib.load_checkpoint(tmp_path / "split" / "checkpoint.npz")
    restored = checkpoint_lib.restore_state(ckpt, step_lib.make_optimizer(step_lib.Schedule()))
    for a, b in zip(_leaves(whole), _leaves(restored), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("unit", ["exit", "config"])
def test_mirror_flips_whole_rows_and_nothing_else(unit):
    rng = np.random.default_rng(3)
    features = rng.standard_normal((256, 23)).astype(np.float32)
    shape = (256, 8, 3) if unit == "config" else (256, 3)
    exits = rng.standard_normal(shape).astype(np.float32)
    absorption = rng.random(256).astype(np.float32)
    if unit == "config":
        batch = data_lib.ConfigBatch(features, exits, np.full(256, 8, np.float32), absorption)
    else:
        batch = data_lib.Batch(features, exits, absorption)
    out = step_lib.mirrored_rows(batch, jax.random.key(0))
    f, x = np.asarray(out.features), np.asarray(out.exits).reshape(256, -1, 3)
    flipped = ~np.isclose(f[:, 5], features[:, 5])  # c6, the xy coefficient
    # About half the rows, each either untouched or mirrored whole: the odd powers of y
    # (y, xy, yz, x^2 y, xyz, y^3, y z^2) and the exit's y negated, all else kept.
    assert 96 < flipped.sum() < 160
    odd_y = [2, 5, 8, 11, 14, 16, 18]
    want_f = features.copy()
    want_f[np.ix_(flipped, odd_y)] *= -1
    want_x = exits.reshape(256, -1, 3).copy()
    want_x[flipped, :, 1] *= -1
    np.testing.assert_array_equal(f, want_f)
    np.testing.assert_array_equal(x, want_x)
    np.testing.assert_array_equal(np.asarray(out.absorption), absorption)
    # The same key mirrors the same rows: applied twice, the batch comes back.
    again = step_lib.mirrored_rows(out, jax.random.key(0))
    np.testing.assert_array_equal(np.asarray(again.features), features)
    np.testing.assert_array_equal(np.asarray(again.exits), exits)


def test_ema_is_the_moving_average_and_what_the_run_produces(small, tmp_path):
    # Runs of 1, 2 and 3 steps with one seed give the iterates p1..p3 (runs are deterministic).
    decay = 0.5
    iterates = [model_lib.init_params(0, model_lib.ModelConfig())]
    for steps in (1, 2, 3):
        state, _ = loop_lib.train(options(small, tmp_path / f"s{steps}", steps, batch=64, ema=decay))
        iterates.append(state.params)
    # ema_3 = d^3 p0 + d^2 (1 - d) p1 + d (1 - d) p2 + (1 - d) p3
    shares = [decay**3, decay**2 * (1 - decay), decay * (1 - decay), 1 - decay]
    want = jax.tree_util.tree_map(lambda *p: sum(w * x for w, x in zip(shares, p)), *iterates)
    for a, b in zip(jax.tree_util.tree_leaves(want), jax.tree_util.tree_leaves(state.ema), strict=True):
        np.testing.assert_allclose(b, a, rtol=1e-6, atol=1e-7)
    assert state.model_params is state.ema
    # The checkpoint keeps both; evaluation, export and --init read the average.
    ckpt = checkpoint_lib.load_checkpoint(tmp_path / "s3" / "checkpoint.npz")
    assert ckpt.meta["run"]["ema"] == decay
    assert checkpoint_lib.params_sha256(ckpt.params) == checkpoint_lib.params_sha256(state.params)
    assert checkpoint_lib.params_sha256(ckpt.model_params) == checkpoint_lib.params_sha256(state.ema)
    loop_lib.train(options(small, tmp_path / "next", 1, batch=64, init=tmp_path / "s3" / "checkpoint.npz"))
    init = checkpoint_lib.load_checkpoint(tmp_path / "next" / "checkpoint.npz").meta["run"]["init"]
    assert init["params_sha256"] == checkpoint_lib.params_sha256(state.ema)
    # A run without the average cannot resume with one, and the flag is range-checked.
    with pytest.raises(ValueError, match=r"ema: checkpoint 0\.5, now None"):
        loop_lib.train(options(small, tmp_path / "s3", 4, batch=64, resume=True))
    for bad in ("0", "1", "1.5"):
        with pytest.raises(SystemExit):
            train_lib.parse_args(["--data", "d", "--out", "o", "--steps", "1", "--ema", bad])


def test_outputs_are_written_atomically(small, tmp_path):
    out = tmp_path / "run"
    _, history = loop_lib.train(options(small, out, 30, batch=64, val_every=10, log_every=10))
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.npz", "log.csv", "loss.png"]
    rows = list(csv.DictReader((out / "log.csv").open()))
    assert [(int(r["step"]), r["split"]) for r in rows] == [
        (10, "train"), (10, "validation"), (20, "train"), (20, "validation"), (30, "train"), (30, "validation")
    ]  # fmt: skip
    assert float(rows[0]["lr"]) == pytest.approx(1e-3)
    assert (out / "loss.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_resume_refuses_other_settings_and_overwrites(small, tmp_path):
    out = tmp_path / "run"
    loop_lib.train(options(small, out, 5, batch=64))
    with pytest.raises(ValueError, match="pass --resume"):
        loop_lib.train(options(small, out, 10, batch=64))
    with pytest.raises(ValueError, match=r"batch: checkpoint 64, now 32"):
        loop_lib.train(options(small, out, 10, batch=32, resume=True))
    with pytest.raises(ValueError, match=r"schedule\.lr: checkpoint 0\.001, now 0\.002"):
        loop_lib.train(
            options(small, out, 10, batch=64, resume=True, schedule=step_lib.Schedule(lr=2e-3))
        )


def test_loss_options_from_the_command_line(small, tmp_path):
    opts = train_lib.parse_args(["--data", "d", "--out", "o", "--steps", "1", "--exit-weight", "1000"])
    assert opts.weights == losses_lib.LossWeights(kl=1.0, exit=1000.0, absorption=5000.0)
    for flag, bad in (("--exit-weight", "0"), ("--lr", "nan"), ("--lr", "-1"), ("--lr", "inf")):
        with pytest.raises(SystemExit):
            train_lib.parse_args(["--data", "d", "--out", "o", "--steps", "1", flag, bad])
    out = tmp_path / "run"
    loop_lib.train(options(small, out, 2, batch=64))
    with pytest.raises(ValueError, match=r"weights\.exit: checkpoint 100\.0, now 1000\.0"):
        loop_lib.train(options(small, out, 4, batch=64, resume=True, weights=opts.weights))
    energy_args = lambda: ["--data", "d", "--out", "o", "--steps", "1", "--objective", "energy"]  # noqa: E731
    energy = train_lib.parse_args([*energy_args(), "--exit-samples", "4"])
    assert energy.objective == losses_lib.Objective("energy", 4)
    assert train_lib.parse_args([*energy_args(), "--batch-unit", "config"]).batch_unit == "config"
    with pytest.raises(SystemExit):  # the VAE scores one exit at a time
        train_lib.parse_args(["--data", "d", "--out", "o", "--steps", "1", "--batch-unit", "config"])
    limit = model_lib.MAX_SURFACE_STEPS
    stepped = ["--data", "d", "--out", "o", "--steps", "1", "--surface-steps", str(limit)]
    assert train_lib.parse_args(stepped).model.surface_steps == limit
    wide = train_lib.parse_args([*energy_args(), "--feature-widths", "128,128,64", "--decoder-widths", "128,96"]).model
    assert wide == model_lib.ModelConfig(feature_widths=(128, 128, 64), decoder_widths=(128, 96))
    for bad in ("", "64,0", "64;64", "x"):
        with pytest.raises(SystemExit):
            train_lib.parse_args([*energy_args(), "--decoder-widths", bad])
    for bad in (["--exit-samples", "1"], ["--objective", "flow"], ["--surface-steps", "-1"],
                ["--surface-steps", str(limit + 1)]):  # fmt: skip
        with pytest.raises(SystemExit):
            train_lib.parse_args(["--data", "d", "--out", "o", "--steps", "1", *bad])
    with pytest.raises(ValueError, match=r"objective\.kind: checkpoint 'vae', now 'energy'"):
        loop_lib.train(options(small, out, 4, batch=64, resume=True, objective=energy.objective))


def test_init_starts_a_new_run_from_another_runs_parameters(small, sphere, tmp_path):
    source = tmp_path / "source"
    first, _ = loop_lib.train(options(small, source, 10, batch=64))
    path = source / "checkpoint.npz"
    tiny = step_lib.Schedule(lr=1e-12)  # one Adam step moves each parameter by ~1e-12
    second, _ = loop_lib.train(options(small, tmp_path / "second", 1, batch=64, init=path, schedule=tiny))
    assert second.step == 1
    for a, b in zip(jax.tree_util.tree_leaves(first.params), jax.tree_util.tree_leaves(second.params), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    ckpt = checkpoint_lib.load_checkpoint(tmp_path / "second" / "checkpoint.npz")
    assert ckpt.meta["run"]["init"] == {"step": 10, "params_sha256": checkpoint_lib.params_sha256(first.params)}
    counts = [int(x) for x in jax.tree_util.tree_leaves(second.opt_state) if np.ndim(x) == 0]
    assert counts and set(counts) == {1}  # fresh step counts (Adam, schedule), not the source's 10
    # Resuming needs the same --init; a source with other networks or data is refused.
    with pytest.raises(ValueError, match=r"init: checkpoint \{'step': 10"):
        loop_lib.train(options(small, tmp_path / "second", 2, batch=64, schedule=tiny, resume=True))
    narrow = model_lib.ModelConfig(decoder_widths=(32, 32, 32))
    with pytest.raises(ValueError, match="other networks"):
        loop_lib.train(options(small, tmp_path / "narrow", 1, batch=64, init=path, model=narrow))
    with pytest.raises(ValueError, match="other data"):
        loop_lib.train(options(sphere[1], tmp_path / "other", 1, batch=64, init=path))
    # --init-other-data admits it, re-standardised: the same raw map to ~1e-5.
    folded, _ = loop_lib.train(
        options(sphere[1], tmp_path / "other", 1, batch=64, init=path, init_other_data=True, schedule=tiny)
    )
    old_stats = data_lib.load_dataset(small).standardization
    new_stats = data_lib.load_dataset(sphere[1]).standardization
    assert not np.allclose(old_stats.exit_std, new_stats.exit_std)
    rng = np.random.default_rng(3)
    raw = jnp.asarray(rng.normal(size=(256, 23)) * old_stats.feature_std + old_stats.feature_mean, jnp.float32)
    z = jnp.asarray(rng.normal(size=(256, 4)), jnp.float32)

    def raw_map(params, stats):
        latent = model_lib.feature_net(params, losses_lib.standardize(raw, stats.feature_mean, stats.feature_std))
        exits = model_lib.decoder(params, latent, z) * stats.exit_std + stats.exit_mean
        return latent, model_lib.absorption_net(params, latent), exits

    for a, b in zip(raw_map(first.params, old_stats), raw_map(folded.params, new_stats), strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=0, atol=2e-5)
    init = checkpoint_lib.load_checkpoint(tmp_path / "other" / "checkpoint.npz").meta["run"]["init"]
    assert init["manifest_sha256"] == data_lib.load_dataset(small).manifest_sha256
    # Surface steps have no parameters: a run with them starts from a run without.
    stepped = model_lib.ModelConfig(surface_steps=2)
    state, _ = loop_lib.train(options(small, tmp_path / "stepped", 1, batch=64, init=path, model=stepped, schedule=tiny))
    assert state.step == 1
    assert train_lib.parse_args(["--data", "d", "--out", "o", "--steps", "1", "--init", "c.npz"]).init == Path("c.npz")


def test_checkpoint_with_wrong_shapes_is_refused(small, tmp_path):
    out = tmp_path / "run"
    loop_lib.train(options(small, out, 2, batch=64))
    path = out / "checkpoint.npz"
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["params/decoder.0.weight"] = arrays["params/decoder.0.weight"][:-1]
    np.savez(path, **arrays)
    with pytest.raises(
        ValueError,
        match=r"decoder\.0\.weight has shape \(67, 64\); the model config expects \(68, 64\)",
    ):
        checkpoint_lib.load_checkpoint(path)


def test_cli_trains_on_gen_data_output_and_resumes(sss_bin, tmp_path):
    data = tmp_path / "data"
    subprocess.run(
        [str(sss_bin), "gen-data", "--configs", "128", "--seed", "5", "--configs-per-instance", "16",
         "--shard-configs", "64", "--threads", "2", "--out", str(data)],
        check=True, capture_output=True,
    )  # fmt: skip
    out = tmp_path / "run"
    cmd = [PYTHON, str(REPO / "jax_train" / "train.py"), "--data", str(data), "--out", str(out), "--batch", "64",
           "--log-every", "10", "--val-every", "20", "--no-progress"]  # fmt: skip
    env = dict(
        os.environ,
        JAX_COMPILATION_CACHE_DIR=str(JAX_CACHE),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
    )
    first = subprocess.run(cmd + ["--steps", "20"], capture_output=True, text=True, env=env)
    assert first.returncode == 0, first.stderr
    second = subprocess.run(
        cmd + ["--steps", "30", "--resume"], capture_output=True, text=True, env=env
    )
    assert second.returncode == 0, second.stderr
    assert "resuming" in second.stderr and '"step": 30' in second.stdout
    assert sorted(p.name for p in out.iterdir()) == ["checkpoint.npz", "log.csv", "loss.png"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signals_checkpoint_and_exit(small, tmp_path, sig):
    # SIGINT is ignored as in a shell's background job: train.py re-arms it.
    out = tmp_path / "run"
    cmd = [PYTHON, str(REPO / "jax_train" / "train.py"), "--data", str(small), "--out", str(out), "--batch", "64",
           "--steps", "100000000", "--val-every", "100000000"]  # fmt: skip
    env = dict(
        os.environ,
        JAX_COMPILATION_CACHE_DIR=str(JAX_CACHE),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
    )
    # "trap '' INT" ignores SIGINT as a shell does for a background job; exec keeps the pid.
    shell = "trap '' INT; exec " + " ".join(f"'{c}'" for c in cmd)
    proc = subprocess.Popen(["bash", "-c", shell], stderr=subprocess.PIPE, text=True, env=env)
    stderr: list[str] = []
    reader = threading.Thread(target=lambda: stderr.extend(iter(lambda: proc.stderr.read(1), "")), daemon=True)
    reader.start()
    deadline = time.monotonic() + 120
    stepping = re.compile(r"[0-9]step/s")  # the progress bar's rate: training steps are running
    while not stepping.search("".join(stderr)) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert stepping.search("".join(stderr)), "".join(stderr)
    proc.send_signal(sig)
    assert proc.wait(timeout=180) == 130
    reader.join(timeout=10)
    assert "interrupted: checkpoint at step" in "".join(stderr)
    assert checkpoint_lib.load_checkpoint(out / "checkpoint.npz").step > 0
