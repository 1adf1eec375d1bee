"""Starting a run from another run's parameters (``train.py --init``).

A second stage with a lower learning rate or a larger batch starts at step 0
with a fresh optimiser from a checkpoint's parameters (its moving average
where it kept one) or from an exported model folder's ONNX initializers (the
encoder, which the export drops, starts fresh). ``--init-other-data`` admits
a source trained on another data set (e.g. the previous format's frame): its
standardisation is folded into the first feature layer and the last decoder
layer, so the run starts from the same map of raw features to raw exits.
"""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import numpy as np

from jax_train import data as data_lib
from jax_train import model as model_lib
from jax_train.checkpoint import load_checkpoint, params_sha256
from jax_train.model_folder import load_exported


def restandardized(
    params: model_lib.Params, old: data_lib.Standardization, new: data_lib.Standardization
) -> model_lib.Params:
    """The same map of raw features to raw exits under ``new`` standardisation.

    With u = (f - m_new) / s_new the first feature layer's (f - m_old) / s_old @ W + b
    is u @ (s_new / s_old * W) + ((m_new - m_old) / s_old) @ W + b; the decoder's
    last layer is rescaled from old to new exit units the same way. The encoder,
    which reads standardised exits, is left as it is (the energy objective does
    not use it).
    """
    f64 = lambda x: np.asarray(x, np.float64)  # noqa: E731
    first, *rest = params["feature_net"]
    w, b = f64(first.weight), f64(first.bias)
    scale = f64(new.feature_std) / f64(old.feature_std)
    shift = (f64(new.feature_mean) - f64(old.feature_mean)) / f64(old.feature_std)
    first = model_lib.Dense(jnp.asarray(scale[:, None] * w, jnp.float32), jnp.asarray(b + shift @ w, jnp.float32))
    *hidden, last = params["decoder"]
    w, b = f64(last.weight), f64(last.bias)
    ratio = f64(old.exit_std) / f64(new.exit_std)
    offset = (f64(old.exit_mean) - f64(new.exit_mean)) / f64(new.exit_std)
    last = model_lib.Dense(jnp.asarray(w * ratio, jnp.float32), jnp.asarray(b * ratio + offset, jnp.float32))
    return {**params, "feature_net": (first, *rest), "decoder": (*hidden, last)}


def init_source(
    path: Path,
    model: model_lib.ModelConfig,
    manifest_sha256: str,
    seed: int,
    other_data: data_lib.Standardization | None = None,
) -> tuple[model_lib.Params, dict]:
    """Parameters of an ``--init`` checkpoint or exported model folder, and their
    record for RunConfig.init.

    An exported model has no encoder; it is initialised from ``seed``.
    ``other_data``, this run's standardisation, admits a source trained on
    other data and re-standardises it (:func:`restandardized`).

    Raises:
      ValueError: other networks, or other data without ``other_data``.
    """
    if path.is_dir():
        meta, params, source_stats = load_exported(path)
        # The VAE's networks only: a scale net (jax_train/scale.py) corrects one decoder.
        params = {net: params[net] for net in model_lib.NET_NAMES if net in params}
        params = {**params, "encoder": model_lib.init_params(seed, model)["encoder"]}
        kind, step, source = "model", meta["training"]["steps"], {**meta["training"], "model": meta["model"]}
    else:
        ckpt = load_checkpoint(path)
        kind, step, params, source = "checkpoint", ckpt.step, ckpt.model_params, ckpt.meta["run"]
        source_stats = data_lib.Standardization.from_json(ckpt.meta["standardization"])
    if model_lib.ModelConfig.from_json(source["model"]).layer_sizes() != model.layer_sizes():
        raise ValueError(f"{path}: --init {kind} has other networks ({source['model']})")
    record = {"step": step, "params_sha256": params_sha256(params)}
    if source["manifest_sha256"] != manifest_sha256:
        if other_data is None:
            raise ValueError(
                f"{path}: --init {kind} was trained on other data (manifest hash differs; "
                "--init-other-data re-standardises it)"
            )
        params = restandardized(params, source_stats, other_data)
        record["manifest_sha256"] = source["manifest_sha256"]
    return params, record
