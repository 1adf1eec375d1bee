"""Exports a training checkpoint as two ONNX graphs plus metadata for the renderer.

Usage::

    python jax_train/export.py --checkpoint out/train-v1/checkpoint.npz --out models/

Writes into ``--out``:

* ``features.onnx``: input ``features`` [B, 23] float32, RAW features (the
  graph's first ops are ``(x - features.mean) / features.std``); outputs
  ``latent`` [B, 64] (feature net) and ``absorption`` [B, 1] (absorption net).
* ``decoder.onnx``: inputs ``latent`` [B, 64] and ``z`` [B, 4]; output
  ``exit`` [B, 3], the exit position in the scaled incident frame (units of
  sigma_n): the decoder's standardised output times ``exit.std`` plus
  ``exit.mean``.
* ``model.json``: the metadata below (:func:`read_metadata` checks it against
  the graphs).
* ``parity.npz``: 256 fixed inputs (few, since models/ ships it) and the JAX
  outputs for them (``features`` [256, 23], ``z`` [256, 4], ``latent``
  [256, 64], ``absorption`` [256, 1], ``exit`` [256, 3], ``surface_exit``
  [256, 3], all float32), for Rust-side parity tests.

Surface steps (``model.json`` ``surface``): with ``ModelConfig.surface_steps``
> 0 a sampled exit is ``decoder.onnx``'s output after that many damped Newton
steps onto P = 0 (:func:`model.project_to_surface`). They stay outside the
graphs: the caller holds P (features c1..c20) and applies them, in Rust as
in ``bench/model_quality.py``; ``surface_exit`` is their JAX result for the
parity rows' ``exit``. ``--surface-steps K`` exports K steps instead of the
training run's: the steps have no parameters, and more of them bring a sample
closer to P = 0 (``surface.trained_steps`` keeps the training count).

B is a dynamic dimension (``dim_param`` "B").

ONNX initializer names. jax2onnx names captured constants ``const_<n>`` in
trace order, which is neither stable nor meaningful. The graphs are therefore
traced with *tag* arrays (distinct pseudo-random values, one per parameter),
each tag is located among the initializers by exact value, and the
initializer is renamed and refilled with the real parameter. Names:

* ``<net>.<i>.weight`` float32 [in, out] (row-major; the layer computes
  ``y = act(x @ weight + bias)``) and ``<net>.<i>.bias`` float32 [out], with
  ``<net>`` in ``feature_net``, ``absorption_net`` (features.onnx),
  ``decoder`` (decoder.onnx), i = 0, 1, ... in evaluation order;
* ``features.mean``, ``features.std`` [23] (features.onnx) and
  ``exit.mean``, ``exit.std`` [3] (decoder.onnx).

The decoder's first layer reads ``concat(latent, z)`` (latent first), so its
weight is [68, 64]. Other initializers (e.g. the zero scalar jax2onnx feeds
to Gemm as C) are structural.

The export is written to a temporary folder, checked with onnxruntime
against JAX on 10 000 random inputs (max abs difference <= 1e-5 on every
output) and against its own metadata, and only then renamed into ``--out``;
a model that fails is not written.
A ``scale.onnx`` in ``--out`` (``jax_train/scale.py``, which corrects one
decoder's exit scale) is removed: it belongs to the model being replaced.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import shutil
import sys
from pathlib import Path
from typing import Callable, NamedTuple

if __package__ in (None, ""):  # run as `python jax_train/export.py`
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from jax_train.venv import use_project_venv

    use_project_venv()

import jax
import jax.numpy as jnp
import numpy as np

from jax_train import data as data_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402
from jax_train import train as train_lib  # noqa: E402

#: model.json format version.
METADATA_VERSION = 1
FEATURES_FILE = "features.onnx"
DECODER_FILE = "decoder.onnx"
METADATA_FILE = "model.json"
PARITY_FILE = "parity.npz"
#: A scale net's graph (jax_train/scale.py): it corrects one decoder, so a new export drops it.
SCALE_FILE = "scale.onnx"
#: Largest accepted |onnxruntime - JAX| on any output element.
PARITY_TOLERANCE = 1e-5
PARITY_SAMPLES = 10_000
#: Seeds of the verification inputs and of the shipped parity inputs.
VERIFY_SEED = 1
PARITY_NPZ_SEED = 2
PARITY_NPZ_SAMPLES = 256
OPSET = 23

#: The networks of each graph, in evaluation order.
GRAPH_NETS = {"features": ("feature_net", "absorption_net"), "decoder": ("decoder",)}
GRAPH_FILES = {"features": FEATURES_FILE, "decoder": DECODER_FILE}


class ExportError(RuntimeError):
    """The exported graphs disagree with JAX, or a conversion step failed."""


class ModelMismatchError(ValueError):
    """model.json and the ONNX graphs beside it do not describe the same model."""


class Exported(NamedTuple):
    """What an export produced (paths are in the final folder)."""

    metadata: dict
    max_abs_diff: dict[str, float]


# ---- The exported functions ---------------------------------------------------


def graph_params(
    params: model_lib.Params, stats: data_lib.Standardization
) -> dict[str, dict[str, np.ndarray]]:
    """Named arrays of each graph, in the graph's evaluation order.

    Returns:
      ``{"features": {name: array}, "decoder": {name: array}}``, float32.
    """
    named = model_lib.named_arrays(params)
    out = {}
    for graph, nets in GRAPH_NETS.items():
        arrays = {}
        if graph == "features":
            arrays["features.mean"] = stats.feature_mean
            arrays["features.std"] = stats.feature_std
        for net in nets:
            arrays.update({k: v for k, v in named.items() if k.split(".")[0] == net})
        if graph == "decoder":
            arrays["exit.std"] = stats.exit_std
            arrays["exit.mean"] = stats.exit_mean
        out[graph] = {k: np.asarray(v, np.float32) for k, v in arrays.items()}
    return out


def _layers(arrays: dict[str, np.ndarray], net: str) -> tuple[model_lib.Dense, ...]:
    count = sum(1 for k in arrays if k.startswith(f"{net}.") and k.endswith(".weight"))
    return tuple(
        model_lib.Dense(arrays[f"{net}.{i}.weight"], arrays[f"{net}.{i}.bias"])
        for i in range(count)
    )


def features_fn(
    arrays: dict[str, np.ndarray],
) -> Callable[[jax.Array], tuple[jax.Array, jax.Array]]:
    """``features [B, 23] raw -> (latent [B, 64], absorption [B, 1])`` with captured constants."""
    params = {net: _layers(arrays, net) for net in GRAPH_NETS["features"]}

    def fn(features):
        x = train_lib.standardize(features, arrays["features.mean"], arrays["features.std"])
        latent = model_lib.feature_net(params, x)
        return latent, model_lib.absorption_net(params, latent)

    return fn


def decoder_fn(arrays: dict[str, np.ndarray]) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """``(latent [B, 64], z [B, 4]) -> exit [B, 3]`` in the scaled local frame."""
    params = {"decoder": _layers(arrays, "decoder")}

    def fn(latent, z):
        return model_lib.decoder(params, latent, z) * arrays["exit.std"] + arrays["exit.mean"]

    return fn


# ---- Conversion ----------------------------------------------------------------


def _tags(arrays: dict[str, np.ndarray], seed: int) -> dict[str, np.ndarray]:
    """Distinct pseudo-random stand-ins with the shapes of ``arrays``."""
    rng = np.random.default_rng(seed)
    return {k: (rng.standard_normal(v.shape) + 3.0).astype(np.float32) for k, v in arrays.items()}


def trace_named(
    graph: str,
    fn_of: Callable[[dict[str, np.ndarray]], Callable],
    arrays: dict[str, np.ndarray],
    specs: list[tuple[str, int]],
    inputs: list[str],
    outputs: list[str],
):
    """Traces ``fn_of(arrays)`` with jax2onnx and gives its parameters stable names.

    Args:
      graph: the graph's name (model name ``learned_sss_<graph>``, tag seed).
      fn_of: builds the exported function from named arrays.
      arrays: the graph's named parameters.
      specs: input shapes, (dynamic batch name, width) each.
      inputs, outputs: the graph's input and output names.

    Returns:
      The onnx.ModelProto, with initializers named and shaped as ``arrays``.

    Raises:
      ExportError: if a parameter cannot be located among the initializers.
    """
    import onnx
    from jax2onnx import to_onnx
    from onnx import numpy_helper

    tags = _tags(arrays, seed=sum(map(ord, graph)))
    proto = to_onnx(
        fn_of(tags),
        specs,
        model_name=f"learned_sss_{graph}",
        opset=OPSET,
        input_names=inputs,
        output_names=outputs,
    )

    by_value = {}
    for init in proto.graph.initializer:
        value = numpy_helper.to_array(init)
        if value.dtype == np.float32 and value.size > 0:
            by_value.setdefault((value.size, value.tobytes()), []).append(init)
    for name, tag in tags.items():
        found = by_value.get((tag.size, tag.tobytes()), [])
        if len(found) != 1:
            raise ExportError(
                f"{graph}: parameter {name} {list(tag.shape)} found in {len(found)} ONNX initializers "
                "(expected exactly 1); the jax2onnx graph layout is not what export.py expects"
            )
        init = found[0]
        old = init.name
        init.CopyFrom(numpy_helper.from_array(arrays[name], name=name))
        for node in proto.graph.node:
            for i, inp in enumerate(node.input):
                if inp == old:
                    node.input[i] = name
    proto.producer_name = "learned-sss jax_train/export.py"
    onnx.checker.check_model(proto, full_check=True)
    return proto


def convert(graph: str, arrays: dict[str, np.ndarray], config: model_lib.ModelConfig):
    """One of the VAE's graphs, "features" or "decoder", by :func:`trace_named`."""
    if graph == "features":
        return trace_named(
            graph, features_fn, arrays, [("B", config.num_features)], ["features"], ["latent", "absorption"]
        )
    return trace_named(
        graph, decoder_fn, arrays, [("B", config.feature_dim), ("B", config.latent_dim)], ["latent", "z"], ["exit"]
    )


