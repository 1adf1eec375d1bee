"""The scale net: a per-config correction of an exported model's exit scale.

Usage::

    python jax_train/scale.py --model models --data data/v4 --work out/scale-v9
    python jax_train/scale.py --config jax_train/configs/shipped.toml --stage scale

Why. Per config, the decoder's scale s = log mean |exit| (the exit's
distance from the entry, scaled incident frame) is off by ~6% rms, both
ways, and every decoder trained on the same configs errs the same way. A
regression trained for that one number on the same configs errs otherwise,
so the two estimates average to a better one (README "Against the bar").
The renderer multiplies each decoded exit by exp(log_scale) about the entry,
before the surface steps; log_scale = w (teacher - s_model), distilled into a
network small enough to run per query that reads the standardised features
and the feature net's latent features (from which s_model is easy to read).

Phases, each written atomically into ``--work`` and skipped when its file is
there (a rerun resumes after the last finished one):

1. ``targets.npz``: per config of ``--data``, the features as the model is
   asked about them (the mirror image for a random half: the renderer asks
   about either), s_tracer from the config's tracer exits, their count and
   split, and s_model from ``--samples`` of the model's own exits after its
   surface steps.
2. ``teacher.npz``: a wide regression of s_tracer on the standardised
   features, on training configs with at least ``--min-exits`` exits (their
   s_tracer is noisy: 64 exits give ~9%).
3. ``student.npz``: a small net on [features, latent] fitted to teacher -
   s_model on every training config (s_model's sampling noise averages out), and
   the weight w that fits w x student to s_tracer - s_model on the
   validation split by least squares (noise in s_tracer averages out).

Then ``scale.onnx`` (``features`` [B, 23] raw and ``latent`` [B, 64] ->
``log_scale`` [B, 1], w folded into the last layer, clipped to
+-``--bound``) is traced with jax2onnx, checked against JAX on 10 000
inputs, added to ``--model``'s ``model.json`` (``graphs.scale``,
``networks.scale_net``, ``scale``) with its parity rows in ``parity.npz``,
and the files are replaced only after :func:`model_folder.read_metadata` accepts
the new folder.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
import time
from pathlib import Path
from typing import NamedTuple

if __package__ in (None, ""):  # run as `python jax_train/scale.py`
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from jax_train.venv import use_project_venv

    use_project_venv()

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jax_train import config as config_lib  # noqa: E402
from jax_train import data as data_lib  # noqa: E402
from jax_train import export as export_lib  # noqa: E402
from jax_train import losses as losses_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402
from jax_train import model_folder as folder_lib  # noqa: E402
from jax_train import onnx_graphs as graphs_lib  # noqa: E402
from jax_train import train as train_lib  # noqa: E402
from jax_train.files import atomic_write_bytes  # noqa: E402

SCALE_FILE = folder_lib.SCALE_FILE
NET = "scale_net"
#: |log_scale| is clipped to this by default (factors 0.61 to 1.65): all but 392 of the
#: shipped net's corrections on data/v4's 1 048 064 configs lie within it, and a ReLU net far
#: from its data extrapolates linearly (features at +-3 std drawn independently reach -10).
BOUND = 0.5


class Fit(NamedTuple):
    """How one regression is trained (Adam, cosine decay, MSE)."""

    widths: tuple[int, ...]
    steps: int
    batch: int = 2048
    lr: float = 1e-3
    seed: int = 0


# ---- Targets ----------------------------------------------------------------


def log_mean_distance(exits: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(log mean |exit|, count) of each run of rows beginning at ``starts``."""
    distance = np.linalg.norm(exits.astype(np.float64), axis=1)
    count = np.diff(np.r_[starts, len(exits)])
    return np.log(np.add.reduceat(distance, starts) / count), count


def model_scale_fn(params: model_lib.Params, stats: data_lib.Standardization, steps: int, samples: int):
    """``(raw features [B, 23], key) -> s_model [B]``: log mean |exit| of ``samples`` prior
    draws per row, decoded and put through ``steps`` surface steps as at render time."""

    @jax.jit
    def fn(features, key):
        x = losses_lib.standardize(features, stats.feature_mean, stats.feature_std)
        latent = model_lib.feature_net(params, x)
        coefficients = features[:, : model_lib.NUM_COEFFICIENTS]
        exits = losses_lib.prior_samples(params, latent, coefficients, key, samples, stats, steps)
        exits = exits * stats.exit_std + stats.exit_mean  # [B, samples, 3], raw
        return jnp.log(jnp.linalg.norm(exits, axis=-1).mean(axis=1))

    return fn


