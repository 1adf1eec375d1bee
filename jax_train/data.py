"""Reads the training set written by ``sss gen-data`` and serves batches.

A data set is a folder with ``manifest.json`` (format version 1 or 2, see FRAMES) and one
``shard-XXXXX/`` folder per shard holding

* ``features.npy``   f32 [n, 23]: raw c1..c20 (scaled incident frame),
  alpha_eff', g, 2 (eta - 1.25);
* ``exits.npy``      f32 [n, 3]: exit position, scaled incident frame (sigma_n);
* ``absorption.npy`` f32 [n]: absorbed / (absorbed + exited) of the config;
* ``split.npy``      u8 [n]: 0 train, 1 validation (by shape instance);
* ``config_index.npy`` i64 [n]: the config each sample's exit belongs to
  (its K exits are consecutive rows);

and further files (``configs.npy``, ``stats.json``) that training does not
need. Arrays are opened with ``mmap_mode="r"``,
checked against the manifest, and the rows of each split are copied into
contiguous in-memory arrays (116 bytes per sample: 1.8 GiB for 16M samples).
:func:`group_by_config` regroups a split into whole configs (each config's
features once, all its exits together) for training by config.

Standardisation statistics come from the manifest's training-split
statistics only (``statistics.train``); a standard deviation below 1e-12
(c1 is always 0) is replaced by 1.

Batch order is a pure function of (seed, step): epoch e = step // batches
per epoch is a permutation of the training rows drawn from
``numpy.random.default_rng([seed, e])``, the last incomplete batch of an
epoch is dropped. Resuming at a step therefore reproduces the batch stream.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import NamedTuple

import numpy as np

#: Manifest / shard format versions this reader understands, by the incident
#: frame of features and exits (``sss gen-data --frame``): 2, the default, has
#: x along the descriptor normal's part across z (c3 = 0); 1 the authors' frame
#: of z alone (data/v2, models up to v6).
FRAMES = {1: "authors", 2: "normal"}
#: The version ``sss gen-data`` writes by default.
MANIFEST_VERSION = 2
#: Column names of features.npy, in order (manifest layout.features).
FEATURE_NAMES = tuple(f"c{i}" for i in range(1, 21)) + ("albedo_eff", "g", "eta_feature")
#: Column names of exits.npy (manifest statistics.train.exits.columns).
EXIT_NAMES = ("x", "y", "z")
#: A standard deviation below this is replaced by 1 when standardising.
MIN_STD = 1e-12

SPLIT_TRAIN = 0
SPLIT_VALIDATION = 1


class DataError(ValueError):
    """A data set that does not match its manifest or this reader's format."""


class Standardization(NamedTuple):
    """Per-column statistics of the training split, used as (x - mean) / std."""

    feature_mean: np.ndarray  # [23] float32
    feature_std: np.ndarray  # [23] float32, >= MIN_STD (floored to 1)
    exit_mean: np.ndarray  # [3] float32
    exit_std: np.ndarray  # [3] float32

    def to_json(self) -> dict:
        """JSON form: lists of floats (float32 values, exactly representable)."""
        return {k: [float(x) for x in v] for k, v in self._asdict().items()}

    @classmethod
    def from_json(cls, obj: dict) -> "Standardization":
        """Inverse of :meth:`to_json`."""
        return cls(**{k: np.asarray(obj[k], np.float32) for k in cls._fields})


class Split(NamedTuple):
    """The rows of one split, in memory."""

    features: np.ndarray  # [n, 23] float32, raw
    exits: np.ndarray  # [n, 3] float32, raw (scaled local frame)
    absorption: np.ndarray  # [n] float32 in [0, 1]
    config: np.ndarray  # [n] int64, global config index

    @property
    def size(self) -> int:
        """Number of samples."""
        return self.features.shape[0]


class ConfigBatch(NamedTuple):
    """Whole configs: each config's features once, with all K of its exits.

    A config whose walk gave up before K exits (low albedo) has fewer; its
    rows from ``count`` on are zeros and carry no weight.
    """

    features: np.ndarray  # [C, 23] float32, raw
    exits: np.ndarray  # [C, K, 3] float32, raw; rows >= count are 0
    count: np.ndarray  # [C] float32, exits of the config, 1..K
    absorption: np.ndarray  # [C] float32 in [0, 1]

    @property
    def size(self) -> int:
        """Number of configs."""
        return self.features.shape[0]


