"""What a measurement of a model against the polynomial tracer reads and draws.

* Evaluation sets (``sss gen-data --evaluation``, 8192 tracer exits per config):
  ``load_eval_set`` and ``floored_configs``, which keeps the configs with the 2 x ``SAMPLES``
  exits a noise floor needs.
* Samplers ``(features [23], z [n, 4]) -> (exits [n, 3] float64, absorption)``: the exported
  ONNX graphs (``onnx_sampler``), a training checkpoint in JAX (``checkpoint_sampler``) or
  parameters in memory (``params_sampler``), each followed by the model's surface steps;
  ``mirror_symmetrized`` draws half the exits from the config's mirror image, as the
  renderer does.
* ``decoded_exit_study``: the command line and set-up of the studies that rework the shipped
  model's decoded exits (``bench/experiments/moment_oracle.py``, ``reachability.py``).
"""
from __future__ import annotations

import argparse
import functools
import os
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort

from bench.common import read_json
from jax_train import data as data_lib

SAMPLES = 4096
MESH_FAMILY = 7  # configs.npy 'family' of user meshes (after the 7 procedural families)


def tracer_halves(exits: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The first and second SAMPLES tracer exits of a config, float64; None where it
    has fewer than 2 x SAMPLES (very low albedo): too few for a noise floor."""
    if len(exits) < 2 * SAMPLES:
        return None
    return np.asarray(exits[:SAMPLES], np.float64), np.asarray(exits[SAMPLES : 2 * SAMPLES], np.float64)


def load_eval_set(data: Path, model_frame: str | None = None):
    """(config row, features [23], tracer exits [n, 3]) per config of an evaluation set
    whose incident frame suits a model trained in ``model_frame`` (data.FRAMES; None:
    no model reads the features)."""
    try:
        # The reader training uses: the same version and column-layout checks.
        manifest, _ = data_lib.read_manifest(data)
    except data_lib.DataError as e:
        sys.exit(f"error: {e}")
    if not manifest["parameters"].get("evaluation"):
        sys.exit(f"{data}: not an evaluation set (make one with `sss gen-data --evaluation`)")
    frame = data_lib.FRAMES.get(manifest["version"])
    # A model of the authors' frame trained on every rotation about z: any frame suits it.
    if model_frame not in (None, "authors") and frame != model_frame:
        sys.exit(f"{data}: features in the {frame} frame; the model reads the {model_frame} frame "
                 f"(make the set with `sss gen-data --frame {model_frame}`)")
    columns = manifest["layout"]["configs"]
    for shard in manifest["shards"]:
        d = data / shard["name"]
        features = np.load(d / "features.npy", mmap_mode="r")
        exits = np.load(d / "exits.npy", mmap_mode="r")
        index = np.load(d / "config_index.npy")
        configs = np.load(d / "configs.npy")
        instances = data_lib.instance_descriptions(d)
        starts = np.searchsorted(index, configs[:, columns.index("config")])
        counts = np.diff(np.append(starts, len(index)))
        for row, start, count in zip(configs, starts, counts):
            config = dict(zip(columns, row))
            config["description"] = instances[int(config["instance"])]
            yield config, features[start], exits[start : start + count]


def floored_configs(data: Path, model_frame: str | None = None, stop: int | None = None, start: int = 0, every: int = 1):
    """``(config, features, a, b)`` of the configs n of :func:`load_eval_set` with start <= n < stop
    and n % every == 0 that have the tracer exits a noise floor needs (:func:`tracer_halves`: a is
    what a model is compared with, b the floor's second set)."""
    for n, (config, features, exits) in enumerate(load_eval_set(data, model_frame)):
        if stop is not None and n >= stop:
            break
        if n < start or n % every:
            continue
        halves = tracer_halves(exits)
        if halves is not None:
            yield config, features, *halves


def surface_stepper(steps: int):
    """``(features [23], exits [n, 3]) -> exits float64`` after the model's surface steps
    (model.json ``surface``); built once per sampler, importing JAX only when there are steps."""
    if steps == 0:
        return lambda features, exits: np.asarray(exits, np.float64)
    from jax_train import model as model_lib

    def apply(features, exits):
        coefficients = features[None, : model_lib.NUM_COEFFICIENTS].astype(np.float32)
        return np.asarray(model_lib.project_to_surface(coefficients, exits, steps), np.float64)

    return apply


def onnx_sampler(model: Path, steps: int | None, scale: bool = True):
    """(features [23], z [n, 4]) -> (exits [n, 3] float64, absorption) through the exported graphs,
    the scale net's factor where the model has one (``scale``) and ``steps`` surface steps (None:
    those that model.json prescribes); with the latent size and the model's incident frame
    (data.FRAMES)."""
    meta = read_json(model / "model.json")
    on_surface = surface_stepper(meta.get("surface", {}).get("steps", 0) if steps is None else steps)
    options = ort.SessionOptions()
    options.intra_op_num_threads = os.cpu_count() or 1
    features_graph = ort.InferenceSession(str(model / meta["graphs"]["features"]["file"]), options)
    decoder = ort.InferenceSession(str(model / meta["graphs"]["decoder"]["file"]), options)
    scale_graph = (
        ort.InferenceSession(str(model / meta["graphs"]["scale"]["file"]), options)
        if scale and "scale" in meta["graphs"] else None
    )

    def sample(features, z):
        row = {"features": features[None, :].astype(np.float32)}
        latent, absorption = features_graph.run(["latent", "absorption"], row)
        exits = decoder.run(["exit"], {"latent": np.repeat(latent, len(z), 0), "z": z})[0]
        if scale_graph is not None:
            exits = exits * np.exp(scale_graph.run(["log_scale"], {**row, "latent": latent})[0][0, 0])
        return on_surface(features, exits), float(absorption[0, 0])

    return sample, meta["latent_z"], meta["training"].get("frame", "authors")


def checkpoint_sampler(path: Path, steps: int | None):
    """The same from a training checkpoint: export's render-time functions, in JAX
    (None: the training run's surface steps)."""
    from jax_train import model as model_lib
    from jax_train import train as train_lib

    ckpt = train_lib.load_checkpoint(path)
    config = model_lib.ModelConfig.from_json(ckpt.meta["run"]["model"])
    stats = data_lib.Standardization.from_json(ckpt.meta["standardization"])
    sample = params_sampler(ckpt.model_params, stats, config.surface_steps if steps is None else steps)
    return sample, config.latent_dim, ckpt.meta["run"]["frame"]


@functools.cache
def _jitted_graphs():
    """export's render-time functions compiled once, parameters as arguments: a
    sampler of new parameters (``bench/experiments/capacity.py`` evaluates many) reuses them."""
    import jax

    from jax_train import export as export_lib

    features = jax.jit(lambda arrays, x: export_lib.features_fn(arrays)(x))
    decoder = jax.jit(lambda arrays, latent, z: export_lib.decoder_fn(arrays)(latent, z))
    return features, decoder


def params_sampler(params, stats: data_lib.Standardization, steps: int):
    """The sampler of parameters in memory (a run being trained), with ``steps`` surface steps."""
    import jax.numpy as jnp

    from jax_train import export as export_lib

    on_surface = surface_stepper(steps)
    arrays = export_lib.graph_params(params, stats)
    features_graph, decoder = _jitted_graphs()

    def sample(features, z):
        latent, absorption = features_graph(arrays["features"], features[None, :].astype(np.float32))
        exits = decoder(arrays["decoder"], jnp.repeat(latent, len(z), 0), z)
        return on_surface(features, exits), float(absorption[0, 0])

    return sample


def mirror_symmetrized(sample):
    """The sampler that draws half its exits from the config and half from its mirror
    image, mirrored back (model.MIRROR_FEATURE_SIGNS); absorption their mean."""
    from jax_train import model as model_lib

    def symmetric(features, z):
        half = len(z) // 2
        direct, absorption = sample(features, z[:half])
        mirrored, mirrored_absorption = sample(features * model_lib.MIRROR_FEATURE_SIGNS, z[half:])
        exits = np.concatenate([direct, mirrored * model_lib.MIRROR_EXIT_SIGNS])
        return exits, 0.5 * (absorption + mirrored_absorption)

    return symmetric


def decoded_exit_study(description: str, extra=None):
    """What the scripts that rework the shipped model's decoded exits per config share
    (moment_oracle.py, reachability.py): their command line (--model, --data, --configs,
    --start, --seed, --out, and what ``extra(parser)`` adds), parsed, with the model's
    mirrored sampler of decoded exits (the scale net in, no surface steps), its latent
    size, the model's surface steps and an rng of --seed."""
    parser = argparse.ArgumentParser(description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", type=Path, required=True, help="an exported model folder")
    parser.add_argument("--data", type=Path, required=True, help="an evaluation set (sss gen-data --evaluation)")
    parser.add_argument("--configs", type=int, default=240, help="only configs before N (default 240)")
    parser.add_argument("--start", type=int, default=0, help="skip the configs before this one")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    if extra is not None:
        extra(parser)
    args = parser.parse_args()
    sample, latent_z, frame = onnx_sampler(args.model, 0)
    on_surface = surface_stepper(read_json(args.model / "model.json")["surface"]["steps"])
    configs = floored_configs(args.data, frame, args.configs, args.start)
    return args, configs, mirror_symmetrized(sample), latent_z, on_surface, np.random.default_rng(args.seed)
