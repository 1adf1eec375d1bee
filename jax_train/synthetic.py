"""A small data set in the ``sss gen-data`` format whose answer is known.

For tests and smoke runs of the training pipeline: every exit lies on a
sphere of radius ``radius`` around the origin (directions uniform, independent
of the features), and the absorption of a sample is
``absorption_base + absorption_slope * alpha_eff'``. Features are random:
c1 = 0 as in real data, c2..c20 ~ N(0, 0.3^2), alpha_eff' ~ U(0, 1),
g ~ U(0, 0.95), 2 (eta - 1.25) ~ U(-0.5, 0.5). Samples come in groups of
``exits_per_config`` sharing one config (features and absorption), and every
``validation_every``-th config goes to the validation split. With
``sphere_polynomial`` the coefficients are those of the sphere the exits lie
on, P = (|x|^2 - radius^2) / (2 radius) (|grad P| = 1 on it), in every config.

Only the files the reader needs are written (features, exits, absorption,
config_index, split per shard; manifest.json with the training statistics).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jax_train import data as data_lib


class SyntheticSpec(NamedTuple):
    """Parameters of a synthetic data set (see module docstring)."""

    shards: int = 2
    configs_per_shard: int = 128
    exits_per_config: int = 16
    validation_every: int = 5
    radius: float = 2.0
    sphere_polynomial: bool = False
    absorption_base: float = 0.25
    absorption_slope: float = 0.5
    seed: int = 0


def true_absorption(features: np.ndarray, spec: SyntheticSpec) -> np.ndarray:
    """The absorption the data were made with, [n] float32 for features [n, 23]."""
    albedo = features[:, data_lib.FEATURE_NAMES.index("albedo_eff")]
    return (spec.absorption_base + spec.absorption_slope * albedo).astype(np.float32)


def _column_stats(x: np.ndarray, columns: tuple[str, ...]) -> dict:
    x = x.reshape(x.shape[0], len(columns)).astype(np.float64)
    if x.shape[0] == 0:  # as gen-data writes an empty split
        zeros = [0.0] * len(columns)
        big = np.finfo(np.float64).max
        return {"columns": list(columns), "count": 0, "mean": zeros, "std": zeros,
                "min": [big] * len(columns), "max": [-big] * len(columns)}  # fmt: skip
    return {
        "columns": list(columns),
        "count": int(x.shape[0]),
        "mean": x.mean(0).tolist(),
        "std": x.std(0).tolist(),
        "min": x.min(0).tolist(),
        "max": x.max(0).tolist(),
    }


def write_dataset(root: str | Path, spec: SyntheticSpec = SyntheticSpec()) -> Path:
    """Writes the data set into ``root`` (created) and returns ``root``."""
    root = Path(root)
    rng = np.random.default_rng(spec.seed)
    k = spec.exits_per_config
    shards, train_rows = [], []
    for s in range(spec.shards):
        m = spec.configs_per_shard
        cfg = np.zeros((m, len(data_lib.FEATURE_NAMES)), np.float32)
        cfg[:, 1:20] = 0.3 * rng.standard_normal((m, 19))
        if spec.sphere_polynomial:
            cfg[:, :20] = 0.0
            cfg[:, 0] = -spec.radius / 2
            cfg[:, [4, 7, 9]] = 1.0 / (2 * spec.radius)  # x^2, y^2, z^2
        cfg[:, 20] = rng.uniform(0.0, 1.0, m)
        cfg[:, 21] = rng.uniform(0.0, 0.95, m)
        cfg[:, 22] = rng.uniform(-0.5, 0.5, m)
        config_index = np.repeat(np.arange(s * m, (s + 1) * m, dtype=np.int64), k)
        features = np.repeat(cfg, k, axis=0)
        directions = rng.standard_normal((m * k, 3))
        exits = (
            spec.radius * directions / np.linalg.norm(directions, axis=1, keepdims=True)
        ).astype(np.float32)
        absorption = true_absorption(features, spec)
        split = (config_index % spec.validation_every == spec.validation_every - 1).astype(np.uint8)
        name = f"shard-{s:05d}"
        d = root / name
        d.mkdir(parents=True, exist_ok=True)
        for file, array in (
            ("features.npy", features),
            ("exits.npy", exits),
            ("absorption.npy", absorption),
            ("config_index.npy", config_index),
            ("split.npy", split),
        ):
            np.save(d / file, array)
        train = split == data_lib.SPLIT_TRAIN
        train_rows.append((features[train], exits[train], absorption[train]))
        shards.append(
            {
                "name": name,
                "samples": int(m * k),
                "configs": int(m),
                "train_samples": int(train.sum()),
                "validation_samples": int((~train).sum()),
            }
        )
    features, exits, absorption = (np.concatenate(c) for c in zip(*train_rows))
    manifest = {
        "version": data_lib.MANIFEST_VERSION,
        "generator": "jax_train/synthetic.py",
        "seed": spec.seed,
        "parameters": spec._asdict(),
        "layout": {"features": list(data_lib.FEATURE_NAMES)},
        "counts": {
            "samples": sum(s["samples"] for s in shards),
            "train_samples": sum(s["train_samples"] for s in shards),
            "validation_samples": sum(s["validation_samples"] for s in shards),
        },
        "shards": shards,
        "statistics": {
            "train": {
                "features": _column_stats(features, data_lib.FEATURE_NAMES),
                "exits": _column_stats(exits, data_lib.EXIT_NAMES),
                "absorption": _column_stats(absorption, ("absorption",)),
            }
        },
    }
    (root / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return root