class Batch(NamedTuple):
    """A batch of raw samples."""

    features: np.ndarray  # [B, 23] float32
    exits: np.ndarray  # [B, 3] float32
    absorption: np.ndarray  # [B] float32


class Dataset(NamedTuple):
    """A checked data set: manifest, its sha256, statistics and both splits."""

    root: Path
    manifest: dict
    manifest_sha256: str
    standardization: Standardization
    train: Split
    validation: Split


def read_manifest(root: str | Path) -> tuple[dict, str]:
    """Reads and checks ``root/manifest.json``.

    Args:
      root: data set folder.

    Returns:
      (manifest, sha256 hex digest of the manifest file's bytes).

    Raises:
      DataError: missing or unreadable manifest, another version, or a layout
        whose feature / exit columns differ from this reader's.
    """
    path = Path(root) / "manifest.json"
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise DataError(f"{path}: cannot read the manifest ({e})") from e
    try:
        manifest = json.loads(raw)
    except json.JSONDecodeError as e:
        raise DataError(f"{path}: not valid JSON ({e})") from e
    version = manifest.get("version")
    if version not in FRAMES:
        raise DataError(
            f"{path}: manifest version {version!r}; this reader reads {sorted(FRAMES)}"
        )
    try:
        features = tuple(manifest["layout"]["features"])
        stats = manifest["statistics"]["train"]
        shards = manifest["shards"]
    except (KeyError, TypeError) as e:
        raise DataError(f"{path}: missing manifest entry {e}") from e
    if features != FEATURE_NAMES:
        raise DataError(
            f"{path}: layout.features is {list(features)}; expected {list(FEATURE_NAMES)}"
        )
    for group, columns in (
        ("features", FEATURE_NAMES),
        ("exits", EXIT_NAMES),
        ("absorption", ("absorption",)),
    ):
        entry = stats.get(group, {})
        if tuple(entry.get("columns", ())) != columns:
            raise DataError(
                f"{path}: statistics.train.{group}.columns is {entry.get('columns')}; "
                f"expected {list(columns)}"
            )
        for key in ("mean", "std"):
            values = np.asarray(entry.get(key, []), np.float64)
            if values.shape != (len(columns),) or not np.all(np.isfinite(values)):
                raise DataError(
                    f"{path}: statistics.train.{group}.{key} must be {len(columns)} finite numbers"
                )
    if not shards:
        raise DataError(f"{path}: the manifest lists no shards")
    return manifest, hashlib.sha256(raw).hexdigest()


def standardization_from_manifest(manifest: dict) -> Standardization:
    """Training-split means and standard deviations (std < MIN_STD -> 1)."""
    stats = manifest["statistics"]["train"]

    def floored(std):
        std = np.asarray(std, np.float64)
        return np.where(std < MIN_STD, 1.0, std).astype(np.float32)

    return Standardization(
        feature_mean=np.asarray(stats["features"]["mean"], np.float32),
        feature_std=floored(stats["features"]["std"]),
        exit_mean=np.asarray(stats["exits"]["mean"], np.float32),
        exit_std=floored(stats["exits"]["std"]),
    )


def _open(shard_dir: Path, file: str, dtype: np.dtype, shape: tuple) -> np.ndarray:
    """Memory-maps one shard array and checks its dtype and shape (None = any)."""
    path = shard_dir / file
    try:
        array = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError, EOFError) as e:
        raise DataError(f"{shard_dir.name}: cannot read {file} ({e})") from e
    if array.dtype != dtype:
        raise DataError(
            f"{shard_dir.name}: {file} has dtype {array.dtype}; expected {np.dtype(dtype)}"
        )
    if len(array.shape) != len(shape) or any(
        want is not None and have != want for have, want in zip(array.shape, shape)
    ):
        pretty = tuple("n" if s is None else s for s in shape)
        raise DataError(f"{shard_dir.name}: {file} has shape {array.shape}; expected {pretty}")
    return array


def _check_finite(shard: str, file: str, array: np.ndarray) -> None:
    """Raises DataError naming the shard, file and first row with a NaN/inf."""
    finite = np.isfinite(array)
    if finite.ndim > 1:
        finite = finite.all(axis=tuple(range(1, finite.ndim)))
    bad = np.flatnonzero(~finite)
    if bad.size:
        raise DataError(
            f"{shard}: {bad.size} row(s) with non-finite values in {file} (first: row {bad[0]})"
        )


