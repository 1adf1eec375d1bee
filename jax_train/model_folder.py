"""A model folder: what the renderer loads, written by ``export.py`` and ``scale.py``.

The one module that knows the folder's layout and ``model.json``: the export
builds its metadata here, and every reader (``export.py``'s checks,
``scale.py``, ``--init`` from a model, ``bench/``) goes through
:func:`read_metadata` or :func:`load_exported`, so the training side needs
no exporter to read a model.

Files (``--out`` of ``export.py``):

* ``features.onnx``: input ``features`` [B, 23] float32, RAW features (the
  graph's first ops are ``(x - features.mean) / features.std``); outputs
  ``latent`` [B, 64] (feature net) and ``absorption`` [B, 1] (absorption net).
* ``decoder.onnx``: inputs ``latent`` [B, 64] and ``z`` [B, 4]; output
  ``exit`` [B, 3], the exit position in the scaled incident frame (units of
  sigma_n): the decoder's standardised output times ``exit.std`` plus
  ``exit.mean``.
* ``model.json``: the metadata of :func:`build_metadata` (:func:`read_metadata`
  checks it against the graphs), with the run's training settings and, for a
  run whose settings came from a config file (``config.py``), its recipe
  (``training.recipe``).
* ``parity.npz``: 256 fixed inputs (few, since models/ ships it) and the JAX
  outputs for them (``features`` [256, 23], ``z`` [256, 4], ``latent``
  [256, 64], ``absorption`` [256, 1], ``exit`` [256, 3], ``surface_exit``
  [256, 3], all float32), for Rust-side parity tests.
* ``scale.onnx`` (optional, ``scale.py``): a per-config correction of one
  decoder's exit scale, so a new export of the VAE graphs removes it.

Writers stage new files in a temporary folder inside the model folder
(:func:`staging`), check them there, and only then move them in
(:func:`publish`): a model that fails its checks is not written.

Surface steps (``model.json`` ``surface``): with ``ModelConfig.surface_steps``
> 0 a sampled exit is ``decoder.onnx``'s output after that many damped Newton
steps onto P = 0 (:func:`model.project_to_surface`). They stay outside the
graphs: the caller holds P (features c1..c20) and applies them, in Rust as
in ``bench/model_quality.py``; ``surface_exit`` is their JAX result for the
parity rows' ``exit``. ``export.py --surface-steps K`` exports K steps instead
of the training run's: the steps have no parameters, and more of them bring a
sample closer to P = 0 (``surface.trained_steps`` keeps the training count).

B is a dynamic dimension (``dim_param`` "B").

ONNX initializer names (``onnx_graphs.py`` gives them):

* ``<net>.<i>.weight`` float32 [in, out] (row-major; the layer computes
  ``y = act(x @ weight + bias)``) and ``<net>.<i>.bias`` float32 [out], with
  ``<net>`` in ``feature_net``, ``absorption_net`` (features.onnx),
  ``decoder`` (decoder.onnx), i = 0, 1, ... in evaluation order;
* ``features.mean``, ``features.std`` [23] (features.onnx) and
  ``exit.mean``, ``exit.std`` [3] (decoder.onnx).

The decoder's first layer reads ``concat(latent, z)`` (latent first), so its
weight is [68, 64]. Other initializers (e.g. the zero scalar jax2onnx feeds
to Gemm as C) are structural.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
from pathlib import Path
from typing import Iterable, Iterator

import jax.numpy as jnp
import numpy as np

from jax_train import data as data_lib
from jax_train import model as model_lib
from jax_train.checkpoint import Checkpoint

#: model.json format version.
METADATA_VERSION = 1
FEATURES_FILE = "features.onnx"
DECODER_FILE = "decoder.onnx"
METADATA_FILE = "model.json"
PARITY_FILE = "parity.npz"
#: A scale net's graph (jax_train/scale.py): it corrects one decoder, so a new export drops it.
SCALE_FILE = "scale.onnx"
#: Rows of parity.npz (few, since models/ ships it).
PARITY_NPZ_SAMPLES = 256
#: ONNX opset of every graph.
OPSET = 23

#: The networks of each graph, in evaluation order.
GRAPH_NETS = {"features": ("feature_net", "absorption_net"), "decoder": ("decoder",)}
GRAPH_FILES = {"features": FEATURES_FILE, "decoder": DECODER_FILE}


class ModelMismatchError(ValueError):
    """model.json and the ONNX graphs beside it do not describe the same model."""


def graph_io(names_shapes: list[tuple[str, int]]) -> list[dict]:
    """model.json's description of a graph's inputs or outputs, [B, width] float32 each."""
    return [{"name": n, "shape": ["B", w], "dtype": "float32"} for n, w in names_shapes]


def build_metadata(
    ckpt: Checkpoint, arrays: dict[str, dict[str, np.ndarray]], surface_steps: int
) -> dict:
    """The model.json contents for a checkpoint (without the parity numbers and file hashes)."""
    run = ckpt.meta["run"]
    config = model_lib.ModelConfig.from_json(run["model"])
    stats = ckpt.meta["standardization"]
    activations = config.activations()
    networks = {}
    for graph, nets in GRAPH_NETS.items():
        for net in nets:
            layers = []
            for i, act in enumerate(activations[net]):
                w, b = arrays[graph][f"{net}.{i}.weight"], arrays[graph][f"{net}.{i}.bias"]
                layers.append(
                    {
                        "weight": f"{net}.{i}.weight",
                        "weight_shape": list(w.shape),
                        "bias": f"{net}.{i}.bias",
                        "bias_shape": list(b.shape),
                        "activation": act,
                    }
                )
            networks[net] = {"graph": graph, "layers": layers}
    networks["feature_net"]["input"] = "(features - features.mean) / features.std, [B, 23]"
    networks["absorption_net"]["input"] = "latent, [B, 64]"
    networks["decoder"]["input"] = "concat(latent, z), [B, 68], latent first"
    networks["decoder"]["output"] = "standardised exit; exit = output * exit.std + exit.mean"
    history = ckpt.meta["history"]
    validation = [r for r in history if r["split"] == "validation"]
    train_rows = [r for r in history if r["split"] == "train"]
    metric_keys = ("loss", "kl", "exit_mse", "energy_score", "absorption_mse", "absorption_mae")

    def metrics(row: dict) -> dict:
        """The row's metrics; a term the objective does not compute (NaN, absent) is null."""
        value = {k: row.get(k) for k in ("step", *metric_keys)}
        return {k: v if isinstance(v, (int, float)) and math.isfinite(v) else None for k, v in value.items()}
    meta = {
        "format": "learned-sss model",
        "version": METADATA_VERSION,
        "reference": "Vicini, Koltun, Jakob. A Learned Shape-Adaptive Subsurface Scattering Model. ACM TOG 38(4), 2019",
        "features": {
            "names": list(data_lib.FEATURE_NAMES),
            "note": "RAW features: c1..c20 of P in the scaled incident frame, alpha_eff', g, 2 (eta - 1.25); "
            "features.onnx standardises them itself",
        },
        "standardization": {
            "features": {
                "mean": stats["feature_mean"],
                "std": stats["feature_std"],
                "initializers": {"mean": "features.mean", "std": "features.std"},
                "graph": "features",
                "op": "(features - mean) / std",
                "note": "training-split statistics of the data manifest; std < 1e-12 replaced by 1",
            },
            "exit": {
                "mean": stats["exit_mean"],
                "std": stats["exit_std"],
                "initializers": {"mean": "exit.mean", "std": "exit.std"},
                "graph": "decoder",
                "op": "decoder_output * std + mean",
            },
        },
        "latent_features": config.feature_dim,
        "latent_z": config.latent_dim,
        "z_distribution": "standard normal N(0, I)",
        "exit_frame": "scaled incident frame: z along the refracted direction, units of sigma_n",
        "outputs_meaning": {
            "latent": "feature-net output (after its last ReLU), input of the absorption net and decoder",
            "absorption": "predicted absorbed / (absorbed + exited) of the incident config (the data's "
            "absorption.npy); the fraction of light that exits is 1 - absorption",
            "exit": "sampled exit position (before projection onto the mesh), scaled incident frame",
        },
        "layer_convention": (
            "y = activation(x @ weight + bias); weight float32 [in, out] row-major, bias float32 [out]; "
            "relu is exported as Max(x, 0), sigmoid as Sigmoid"
        ),
        "graphs": {
            "features": {
                "file": FEATURES_FILE,
                "inputs": graph_io([("features", config.num_features)]),
                "outputs": graph_io([("latent", config.feature_dim), ("absorption", 1)]),
                "networks": list(GRAPH_NETS["features"]),
                "opset": OPSET,
            },
            "decoder": {
                "file": DECODER_FILE,
                "inputs": graph_io([("latent", config.feature_dim), ("z", config.latent_dim)]),
                "outputs": graph_io([("exit", model_lib.EXIT_DIM)]),
                "networks": list(GRAPH_NETS["decoder"]),
                "opset": OPSET,
            },
        },
        "networks": networks,
        "surface": {
            "steps": surface_steps,
            "trained_steps": config.surface_steps,
            "damping": model_lib.SURFACE_DAMPING,
            "max_step": model_lib.SURFACE_MAX_STEP,
            "op": "steps x: exit -= min(1, max_step / |d|) d, d = P grad P / (|grad P|^2 + damping), "
            "P from features c1..c20; applied by the caller after decoder.onnx",
        },
        "model": config.to_json(),
        "training": {
            "steps": ckpt.step,
            "batch": run["batch"],
            "batch_unit": run["batch_unit"],
            "seed": run["seed"],
            "schedule": run["schedule"],
            "loss_weights": run["weights"],
            "objective": run["objective"],
            "init": run["init"],
            "train_samples": run["num_train"],
            "manifest_sha256": run["manifest_sha256"],
            "frame": run["frame"],
            "ema": run["ema"],  # the exported parameters are the run's moving average when not None
            "last_train": (
                metrics(train_rows[-1]) if train_rows else None
            ),
            "validation": (
                metrics(validation[-1]) if validation else None
            ),
        },
        "parity": {
            "file": PARITY_FILE,
            "arrays": {
                "features": [PARITY_NPZ_SAMPLES, config.num_features],
                "z": [PARITY_NPZ_SAMPLES, config.latent_dim],
                "latent": [PARITY_NPZ_SAMPLES, config.feature_dim],
                "absorption": [PARITY_NPZ_SAMPLES, 1],
                "exit": [PARITY_NPZ_SAMPLES, model_lib.EXIT_DIM],
                "surface_exit": [PARITY_NPZ_SAMPLES, model_lib.EXIT_DIM],
            },
            "source": "JAX (float32, CPU) on fixed inputs",
        },
    }
    if "recipe" in ckpt.meta:  # the config file the run's settings came from (config.py)
        meta["training"]["recipe"] = ckpt.meta["recipe"]
    return meta