# ---- Metadata -------------------------------------------------------------------


def _io(names_shapes: list[tuple[str, int]]) -> list[dict]:
    return [{"name": n, "shape": ["B", w], "dtype": "float32"} for n, w in names_shapes]


def build_metadata(
    ckpt: train_lib.Checkpoint, arrays: dict[str, dict[str, np.ndarray]], surface_steps: int
) -> dict:
    """The model.json contents for a checkpoint (without the parity numbers)."""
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
    return {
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
                "inputs": _io([("features", config.num_features)]),
                "outputs": _io([("latent", config.feature_dim), ("absorption", 1)]),
                "networks": list(GRAPH_NETS["features"]),
                "opset": OPSET,
            },
            "decoder": {
                "file": DECODER_FILE,
                "inputs": _io([("latent", config.feature_dim), ("z", config.latent_dim)]),
                "outputs": _io([("exit", model_lib.EXIT_DIM)]),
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


# ---- Verification and the export itself --------------------------------------------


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
    ckpt = train_lib.load_checkpoint(checkpoint)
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
    tmp = out / f".export-tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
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
        meta["files_sha256"] = {
            name: hashlib.sha256((tmp / name).read_bytes()).hexdigest()
            for name in (FEATURES_FILE, DECODER_FILE, PARITY_FILE)
        }
        (tmp / METADATA_FILE).write_text(json.dumps(meta, indent=2) + "\n")
        read_metadata(tmp)
        for name in (FEATURES_FILE, DECODER_FILE, PARITY_FILE, METADATA_FILE):
            os.replace(tmp / name, out / name)
        (out / SCALE_FILE).unlink(missing_ok=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return Exported(meta, diffs)


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--checkpoint", type=Path, required=True, help="checkpoint.npz written by train.py"
    )
    p.add_argument("--out", type=Path, required=True, help="model folder (e.g. models/)")
    p.add_argument(
        "--surface-steps", type=int, default=None, help="surface steps the model prescribes (default: the training run's)"
    )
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