def load_shard(root: Path, entry: dict) -> tuple[Split, Split]:
    """Opens one shard, checks it against its manifest entry, returns (train, validation).

    Raises:
      DataError: naming the shard, on unreadable or mis-shaped arrays, sample
        counts that disagree with the manifest, split codes other than 0/1,
        non-finite values or absorption outside [0, 1].
    """
    name = entry["name"]
    shard_dir = root / name
    if not shard_dir.is_dir():
        raise DataError(f"{name}: listed in the manifest but {shard_dir} is not a folder")
    n = int(entry["samples"])
    features = _open(shard_dir, "features.npy", np.float32, (None, len(FEATURE_NAMES)))
    exits = _open(shard_dir, "exits.npy", np.float32, (None, len(EXIT_NAMES)))
    absorption = _open(shard_dir, "absorption.npy", np.float32, (None,))
    split = _open(shard_dir, "split.npy", np.uint8, (None,))
    config = _open(shard_dir, "config_index.npy", np.int64, (None,))
    for file, array in (
        ("features.npy", features),
        ("exits.npy", exits),
        ("absorption.npy", absorption),
        ("split.npy", split),
        ("config_index.npy", config),
    ):
        if array.shape[0] != n:
            raise DataError(
                f"{name}: {file} has {array.shape[0]} rows; the manifest says {n} samples"
            )
    split = np.asarray(split)
    if np.any(split > SPLIT_VALIDATION):
        raise DataError(f"{name}: split.npy holds codes other than 0 (train) and 1 (validation)")
    is_train = split == SPLIT_TRAIN
    counts = {"train_samples": int(is_train.sum()), "validation_samples": int(n - is_train.sum())}
    for key, have in counts.items():
        if int(entry[key]) != have:
            raise DataError(f"{name}: split.npy has {have} {key}; the manifest says {entry[key]}")
    for file, array in (
        ("features.npy", features),
        ("exits.npy", exits),
        ("absorption.npy", absorption),
    ):
        _check_finite(name, file, array)
    if np.any((absorption < 0) | (absorption > 1)):
        raise DataError(f"{name}: absorption.npy has values outside [0, 1]")
    return tuple(
        Split(*(np.asarray(a[mask]) for a in (features, exits, absorption, config)))
        for mask in (is_train, ~is_train)
    )


def _concat(splits: list[Split]) -> Split:
    return Split(*(np.ascontiguousarray(np.concatenate(cols)) for cols in zip(*splits)))


def load_dataset(root: str | Path) -> Dataset:
    """Reads and checks a whole data set.

    Args:
      root: folder holding manifest.json and the shards.

    Returns:
      The data set, both splits in memory. An evaluation set (``sss gen-data
      --evaluation``: every sample in validation) loads with an empty
      training split, and its ``standardization`` is then meaningless: use
      the trained model's.

    Raises:
      DataError: on any mismatch with the manifest (see :func:`read_manifest`,
        :func:`load_shard`).
    """
    root = Path(root)
    manifest, sha = read_manifest(root)
    train, validation = [], []
    for entry in manifest["shards"]:
        t, v = load_shard(root, entry)
        train.append(t)
        validation.append(v)
    train, validation = _concat(train), _concat(validation)
    count = manifest["statistics"]["train"]["features"].get("count")
    if count is not None and int(count) != train.size:
        raise DataError(
            f"{root / 'manifest.json'}: statistics.train count {count} != "
            f"{train.size} training samples in the shards"
        )
    return Dataset(root, manifest, sha, standardization_from_manifest(manifest), train, validation)


def group_by_config(split: Split) -> ConfigBatch:
    """The split's rows regrouped into whole configs, in order of first appearance.

    Raises:
      DataError: on an empty split, or when a config's rows are not
        consecutive (gen-data writes them so; anything else is not its output).
    """
    if split.size == 0:
        raise DataError("no rows to group into configs")
    starts = np.flatnonzero(np.r_[True, split.config[1:] != split.config[:-1]])
    if starts.size != np.unique(split.config).size:
        raise DataError("the rows of some config are not consecutive (config_index.npy)")
    count = np.diff(np.r_[starts, split.size])
    k = int(count.max())
    valid = np.arange(k)[None, :] < count[:, None]  # [C, K]
    rows = np.where(valid, starts[:, None] + np.arange(k)[None, :], starts[:, None])
    exits = np.where(valid[..., None], split.exits[rows], np.float32(0))
    return ConfigBatch(
        np.ascontiguousarray(split.features[starts]),
        np.ascontiguousarray(exits, np.float32),
        count.astype(np.float32),
        np.ascontiguousarray(split.absorption[starts]),
    )


