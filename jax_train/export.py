"""Exports a training checkpoint as a model folder for the renderer, verified.

Usage::

    python jax_train/export.py --checkpoint out/train-v1/checkpoint.npz --out models/
    python jax_train/export.py --config jax_train/configs/shipped.toml --stage export

Writes ``features.onnx``, ``decoder.onnx``, ``model.json`` and ``parity.npz``
into ``--out`` (the folder's layout and metadata: ``model_folder.py``; the
graphs: ``onnx_graphs.py``). ``--config FILE --stage NAME`` takes the
options from a section of a config file (``config.py``); flags on the command
line override it.

The export is written to a temporary folder, checked with onnxruntime
against JAX on 10 000 random inputs (max abs difference <= 1e-5 on every
output) and against its own metadata, and only then renamed into ``--out``;
a model that fails is not written.
A ``scale.onnx`` in ``--out`` (``jax_train/scale.py``, which corrects one
decoder's exit scale) is removed: it belongs to the model being replaced.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NamedTuple

if __package__ in (None, ""):  # run as `python jax_train/export.py`
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from jax_train.venv import use_project_venv

    use_project_venv()

import jax
import numpy as np

from jax_train import config as config_lib  # noqa: E402
from jax_train import data as data_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402
from jax_train.checkpoint import load_checkpoint  # noqa: E402
from jax_train.model_folder import (  # noqa: E402
    DECODER_FILE,
    FEATURES_FILE,
    GRAPH_FILES,
    GRAPH_NETS,
    METADATA_FILE,
    PARITY_FILE,
    PARITY_NPZ_SAMPLES,
    SCALE_FILE,
    ModelMismatchError,
    build_metadata,
    files_sha256,
    publish,
    read_metadata,
    staging,
    write_metadata,
)
from jax_train.onnx_graphs import ExportError, convert, decoder_fn, features_fn, graph_params  # noqa: E402

#: Largest accepted |onnxruntime - JAX| on any output element.
PARITY_TOLERANCE = 1e-5
PARITY_SAMPLES = 10_000
#: Seeds of the verification inputs and of the shipped parity inputs.
VERIFY_SEED = 1
PARITY_NPZ_SEED = 2


class Exported(NamedTuple):
    """What an export produced (paths are in the final folder)."""

    metadata: dict
    max_abs_diff: dict[str, float]


def random_inputs(
    dataset_statistics: dict, config: model_lib.ModelConfig, n: int, seed: int
) -> dict[str, np.ndarray]:
    """Feature and z inputs around the training distribution.

    Features are N(mean, std) of the training split (raw std, so constant
    columns such as c1 stay constant), clipped to the training [min, max];
    z ~ N(0, I).

    Returns:
      ``{"features": [n, 23], "z": [n, 4]}`` float32.
    """
    rng = np.random.default_rng(seed)
    f = dataset_statistics["features"]
    mean, std = np.asarray(f["mean"]), np.asarray(f["std"])
    features = np.clip(mean + std * rng.standard_normal((n, mean.size)), f["min"], f["max"])
    z = rng.standard_normal((n, config.latent_dim))
    return {"features": features.astype(np.float32), "z": z.astype(np.float32)}


def jax_outputs(
    arrays: dict[str, dict[str, np.ndarray]], features: np.ndarray, z: np.ndarray
) -> dict[str, np.ndarray]:
    """Reference outputs of the exported functions, evaluated by JAX (jitted, CPU)."""
    latent, absorption = jax.jit(features_fn(arrays["features"]))(features)
    exit_ = jax.jit(decoder_fn(arrays["decoder"]))(latent, z)
    return {
        "latent": np.asarray(latent),
        "absorption": np.asarray(absorption),
        "exit": np.asarray(exit_),
    }


def onnx_outputs(
    model_dir: Path, meta: dict, features: np.ndarray, latent: np.ndarray, z: np.ndarray
) -> dict[str, np.ndarray]:
    """Outputs of the two graphs under onnxruntime (CPU). The decoder gets ``latent`` as given."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    sessions = {
        g: ort.InferenceSession(
            str(model_dir / info["file"]), options, providers=["CPUExecutionProvider"]
        )
        for g, info in meta["graphs"].items()
    }
    latent_ort, absorption = sessions["features"].run(
        ["latent", "absorption"], {"features": features}
    )
    (exit_,) = sessions["decoder"].run(["exit"], {"latent": latent, "z": z})
    return {"latent": latent_ort, "absorption": absorption, "exit": exit_}


