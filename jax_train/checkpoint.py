"""A run's state on disk: the checkpoint file, and the states a run starts from.

``checkpoint.npz`` holds everything that determines the rest of a run
(parameters, moving average, optimiser state, PRNG key, step) beside the
settings that must agree with a resumption (:class:`RunConfig`), so that
``train.py --resume`` continues bit for bit as if the run had not stopped.
It is written atomically (``files.py``); ``export.py``, ``bench/`` and
``--init`` read it back with :func:`load_checkpoint`.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jax_train import data as data_lib
from jax_train import model as model_lib
from jax_train.files import atomic_write_bytes
from jax_train.losses import LossWeights, Objective
from jax_train.step import Schedule, TrainState

CHECKPOINT_NAME = "checkpoint.npz"
#: Checkpoint file format version.
CHECKPOINT_VERSION = 1


class RunConfig(NamedTuple):
    """Settings that must agree between a run and its resumption."""

    batch: int
    seed: int
    schedule: Schedule
    weights: LossWeights
    objective: Objective
    model: model_lib.ModelConfig
    manifest_sha256: str
    num_train: int
    init: dict | None = None  # {"step", "params_sha256"} of the --init source
    batch_unit: str = "exit"  # one of BATCH_UNITS
    frame: str = "authors"  # incident frame of the data, data.FRAMES (runs before it: authors)
    ema: float | None = None  # decay of the parameters' moving average (--ema); None: none kept
    mirror: bool = False  # each batch row mirrored y -> -y with probability 1/2 (--mirror)

    def to_json(self) -> dict:
        """JSON form (nested NamedTuples become objects)."""
        return {
            "batch": self.batch,
            "seed": self.seed,
            "schedule": self.schedule._asdict(),
            "weights": self.weights._asdict(),
            "objective": self.objective._asdict(),
            "model": self.model.to_json(),
            "manifest_sha256": self.manifest_sha256,
            "num_train": self.num_train,
            "init": self.init,
            "batch_unit": self.batch_unit,
            "frame": self.frame,
            "ema": self.ema,
            "mirror": self.mirror,
        }


def initial_state(
    run: RunConfig, optimizer: optax.GradientTransformation, params: model_lib.Params | None = None
) -> TrainState:
    """Step 0: ``params`` (fresh ones when None), a fresh optimiser state, the
    moving average (``run.ema``) starting at ``params``; all randomness from ``run.seed``."""
    params = model_lib.init_params(run.seed, run.model) if params is None else params
    # jitted: op-by-op execution would compile each zeros_like separately.
    opt_state = jax.jit(optimizer.init)(params)
    return TrainState(params, opt_state, jax.random.key(run.seed), 0, None if run.ema is None else params)


def save_checkpoint(
    path: Path,
    state: TrainState,
    run: RunConfig,
    dataset_statistics: dict,
    stats: data_lib.Standardization,
    history: list[dict],
    recipe: dict | None = None,
) -> None:
    """Atomically writes the full training state as an .npz.

    Layout: ``params/<layer>.<weight|bias>`` arrays, ``ema/<layer>.<...>`` (the
    moving average, if kept), ``opt_state/<i>`` leaves
    (in jax.tree_util order of the optimiser state), ``key`` (PRNG key data,
    uint32), ``step`` (int64 []) and ``meta`` (JSON: format version, run config,
    the manifest's ``statistics.train``, standardisation, log history, and
    the ``recipe`` the run's settings came from when it has one, ``config.py``).
    """
    arrays: dict[str, np.ndarray] = {}
    for name, value in model_lib.named_arrays(state.params).items():
        arrays[f"params/{name}"] = value
    if state.ema is not None:
        for name, value in model_lib.named_arrays(state.ema).items():
            arrays[f"ema/{name}"] = value
    for i, leaf in enumerate(jax.tree_util.tree_leaves(state.opt_state)):
        arrays[f"opt_state/{i:03d}"] = np.asarray(leaf)
    arrays["key"] = np.asarray(jax.random.key_data(state.key))
    arrays["step"] = np.asarray(state.step, np.int64)
    meta = {
        "version": CHECKPOINT_VERSION,
        "run": run.to_json(),
        "dataset_statistics": dataset_statistics,
        "standardization": stats.to_json(),
        "history": history,
    }
    if recipe is not None:  # absent, not null, so that runs without one write what they always did
        meta["recipe"] = recipe
    arrays["meta"] = np.asarray(json.dumps(meta))
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    atomic_write_bytes(path, buffer.getvalue())


class Checkpoint(NamedTuple):
    """A checkpoint read back: state pieces plus its metadata."""

    params: model_lib.Params
    opt_leaves: list[np.ndarray]
    key_data: np.ndarray  # uint32
    step: int
    meta: dict
    ema: model_lib.Params | None = None

    @property
    def model_params(self) -> model_lib.Params:
        """What export and evaluation use: the moving average where the run kept one."""
        return self.params if self.ema is None else self.ema


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Reads a checkpoint written by :func:`save_checkpoint`.

    Raises:
      ValueError: unreadable file, other format version or parameter shapes
        that disagree with the stored model config.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            arrays = {k: f[k] for k in f.files}
    except (OSError, ValueError) as e:
        # numpy reads a file that is no archive as a pickle, and says so: name the real problem.
        reason = "not an .npz archive" if path.is_file() and not zipfile.is_zipfile(path) else e
        raise ValueError(f"{path}: cannot read checkpoint ({reason})") from e
    if "meta" not in arrays:
        raise ValueError(f"{path}: not a checkpoint of train.py (no 'meta' entry)")
    meta = json.loads(str(arrays["meta"]))
    if meta.get("version") != CHECKPOINT_VERSION:
        raise ValueError(
            f"{path}: checkpoint version {meta.get('version')!r}; expected {CHECKPOINT_VERSION}"
        )
    meta["run"].setdefault("objective", Objective()._asdict())  # runs before --objective: VAE
    meta["run"].setdefault("init", None)  # runs before --init
    meta["run"].setdefault("frame", "authors")  # runs before format 2
    meta["run"].setdefault("batch_unit", "exit")  # runs before --batch-unit
    meta["run"].setdefault("ema", None)  # runs before --ema
    meta["run"].setdefault("mirror", False)  # runs before --mirror
    config = model_lib.ModelConfig.from_json(meta["run"]["model"])

    def params_under(prefix: str) -> model_lib.Params | None:
        named = {k.removeprefix(prefix): v for k, v in arrays.items() if k.startswith(prefix)}
        if not named:
            return None
        try:
            return model_lib.from_named_arrays(named, config)
        except ValueError as e:
            raise ValueError(f"{path}: {e}") from e

    params, ema = params_under("params/"), params_under("ema/")
    if params is None or (ema is None) != (meta["run"]["ema"] is None):
        raise ValueError(f"{path}: parameters or moving average missing (run config ema {meta['run']['ema']})")
    opt_leaves = [arrays[k] for k in sorted(k for k in arrays if k.startswith("opt_state/"))]
    return Checkpoint(params, opt_leaves, arrays["key"], int(arrays["step"]), meta, ema)


def params_sha256(params: model_lib.Params) -> str:
    """SHA-256 over the named parameter arrays, in named_arrays order."""
    digest = hashlib.sha256()
    for name, value in model_lib.named_arrays(params).items():
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(value, np.float32).tobytes())
    return digest.hexdigest()


def restore_state(ckpt: Checkpoint, optimizer: optax.GradientTransformation) -> TrainState:
    """Rebuilds the TrainState, using a fresh optimiser state for the tree structure."""
    template = optimizer.init(ckpt.params)
    leaves, treedef = jax.tree_util.tree_flatten(template)
    if len(leaves) != len(ckpt.opt_leaves):
        raise ValueError(
            f"checkpoint has {len(ckpt.opt_leaves)} optimiser leaves; expected {len(leaves)}"
        )
    restored = [jnp.asarray(v, dtype=t.dtype) for v, t in zip(ckpt.opt_leaves, leaves)]
    opt_state = jax.tree_util.tree_unflatten(treedef, restored)
    return TrainState(
        ckpt.params, opt_state, jax.random.wrap_key_data(jnp.asarray(ckpt.key_data)), ckpt.step, ckpt.ema
    )