def instance_descriptions(shard_dir: Path) -> dict[int, str]:
    """A shard's shape instances (``instances.tsv``): index -> "source<TAB>world_from_object".

    The description identifies an instance across data sets: gen-data draws
    instance i from (seed, i) alone, so two sets of the same seed and shapes
    share their instances whatever their other parameters.
    """
    path = Path(shard_dir) / "instances.tsv"
    try:
        lines = path.read_text().splitlines()
    except OSError as e:
        raise DataError(f"{path}: cannot read the shape instances ({e})") from e
    instances = {}
    for number, line in enumerate(lines, 1):
        index, tab, description = line.partition("\t")
        if not tab or not index.isdigit():
            raise DataError(f"{path}:{number}: expected '<instance>\\t<source>\\t<transform>'")
        instances[int(index)] = description
    return instances


def training_instances(root: str | Path) -> set[str]:
    """Descriptions of the shape instances in a data set's training split.

    Tells which configs of another set (e.g. an evaluation set made with the
    training seed) lie on shapes that a model trained on ``root`` has seen.
    """
    root = Path(root)
    manifest, _ = read_manifest(root)
    columns = manifest["layout"]["configs"]
    seen = set()
    for entry in manifest["shards"]:
        shard_dir = root / entry["name"]
        configs = _open(shard_dir, "configs.npy", np.float64, (None, len(columns)))
        train = configs[configs[:, columns.index("split")] == SPLIT_TRAIN, columns.index("instance")]
        described = instance_descriptions(shard_dir)
        for instance in np.unique(train).astype(int):
            if instance not in described:
                raise DataError(f"{shard_dir / 'instances.tsv'}: no line for instance {instance} of configs.npy")
            seen.add(described[instance])
    return seen


class BatchOrder(NamedTuple):
    """Deterministic batch order over a split: a function of (seed, step) only."""

    seed: int
    batch_size: int
    num_samples: int

    @property
    def batches_per_epoch(self) -> int:
        """Full batches per epoch (the remainder of each permutation is dropped)."""
        return self.num_samples // self.batch_size

    def position(self, step: int) -> tuple[int, int]:
        """(epoch, batch index within the epoch) of a step."""
        return divmod(step, self.batches_per_epoch)

    def permutation(self, epoch: int) -> np.ndarray:
        """Row order of one epoch, [num_samples] int64."""
        return np.random.default_rng([self.seed, epoch]).permutation(self.num_samples)


class BatchStream:
    """Serves the batches of a :class:`BatchOrder`, caching the current epoch.

    Args:
      split: the rows to batch (batches are :class:`Batch`), or whole configs
        from :func:`group_by_config` (batches are :class:`ConfigBatch`).
      seed: data order seed.
      batch_size: samples (or configs) per batch.

    Raises:
      DataError: when the split holds fewer samples (or configs) than one batch.
    """

    def __init__(self, split: Split | ConfigBatch, seed: int, batch_size: int):
        if split.size < batch_size:
            unit = "configs" if isinstance(split, ConfigBatch) else "samples"
            raise DataError(
                f"the split holds {split.size} {unit}, fewer than one batch of {batch_size}"
            )
        self.split = split
        self.order = BatchOrder(seed, batch_size, split.size)
        self._epoch = -1
        self._perm = np.empty(0, np.int64)

    def batch(self, step: int) -> Batch | ConfigBatch:
        """The batch consumed at training step ``step`` (0-based)."""
        epoch, index = self.order.position(step)
        if epoch != self._epoch:
            self._epoch, self._perm = epoch, self.order.permutation(epoch)
        rows = np.sort(
            self._perm[index * self.order.batch_size : (index + 1) * self.order.batch_size]
        )
        s = self.split
        if isinstance(s, ConfigBatch):
            return ConfigBatch(*(a[rows] for a in s))
        return Batch(s.features[rows], s.exits[rows], s.absorption[rows])


def fixed_batches(split: Split, batch_size: int, max_samples: int) -> list[Batch]:
    """Up to ``max_samples`` rows of a split in full batches (validation).

    Rows are taken with a fixed stride across the split so that a subset still
    covers every shard; rows that do not fill a whole batch are left out.
    """
    n = min(split.size, max_samples) // batch_size * batch_size
    if n == 0:
        return []
    rows = np.linspace(0, split.size - 1, n).round().astype(np.int64)
    return [
        Batch(split.features[r], split.exits[r], split.absorption[r])
        for r in np.split(rows, n // batch_size)
    ]
