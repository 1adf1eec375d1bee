"""Config files (jax_train/config.py): the shipped recipe, overrides, the default run."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from jax_train import config as config_lib  # noqa: E402
from jax_train import export as export_lib  # noqa: E402
from jax_train import gen_data as gen_data_lib  # noqa: E402
from jax_train import scale as scale_lib  # noqa: E402
from jax_train import synthetic  # noqa: E402
from jax_train import train as train_lib  # noqa: E402

PYTHON = sys.executable
SHIPPED = config_lib.CONFIG_DIR / "shipped.toml"
DEFAULT = config_lib.CONFIG_DIR / "default.toml"
JAX_CACHE = REPO / "target" / "jax-compilation-cache"
#: The script that runs each section of a recipe, by the section's name.
PARSERS = {"export": export_lib.build_parser, "scale": scale_lib.build_parser}


def parser_of(section: str):
    return PARSERS.get(section, train_lib.build_parser)()


def options_of(parser) -> set[str]:
    return {flag.removeprefix("--") for action in parser._actions for flag in action.option_strings}


@pytest.mark.parametrize("path", sorted(config_lib.CONFIG_DIR.glob("*.toml")), ids=lambda p: p.name)
def test_every_key_of_every_config_is_an_option_of_its_script(path):
    sections = tomllib.loads(path.read_text())
    assert sections
    for name, settings in sections.items():
        parser = parser_of(name)
        unknown = set(settings) - options_of(parser)
        assert not unknown, f"{path.name} [{name}]: {sorted(unknown)} are not options of {parser.prog}"
        # and the script's own parser and checks accept the values
        argv, recipe = config_lib.expand(parser, ["--config", str(path), "--stage", name])
        parser.parse_args(argv)
        assert recipe["stage"] == name and recipe["settings"] == settings


def test_the_shipped_recipe_is_the_shipped_model():
    meta = json.loads((REPO / "models" / "model.json").read_text())
    training = meta["training"]
    opts = train_lib.parse_args(["--config", str(SHIPPED), "--stage", "stage3"])
    assert opts.steps == training["steps"] and opts.batch == training["batch"]
    assert opts.batch_unit == training["batch_unit"] and opts.seed == training["seed"]
    assert opts.schedule._asdict() == training["schedule"]
    assert opts.weights._asdict() == training["loss_weights"]
    assert opts.objective._asdict() == training["objective"]
    assert opts.ema == training["ema"]
    assert opts.model.to_json() == meta["model"]
    assert opts.init == REPO / "data/runs/v8/checkpoint.npz"  # stage 2's run folder
    stage2 = train_lib.parse_args(["--config", str(SHIPPED), "--stage", "stage2"])
    assert stage2.steps == training["init"]["step"] and stage2.out == REPO / "data/runs/v8"
    export = export_lib.build_parser().parse_args(
        config_lib.expand(export_lib.build_parser(), ["--config", str(SHIPPED), "--stage", "export"])[0]
    )
    assert export.surface_steps == meta["surface"]["steps"] and export.out == REPO / "models"
    assert export.checkpoint == REPO / "data/runs/v9/checkpoint.npz"  # stage 3's run folder


def test_command_line_flags_override_the_config():
    opts = train_lib.parse_args(
        ["--lr", "3e-5", "--config", str(SHIPPED), "--stage", "stage2", "--steps", "10", "--out", "elsewhere"]
    )
    assert opts.schedule.lr == 3e-5 and opts.steps == 10 and opts.out == Path("elsewhere")
    assert opts.seed == 6 and opts.batch_unit == "config" and opts.model.surface_steps == 2  # the config's
    assert opts.recipe["stage"] == "stage2" and opts.recipe["file"] == "jax_train/configs/shipped.toml"
    assert opts.recipe["sha256"] == hashlib.sha256(SHIPPED.read_bytes()).hexdigest()
    assert opts.recipe["command_line"][:2] == ["--lr", "3e-5"]
    assert train_lib.parse_args(["--data", "d", "--out", "o", "--steps", "1"]).recipe is None


def test_bad_configs_are_refused_by_name(tmp_path, capsys):
    def refused(text: str, *argv: str) -> str:
        path = tmp_path / "c.toml"
        path.write_text(text)
        with pytest.raises(SystemExit) as e:
            train_lib.parse_args(["--config", str(path), *argv])
        assert e.value.code == 2
        return capsys.readouterr().err

    assert "'learning-rate' is not an option of" in refused('[s]\nlearning-rate = 1e-3\n')
    assert "'config' is not an option" in refused('[s]\nconfig = "other.toml"\n')
    assert "mirror is a flag: true or false" in refused('[s]\nmirror = "yes"\n')
    assert "pick one with --stage (sections: a, b)" in refused("[a]\nsteps = 1\n[b]\nsteps = 2\n")
    assert "no section [c]" in refused("[a]\nsteps = 1\n", "--stage", "c")
    assert "outside a section" in refused("steps = 1\n")
    assert "cannot read config" in refused("[a\n")
    with pytest.raises(SystemExit):
        train_lib.parse_args(["--stage", "stage1"])
    assert "--stage picks a section of a --config file" in capsys.readouterr().err


def test_widths_and_flags_map_to_options(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[s]\ndata = "/abs/data"\nout = "rel/run"\nsteps = 3\nfeature-widths = [32, 16]\n'
                    "mirror = true\nresume = false\n")  # fmt: skip
    opts = train_lib.parse_args(["--config", str(path)])  # one section: no --stage needed
    assert opts.model.feature_widths == (32, 16) and opts.mirror and not opts.resume
    assert opts.data == Path("/abs/data") and opts.out == REPO / "rel/run"  # config paths: repository root


def test_the_default_run_plan():
    opts = train_lib.parse_args([])
    assert opts.data == REPO / "data" / "default" and opts.gen_data == 32768
    assert opts.out == REPO / "out" / "default" and opts.export == REPO / "out" / "default" / "model"
    assert opts.steps == 20000 and opts.objective.kind == "energy"
    assert opts.recipe["file"] == "jax_train/configs/default.toml" and opts.recipe["command_line"] == []
    # Flags beside it override it; --data or --out leave the default for the flags' own run.
    few = train_lib.parse_args(["--steps", "7", "--no-progress"])
    assert few.steps == 7 and few.out == opts.out and not few.progress
    with pytest.raises(SystemExit):
        train_lib.parse_args(["--data", "data/v1"])


def test_the_sss_binary_is_sss_bin_else_the_repositorys_and_its_absence_is_explained(monkeypatch, tmp_path):
    fake = tmp_path / "target" / "release" / "sss"
    fake.parent.mkdir(parents=True)
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    monkeypatch.setattr(gen_data_lib, "REPO", tmp_path)
    monkeypatch.delenv("SSS_BIN", raising=False)
    assert gen_data_lib.find_sss() == fake
    monkeypatch.setenv("SSS_BIN", "elsewhere/sss")  # relative to the repository root
    with pytest.raises(gen_data_lib.GenDataError, match=rf"no sss binary at {tmp_path}/elsewhere/sss.*"
                       r"`cargo build --release --bin sss`"):  # fmt: skip
        gen_data_lib.ensure_data(tmp_path / "data", 64)
    assert not (tmp_path / "data").exists()
    existing = synthetic.write_dataset(tmp_path / "have", synthetic.SyntheticSpec(shards=1, configs_per_shard=8))
    assert gen_data_lib.ensure_data(existing, 64) is False  # a data set that is there needs no binary


def run_train(*argv: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(JAX_CACHE), JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    return subprocess.run([PYTHON, str(REPO / "jax_train" / "train.py"), *argv], capture_output=True, text=True,
                          env=env)  # fmt: skip


def test_the_default_run_makes_data_trains_exports_and_says_how_to_render(sss_bin, tmp_path):
    # The default recipe with a tiny data set and a few steps in place of its minutes.
    run, model = tmp_path / "run", tmp_path / "run" / "model"
    done = run_train("--data", str(tmp_path / "data"), "--gen-data", "640", "--out", str(run), "--export",
                     str(model), "--config", str(DEFAULT), "--steps", "20", "--batch", "64", "--log-every", "10",
                     "--val-every", "10", "--val-samples", "256", "--no-progress")  # fmt: skip
    assert done.returncode == 0, done.stderr
    first = done.stderr.splitlines()[0]
    assert first.startswith("training 20 steps into ") and first.endswith(f"the model will be written to {model}")
    assert f"render --model {model}" in done.stderr
    assert (tmp_path / "data" / "manifest.json").exists()
    meta = json.loads((model / "model.json").read_text())
    recipe = meta["training"]["recipe"]
    assert recipe["file"] == "jax_train/configs/default.toml" and recipe["stage"] == "default"
    assert recipe["settings"] == tomllib.loads(DEFAULT.read_text())["default"]
    assert meta["training"]["steps"] == 20 and meta["training"]["objective"]["kind"] == "energy"
    # The Rust reader (rust/inference/model.rs) loads a model.json with the record.
    subprocess.run([str(sss_bin), "bench-infer", "--model", str(model), "--seconds", "0.001", "--backend", "native"],
                   check=True, capture_output=True)  # fmt: skip
    # A resumption without the config keeps the record.
    again = run_train("--data", str(tmp_path / "data"), "--out", str(run), "--export", str(model), "--steps", "30",
                      "--batch", "64", "--objective", "energy", "--val-every", "10", "--val-samples", "256",
                      "--log-every", "10", "--resume", "--no-progress")  # fmt: skip
    assert again.returncode == 0, again.stderr
    meta = json.loads((model / "model.json").read_text())
    assert meta["training"]["steps"] == 30 and meta["training"]["recipe"] == recipe


def test_without_an_sss_binary_the_default_run_stops_before_training(tmp_path):
    env_bin = str(tmp_path / "no-sss")
    env = dict(os.environ, SSS_BIN=env_bin)
    done = subprocess.run(
        [PYTHON, str(REPO / "jax_train" / "train.py"), "--config", str(DEFAULT), "--data", str(tmp_path / "data"),
         "--out", str(tmp_path / "run")], capture_output=True, text=True, env=env,
    )  # fmt: skip
    assert done.returncode == 1
    assert f"no sss binary at {env_bin}" in done.stderr and "cargo build --release --bin sss" in done.stderr
    assert not (tmp_path / "run").exists()