def read_metadata(model_dir: str | Path) -> dict:
    """Reads model.json and checks it against the ONNX graphs beside it.

    Checks the version, every graph's input/output names, order and shapes,
    and that every initializer named in ``networks`` and ``standardization``
    exists in its graph with the recorded shape (float32), that the
    standardisation arrays equal the initializers, and that a scale graph
    clips to the ``scale.bound`` that the native backend reads.

    Raises:
      ModelMismatchError: naming the file and the entry that disagree.
    """
    import onnx
    from onnx import numpy_helper

    model_dir = Path(model_dir)
    meta_path = model_dir / METADATA_FILE
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ModelMismatchError(f"{meta_path}: cannot read ({e})") from e
    if meta.get("version") != METADATA_VERSION:
        raise ModelMismatchError(
            f"{meta_path}: version {meta.get('version')!r}; expected {METADATA_VERSION}"
        )
    initializers, clips = {}, {}  # clips: (min, max) input names of each graph's Clip nodes
    for graph, info in meta["graphs"].items():
        path = model_dir / info["file"]
        try:
            proto = onnx.load(str(path))
        except Exception as e:  # onnx raises assorted protobuf / OS errors
            raise ModelMismatchError(f"{path}: cannot load ONNX model ({e})") from e
        for kind, declared in (("inputs", proto.graph.input), ("outputs", proto.graph.output)):
            have = [
                {
                    "name": v.name,
                    "shape": [d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim],
                    "dtype": (
                        "float32"
                        if v.type.tensor_type.elem_type == onnx.TensorProto.FLOAT
                        else str(v.type.tensor_type.elem_type)
                    ),
                }
                for v in declared
            ]
            if have != info[kind]:
                raise ModelMismatchError(
                    f"{path}: graph {kind} are {have}; {METADATA_FILE} says {info[kind]}"
                )
        initializers[graph] = {i.name: numpy_helper.to_array(i) for i in proto.graph.initializer}
        clips[graph] = [tuple(n.input[1:3]) for n in proto.graph.node if n.op_type == "Clip"]

    def check(graph: str, name: str, shape: list[int]) -> np.ndarray:
        file = meta["graphs"][graph]["file"]
        if name not in initializers[graph]:
            raise ModelMismatchError(
                f"{model_dir / file}: no initializer {name} (named in {METADATA_FILE})"
            )
        value = initializers[graph][name]
        if value.dtype != np.float32 or list(value.shape) != list(shape):
            raise ModelMismatchError(
                f"{model_dir / file}: initializer {name} is {value.dtype} {list(value.shape)}; "
                f"{METADATA_FILE} says float32 {list(shape)}"
            )
        return value

    has_scale = ["scale" in meta["graphs"], "scale_net" in meta["networks"], "scale" in meta]
    if any(has_scale) and not all(has_scale):
        raise ModelMismatchError(
            f"{meta_path}: graphs.scale, networks.scale_net and scale must come together (have {has_scale})"
        )
    if all(has_scale):
        bound = meta["scale"].get("bound")
        if not (isinstance(bound, (int, float)) and 0 < bound < math.inf):
            raise ModelMismatchError(f"{meta_path}: scale.bound {bound!r}; want a positive finite number")
        # The graph clips for ORT and Python, model.json's bound for the native backend: one number.
        clipped = [
            tuple(float(initializers["scale"].get(name, np.nan)) for name in pair) for pair in clips["scale"]
        ]
        if clipped != [(float(np.float32(-bound)), float(np.float32(bound)))]:
            raise ModelMismatchError(
                f"{model_dir / meta['graphs']['scale']['file']}: the graph clips log_scale to {clipped}; "
                f"{METADATA_FILE} says scale.bound {bound}"
            )
        for key in ("mean", "std"):
            want = np.asarray(meta["standardization"]["features"][key], np.float32)
            have = initializers["scale"].get(f"features.{key}")
            if have is None or not np.array_equal(have, want):
                raise ModelMismatchError(
                    f"{model_dir / meta['graphs']['scale']['file']}: features.{key} differs from "
                    f"standardization.features.{key} in {METADATA_FILE}"
                )
    for net, info in meta["networks"].items():
        for layer in info["layers"]:
            check(info["graph"], layer["weight"], layer["weight_shape"])
            check(info["graph"], layer["bias"], layer["bias_shape"])
    for group, info in meta["standardization"].items():
        for key in ("mean", "std"):
            want = np.asarray(info[key], np.float32)
            value = check(info["graph"], info["initializers"][key], list(want.shape))
            if not np.array_equal(value, want):
                raise ModelMismatchError(
                    f"{model_dir / meta['graphs'][info['graph']]['file']}: initializer "
                    f"{info['initializers'][key]} differs from standardization.{group}.{key} in {METADATA_FILE}"
                )
    return meta