def config_targets(
    data: Path, params: model_lib.Params, stats: data_lib.Standardization, steps: int, samples: int, seed: int,
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """Phase 1 (module docstring): one row per config of ``data``.

    Raises:
      data_lib.DataError: naming the shard, as training's reader does.
    """
    from tqdm import tqdm

    manifest, sha = data_lib.read_manifest(data)
    rng = np.random.default_rng(seed)
    columns: dict[str, list[np.ndarray]] = {k: [] for k in ("features", "s_tracer", "count", "split")}
    for entry in tqdm(manifest["shards"], desc="configs", disable=not progress, unit="shard"):
        for code, split in zip((data_lib.SPLIT_TRAIN, data_lib.SPLIT_VALIDATION), data_lib.load_shard(data, entry)):
            if split.size == 0:
                continue
            starts = np.flatnonzero(np.r_[True, split.config[1:] != split.config[:-1]])
            s, count = log_mean_distance(split.exits, starts)
            columns["features"].append(split.features[starts])
            columns["s_tracer"].append(s)
            columns["count"].append(count)
            columns["split"].append(np.full(len(starts), code, np.uint8))
    out = {k: np.concatenate(v) for k, v in columns.items()}
    mirrored = rng.random(len(out["count"])) < 0.5
    out["features"] = np.where(
        mirrored[:, None], out["features"] * model_lib.MIRROR_FEATURE_SIGNS, out["features"]
    ).astype(np.float32)
    out["s_tracer"] = out["s_tracer"].astype(np.float32)
    fn = model_scale_fn(params, stats, steps, samples)
    key = jax.random.PRNGKey(seed)
    block = 4096
    s_model = []
    for i in tqdm(range(0, len(mirrored), block), desc="model scale", disable=not progress, unit="block"):
        rows = out["features"][i : i + block]
        pad = block - len(rows)  # one compiled shape for every block
        padded = np.concatenate([rows, np.repeat(rows[-1:], pad, axis=0)]) if pad else rows
        s_model.append(np.asarray(fn(padded, jax.random.fold_in(key, i)))[: len(rows)])
    out["s_model"] = np.concatenate(s_model).astype(np.float32)
    out["mirrored"] = mirrored
    out["manifest_sha256"] = np.array(sha)
    return out


# ---- Regressions ------------------------------------------------------------


def init_net(widths: tuple[int, ...], inputs: int, seed: int) -> tuple[model_lib.Dense, ...]:
    """He-normal ReLU layers ``inputs -> widths -> 1``, zero biases."""
    key = jax.random.PRNGKey(seed)
    sizes = [inputs, *widths, 1]
    layers = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        key, k = jax.random.split(key)
        layers.append(model_lib.Dense(jax.random.normal(k, (a, b)) * np.sqrt(2.0 / a), jnp.zeros(b)))
    return tuple(layers)


def apply_net(layers: tuple[model_lib.Dense, ...], x: jax.Array) -> jax.Array:
    """ReLU MLP with a linear output, [B, in] -> [B]."""
    acts = ("relu",) * (len(layers) - 1) + ("linear",)
    return model_lib.mlp(layers, acts, x)[:, 0]


def fit(x: np.ndarray, y: np.ndarray, how: Fit, progress: bool = True, desc: str = "fit") -> tuple[model_lib.Dense, ...]:
    """Least squares of ``y`` on ``x`` by minibatch Adam; deterministic given ``how.seed``.

    The output layer starts at weight 0 and bias mean(y): the net starts at the
    best constant, so it learns only the variation.
    """
    from tqdm import tqdm

    layers = list(init_net(how.widths, x.shape[1], how.seed))
    layers[-1] = model_lib.Dense(jnp.zeros_like(layers[-1].weight), jnp.full(1, float(np.mean(y))))
    layers = tuple(layers)
    opt = optax.adam(optax.cosine_decay_schedule(how.lr, how.steps))
    state = opt.init(layers)

    @jax.jit
    def step(layers, state, xb, yb):
        loss, grads = jax.value_and_grad(lambda p: jnp.mean((apply_net(p, xb) - yb) ** 2))(layers)
        updates, state = opt.update(grads, state)
        return optax.apply_updates(layers, updates), state, loss

    rng = np.random.default_rng(how.seed)
    bar = tqdm(range(how.steps), desc=desc, disable=not progress, unit="step", dynamic_ncols=True)
    for i in bar:
        rows = rng.integers(0, len(x), how.batch)
        layers, state, loss = step(layers, state, x[rows], y[rows])
        if i % 1000 == 0:
            bar.set_postfix(rms=f"{float(loss) ** 0.5:.4f}")
    return layers


def in_blocks(fn, x: np.ndarray, block: int = 65536) -> np.ndarray:
    """``fn`` (jitted) on all rows of ``x``, ``block`` rows at a time."""
    fn = jax.jit(fn)
    return np.concatenate([np.asarray(fn(x[i : i + block])) for i in range(0, len(x), block)])


def predict(layers: tuple[model_lib.Dense, ...], x: np.ndarray) -> np.ndarray:
    """The net on all rows of ``x``."""
    return in_blocks(lambda b: apply_net(layers, b), x)


def shrink_weight(prediction: np.ndarray, residual: np.ndarray) -> float:
    """The w minimising |w prediction - residual|^2 (0 when the prediction is 0)."""
    p = prediction.astype(np.float64)
    norm = float(p @ p)
    return float(p @ residual) / norm if norm > 0 else 0.0


def rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(a, dtype=np.float64))))