def verify(model_dir: Path, meta: dict, arrays, inputs: dict[str, np.ndarray]) -> dict[str, float]:
    """Max |onnxruntime - JAX| per output; raises ExportError above PARITY_TOLERANCE.

    The decoder is fed JAX's latent so that its check does not inherit the
    feature graph's rounding.
    """
    want = jax_outputs(arrays, inputs["features"], inputs["z"])
    have = onnx_outputs(model_dir, meta, inputs["features"], want["latent"], inputs["z"])
    diffs = {}
    for k in want:
        if have[k].shape != want[k].shape:
            raise ExportError(
                f"onnxruntime output {k} has shape {have[k].shape}; JAX gives {want[k].shape}"
            )
        diffs[k] = float(np.max(np.abs(have[k].astype(np.float64) - want[k])))
    bad = {k: v for k, v in diffs.items() if not v <= PARITY_TOLERANCE}
    if bad:
        raise ExportError(
            f"onnxruntime and JAX disagree on {len(inputs['features'])} inputs: max abs diff {bad} "
            f"> {PARITY_TOLERANCE}; model not written"
        )
    return diffs


def export(checkpoint: str | Path, out: str | Path, surface_steps: int | None = None) -> Exported:
    """Converts, verifies and writes a checkpoint's model into ``out``.

    ``surface_steps``: the steps the model prescribes (default: the training run's).

    Raises:
      ExportError: conversion or verification failed (``out`` is left as it was).
      ValueError: unreadable checkpoint.
    """
    ckpt = load_checkpoint(checkpoint)
    config = model_lib.ModelConfig.from_json(ckpt.meta["run"]["model"])
    stats = data_lib.Standardization.from_json(ckpt.meta["standardization"])
    surface_steps = config.surface_steps if surface_steps is None else surface_steps
    if not 0 <= surface_steps <= model_lib.MAX_SURFACE_STEPS:
        raise ExportError(
            f"--surface-steps {surface_steps}: outside 0..{model_lib.MAX_SURFACE_STEPS} (the renderer's limit)"
        )
    arrays = graph_params(ckpt.model_params, stats)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with staging(out, "export") as tmp:
        meta = build_metadata(ckpt, arrays, surface_steps)
        for graph in GRAPH_NETS:
            proto = convert(graph, arrays[graph], config)
            (tmp / GRAPH_FILES[graph]).write_bytes(proto.SerializeToString())
        parity_in = random_inputs(
            ckpt.meta["dataset_statistics"], config, PARITY_NPZ_SAMPLES, PARITY_NPZ_SEED
        )
        parity = {**parity_in, **jax_outputs(arrays, parity_in["features"], parity_in["z"])}
        coefficients = parity_in["features"][:, : model_lib.NUM_COEFFICIENTS]
        parity["surface_exit"] = np.asarray(
            model_lib.project_to_surface(coefficients, parity["exit"], surface_steps)
        )
        with open(tmp / PARITY_FILE, "wb") as f:
            np.savez(f, **parity)
        diffs = verify(
            tmp,
            meta,
            arrays,
            random_inputs(ckpt.meta["dataset_statistics"], config, PARITY_SAMPLES, VERIFY_SEED),
        )
        meta["parity"]["onnxruntime_max_abs_diff"] = diffs
        meta["parity"]["verified_samples"] = PARITY_SAMPLES
        meta["parity"]["tolerance"] = PARITY_TOLERANCE
        meta["files_sha256"] = files_sha256(tmp, (FEATURES_FILE, DECODER_FILE, PARITY_FILE))
        write_metadata(tmp, meta)
        read_metadata(tmp)
        publish(tmp, out, (FEATURES_FILE, DECODER_FILE, PARITY_FILE, METADATA_FILE), stale=(SCALE_FILE,))
    return Exported(meta, diffs)


def build_parser() -> argparse.ArgumentParser:
    """export.py's options (``--help``); a config's keys are their names (config.py)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    config_lib.add_options(p)
    p.add_argument("--checkpoint", type=Path, required=True, help="checkpoint.npz written by train.py")
    p.add_argument("--out", type=Path, required=True, help="model folder (e.g. models/)")
    p.add_argument(
        "--surface-steps", type=int, default=None, help="surface steps the model prescribes (default: the training run's)"
    )
    return p


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    p = build_parser()
    try:
        argv, _ = config_lib.expand(p, sys.argv[1:] if argv is None else list(argv))
    except config_lib.ConfigError as e:
        p.error(str(e))
    a = p.parse_args(argv)
    try:
        result = export(a.checkpoint, a.out, a.surface_steps)
    except (ExportError, ModelMismatchError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(
        f"wrote {a.out / FEATURES_FILE}, {a.out / DECODER_FILE}, {a.out / METADATA_FILE}, {a.out / PARITY_FILE} "
        f"(step {result.metadata['training']['steps']}; onnxruntime vs JAX max abs diff "
        + ", ".join(f"{k} {v:.2e}" for k, v in result.max_abs_diff.items())
        + ")"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