def load_exported(model_dir: str | Path) -> tuple[dict, model_lib.Params, data_lib.Standardization]:
    """Rebuilds parameters and standardisation from the ONNX initializers named in model.json.

    This is what the Rust native MLP does; the round trip proves the metadata
    is sufficient.

    Returns:
      (metadata, params of every network model.json lists (feature_net, absorption_net,
      decoder, and scale_net where jax_train/scale.py added one), standardisation).
    """
    from onnx import numpy_helper
    import onnx

    model_dir = Path(model_dir)
    meta = read_metadata(model_dir)
    inits = {
        graph: {
            i.name: numpy_helper.to_array(i)
            for i in onnx.load(str(model_dir / info["file"])).graph.initializer
        }
        for graph, info in meta["graphs"].items()
    }
    params = {
        net: tuple(
            model_lib.Dense(
                jnp.asarray(inits[info["graph"]][l["weight"]]),
                jnp.asarray(inits[info["graph"]][l["bias"]]),
            )
            for l in info["layers"]
        )
        for net, info in meta["networks"].items()
    }
    s = meta["standardization"]
    stats = data_lib.Standardization(
        feature_mean=inits["features"][s["features"]["initializers"]["mean"]],
        feature_std=inits["features"][s["features"]["initializers"]["std"]],
        exit_mean=inits["decoder"][s["exit"]["initializers"]["mean"]],
        exit_std=inits["decoder"][s["exit"]["initializers"]["std"]],
    )
    return meta, params, stats


@contextlib.contextmanager
def staging(folder: Path, writer: str) -> Iterator[Path]:
    """A fresh temporary folder inside ``folder`` in which ``writer`` writes and checks its
    files before :func:`publish`; removed afterwards, whatever happens."""
    tmp = folder / f".{writer}-tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def files_sha256(folder: Path, names: Iterable[str]) -> dict[str, str]:
    """model.json's ``files_sha256`` entries of the named files in ``folder``."""
    return {name: hashlib.sha256((folder / name).read_bytes()).hexdigest() for name in names}


def write_metadata(folder: Path, meta: dict) -> None:
    """Writes ``meta`` as ``folder``'s model.json."""
    (folder / METADATA_FILE).write_text(json.dumps(meta, indent=2) + "\n")


def publish(staged: Path, folder: Path, names: Iterable[str], stale: Iterable[str] = ()) -> None:
    """Moves the checked files ``names`` from ``staged`` into ``folder`` (a rename each) and
    deletes the ``stale`` ones that belonged to the model they replace."""
    for name in names:
        os.replace(staged / name, folder / name)
    for name in stale:
        (folder / name).unlink(missing_ok=True)