# ---- Phases and files ---------------------------------------------------------


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """np.savez, atomically."""
    import io

    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    atomic_write_bytes(path, buffer.getvalue())


def layers_to_arrays(layers: tuple[model_lib.Dense, ...]) -> dict[str, np.ndarray]:
    return {f"{NET}.{i}.{part}": np.asarray(getattr(l, part), np.float32)
            for i, l in enumerate(layers) for part in ("weight", "bias")}


def arrays_to_layers(arrays) -> tuple[model_lib.Dense, ...]:
    count = sum(1 for k in arrays if k.startswith(f"{NET}.") and k.endswith(".weight"))
    return tuple(
        model_lib.Dense(jnp.asarray(arrays[f"{NET}.{i}.weight"]), jnp.asarray(arrays[f"{NET}.{i}.bias"]))
        for i in range(count)
    )


def student_inputs(standardised: jax.Array, latent: jax.Array) -> jax.Array:
    """The student's input row: [standardised features (23), latent features (64)]."""
    return jnp.concatenate([standardised, latent], axis=-1)


def scale_fn(arrays: dict[str, np.ndarray], bound: float):
    """``(features [B, 23] raw, latent [B, 64]) -> log_scale [B, 1]`` with captured constants
    (the exported graph), clipped to +-bound."""
    layers = arrays_to_layers(arrays)

    def fn(features, latent):
        x = losses_lib.standardize(features, arrays["features.mean"], arrays["features.std"])
        return jnp.clip(apply_net(layers, student_inputs(x, latent))[:, None], -bound, bound)

    return fn


def train_scale(
    model: Path, data: Path, work: Path, teacher: Fit, student: Fit, samples: int, min_exits: int, seed: int,
    progress: bool = True, bound: float = BOUND,
) -> tuple[dict[str, np.ndarray], dict]:
    """Runs (or resumes) the three phases; returns the student's named arrays (w folded in,
    with the standardisation) and the numbers that go into model.json's ``scale``."""
    if not 0 < bound < float("inf"):
        raise graphs_lib.ExportError(f"--bound {bound}: want a positive finite clip")
    meta, params, stats = folder_lib.load_exported(model)
    steps = int(meta.get("surface", {}).get("steps", 0))
    work.mkdir(parents=True, exist_ok=True)
    # What each phase's file was made from; a rerun with other inputs is refused.
    vae = hashlib.sha256(
        b"".join((model / name).read_bytes() for name in (folder_lib.FEATURES_FILE, folder_lib.DECODER_FILE))
    ).hexdigest()
    made_from = {
        "targets": json.dumps({"manifest": data_lib.read_manifest(data)[1], "model": vae, "samples": samples,
                               "seed": seed, "surface_steps": steps}),  # fmt: skip
    }
    made_from["teacher"] = json.dumps({"fit": teacher._asdict(), "min_exits": min_exits,
                                       "targets": made_from["targets"]})  # fmt: skip
    made_from["student"] = json.dumps({"fit": student._asdict(), "teacher": made_from["teacher"]})

    def load(phase: str) -> dict[str, np.ndarray]:
        path = work / f"{phase}.npz"
        arrays = dict(np.load(path))
        if str(arrays.pop("made_from", "")) != made_from[phase]:
            raise data_lib.DataError(
                f"{path}: made from other inputs than this run's (another data set, model or "
                "setting); delete it to redo the phase"
            )
        return arrays

    def save(phase: str, arrays: dict[str, np.ndarray]) -> None:
        save_npz(work / f"{phase}.npz", {**arrays, "made_from": np.array(made_from[phase])})
    standardize = lambda f: np.asarray(  # noqa: E731
        losses_lib.standardize(f, stats.feature_mean, stats.feature_std), np.float32
    )

    if not (work / "targets.npz").exists():
        save("targets", config_targets(data, params, stats, steps, samples, seed, progress))
    t = load("targets")
    sha = str(t["manifest_sha256"])
    for name in ("s_tracer", "s_model"):
        bad = int(np.sum(~np.isfinite(t[name])))
        if bad:
            raise data_lib.DataError(f"{work / 'targets.npz'}: {bad} configs have a non-finite {name}")
    x = standardize(t["features"])
    latent = in_blocks(lambda b: model_lib.feature_net(params, b), x)
    xl = np.asarray(student_inputs(x, latent))
    del latent
    train = t["split"] == data_lib.SPLIT_TRAIN
    valid = ~train & (t["count"] >= min_exits)
    if not train.any() or not valid.any():
        raise data_lib.DataError(f"{data}: needs training configs and validation configs with >= {min_exits} exits")
    residual = t["s_tracer"] - t["s_model"]

    if not (work / "teacher.npz").exists():
        rows = train & (t["count"] >= min_exits)
        save("teacher", layers_to_arrays(fit(x[rows], t["s_tracer"][rows], teacher, progress, "teacher")))
    s_teacher = predict(arrays_to_layers(load("teacher")), x)

    if not (work / "student.npz").exists():
        target = (s_teacher - t["s_model"])[train]
        save("student", layers_to_arrays(fit(xl[train], target, student, progress, "student")))
    layers = arrays_to_layers(load("student"))
    correction = predict(layers, xl)
    w = shrink_weight(correction[valid], residual[valid])
    last = layers[-1]
    layers = (*layers[:-1], model_lib.Dense(last.weight * w, last.bias * w))
    arrays = {
        "features.mean": np.asarray(stats.feature_mean, np.float32),
        "features.std": np.asarray(stats.feature_std, np.float32),
        **layers_to_arrays(layers),
    }
    numbers = {
        "weight": w,
        "bound": bound,
        "data_manifest_sha256": sha,
        "model_samples": samples,
        "min_exits": min_exits,
        "seed": seed,
        "teacher": {**teacher._asdict(), "widths": list(teacher.widths)},
        "student": {**student._asdict(), "widths": list(student.widths)},
        "validation": {
            "configs": int(valid.sum()),
            "note": "rms of log mean |exit| against the configs' tracer exits, which carry their own noise",
            "model_rms": rms(residual[valid]),
            "teacher_rms": rms((s_teacher - t["s_tracer"])[valid]),
            "corrected_rms": rms((np.clip(w * correction, -bound, bound) - residual)[valid]),
        },
    }
    return arrays, numbers


def install(model: Path, arrays: dict[str, np.ndarray], numbers: dict) -> dict:
    """Writes ``scale.onnx`` and the amended model.json / parity.npz into ``model``.

    Raises:
      onnx_graphs.ExportError: if onnxruntime and JAX disagree (nothing is replaced).
    """
    import onnxruntime as ort

    meta, params, stats = folder_lib.load_exported(model)
    config = model_lib.ModelConfig.from_json(meta["model"])
    bound = numbers["bound"]
    fn = jax.jit(scale_fn(arrays, bound))
    s = meta["standardization"]["features"]
    latent_fn = jax.jit(
        lambda f: model_lib.feature_net(params, losses_lib.standardize(f, stats.feature_mean, stats.feature_std))
    )
    proto = graphs_lib.trace_named(
        "scale", lambda a: scale_fn(a, bound), arrays, [("B", config.num_features), ("B", config.feature_dim)],
        ["features", "latent"], ["log_scale"],
    )
    with folder_lib.staging(model, "scale") as tmp:
        (tmp / SCALE_FILE).write_bytes(proto.SerializeToString())
        rng = np.random.default_rng(export_lib.VERIFY_SEED)
        noise = rng.standard_normal((export_lib.PARITY_SAMPLES, config.num_features))
        inputs = (np.asarray(s["mean"]) + np.asarray(s["std"]) * noise).astype(np.float32)
        latent = np.asarray(latent_fn(inputs))
        session = ort.InferenceSession(str(tmp / SCALE_FILE), providers=["CPUExecutionProvider"])
        (have,) = session.run(["log_scale"], {"features": inputs, "latent": latent})
        want = np.asarray(fn(inputs, latent))
        diff = float(np.max(np.abs(have.astype(np.float64) - want)))
        if not diff <= export_lib.PARITY_TOLERANCE:
            raise graphs_lib.ExportError(
                f"{SCALE_FILE}: onnxruntime and JAX disagree by {diff} > {export_lib.PARITY_TOLERANCE}; not written"
            )
        parity = dict(np.load(model / folder_lib.PARITY_FILE))
        # From the parity rows' JAX latent, as the VAE graphs' parity is checked.
        parity["log_scale"] = np.asarray(fn(parity["features"], parity["latent"]), np.float32)
        with open(tmp / folder_lib.PARITY_FILE, "wb") as f:
            np.savez(f, **parity)
        layers = arrays_to_layers(arrays)
        meta["graphs"]["scale"] = {
            "file": SCALE_FILE,
            "inputs": folder_lib.graph_io([("features", config.num_features), ("latent", config.feature_dim)]),
            "outputs": folder_lib.graph_io([("log_scale", 1)]),
            "networks": [NET],
            "opset": folder_lib.OPSET,
        }
        meta["networks"][NET] = {
            "graph": "scale",
            "layers": [
                {
                    "weight": f"{NET}.{i}.weight",
                    "weight_shape": list(l.weight.shape),
                    "bias": f"{NET}.{i}.bias",
                    "bias_shape": list(l.bias.shape),
                    "activation": "relu" if i < len(layers) - 1 else "linear",
                }
                for i, l in enumerate(layers)
            ],
            "input": "concat((features - features.mean) / features.std, latent), [B, 87], features first; "
            "the scale graph holds its own copy of standardization.features",
        }
        meta["outputs_meaning"]["log_scale"] = (
            "log of the factor each decoded exit is scaled by about the entry, before the surface steps"
        )
        meta["scale"] = {
            "op": "exit *= exp(log_scale) (scale.onnx of the features as asked and their latent) after "
            "decoder.onnx, before the surface steps",
            "bound_op": "log_scale = clip(scale_net(...), -bound, bound), in the graph",
            **numbers,
            "onnxruntime_max_abs_diff": diff,
        }
        meta["parity"]["arrays"]["log_scale"] = [int(parity["features"].shape[0]), 1]
        meta["files_sha256"].update(folder_lib.files_sha256(tmp, (SCALE_FILE, folder_lib.PARITY_FILE)))
        folder_lib.write_metadata(tmp, meta)
        for name in (folder_lib.FEATURES_FILE, folder_lib.DECODER_FILE):
            shutil.copyfile(model / name, tmp / name)
        folder_lib.read_metadata(tmp)
        folder_lib.publish(tmp, model, (SCALE_FILE, folder_lib.PARITY_FILE, folder_lib.METADATA_FILE))
    return meta


def build_parser() -> argparse.ArgumentParser:
    """scale.py's options (``--help``); a config's keys are their names (config.py)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    config_lib.add_options(p)
    p.add_argument("--model", type=Path, required=True, help="exported model folder (amended in place)")
    p.add_argument("--data", type=Path, required=True, help="gen-data set of the model's frame")
    p.add_argument("--work", type=Path, required=True, help="folder for the phases' files (resumes from them)")
    p.add_argument("--samples", type=int, default=64, help="model exits per config for s_model")
    p.add_argument("--min-exits", type=int, default=32, help="tracer exits a config needs to teach")
    p.add_argument("--teacher", type=train_lib.layer_widths, default=(256, 256, 256), help="teacher hidden widths")
    p.add_argument("--teacher-steps", type=int, default=30_000)
    p.add_argument("--student", type=train_lib.layer_widths, default=(128, 128), help="student (shipped) hidden widths")
    p.add_argument("--student-steps", type=int, default=40_000)
    p.add_argument("--bound", type=float, default=BOUND, help="clip of |log_scale|")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-progress", action="store_true", help="no tqdm bars")
    return p


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    p = build_parser()
    try:
        argv, _ = config_lib.expand(p, sys.argv[1:] if argv is None else list(argv))
    except config_lib.ConfigError as e:
        p.error(str(e))
    a = p.parse_args(argv)
    start = time.monotonic()
    try:
        arrays, numbers = train_scale(
            a.model, a.data, a.work,
            Fit(a.teacher, a.teacher_steps, seed=a.seed), Fit(a.student, a.student_steps, seed=a.seed),
            a.samples, a.min_exits, a.seed, not a.no_progress, a.bound,
        )
        install(a.model, arrays, numbers)
    except (data_lib.DataError, graphs_lib.ExportError, folder_lib.ModelMismatchError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    v = numbers["validation"]
    print(
        f"wrote {a.model / SCALE_FILE} (w = {numbers['weight']:.3f}; validation rms of log mean |exit|: "
        f"model {v['model_rms']:.4f}, teacher {v['teacher_rms']:.4f}, corrected {v['corrected_rms']:.4f}, "
        f"{v['configs']} configs; {time.monotonic() - start:.0f} s)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
