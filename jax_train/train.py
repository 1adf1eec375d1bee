"""Trains the learned BSSRDF (feature, absorption and sampling nets) on ``sss gen-data`` output.

Usage::

    python jax_train/train.py --data data/v1 --out out/train-v1 --steps 1000000
    python jax_train/train.py --data data/v1 --out out/train-v1 --steps 2000000 --resume

Two objectives train the same render-time networks (``--objective``):

``vae``, the paper's conditional VAE (Vicini et al. 2019, Eq. 19, with the
weights and norms of the authors' TensorFlow code rather than the paper's
Huber norm)::

    L = KL(q(z | x, f) || N(0, I4))              batch mean of the per-sample KL
      + w0 * MSE(g(f, z), x)                     exits standardised, mean over B x 3
      + w1 * MSE(a(f), absorption)               mean over B

with the authors' w0 = 100, w1 = 5000 by default (``--exit-weight``,
``--absorption-weight``).

``energy`` (the shipped model), the energy score of the decoder's samples::

    L = w0 * mean_i ES(g(f_i, .), x_i) + w1 * MSE(a(f), absorption)
    ES(P, x) = E|X - x| - 1/2 E|X - X'|,  X, X' ~ P  (``--exit-samples`` draws)

in standardised exit units. With ``--batch-unit config`` a batch holds whole
configs: all K exits of each config are scored against the same m draws,

    mean over the batch's exits of ES(g(f_c, .), x_ck),

the same objective in expectation, with K times the exits per decoder draw.
The energy score is strictly proper (Gneiting and
Raftery 2007): its expectation over the data is the energy distance between
the model's and the tracer's exit distributions (halved) plus a constant, so
it trains the decoder, with z ~ N(0, I4) as at render time, on the measure
``bench/model_quality.py`` reports (as in engression, Shen and Meinshausen
2024). The encoder is not used. See jax_train/README.md, "Objective".

Optimiser: Adam (optax defaults b1 0.9, b2 0.999, eps 1e-8) after global-norm
clipping at 100; learning rate lr * 0.8^floor(step / 100k), floored at lr / 8
(the authors' schedule).

Batch size and learning rate: the authors used batch 32 at lr 2e-4. On a
2-core CPU a step at batch 32 is mostly per-step overhead (~800 steps/s, 25k
samples/s), while batch 512 runs at ~300 steps/s (~155k samples/s), so the
default is batch 512, paired with lr 1e-3 (square-root scaling of the
authors' pair gives 2e-4 * sqrt(16) = 8e-4). Measured on shards 0-11 of
data/v1 (1.4M training samples), 20k steps of batch 512: validation loss
19.25 at lr 1e-3, 19.56 at 5e-4, 19.76 at 2e-4, no loss spikes; the authors'
batch 32 / lr 2e-4 reached 19.89 after 50k steps in about the same wall time
(81 s vs 89 s). The decay interval stays at 100k steps.

Outputs in ``--out``: ``checkpoint.npz`` (every ``--checkpoint-minutes``, at
the end and on Ctrl-C), ``log.csv`` (train rows every ``--log-every`` steps,
validation rows every ``--val-every`` steps) and ``loss.png``; each is written
to a temporary file and renamed into place, so a crash never leaves a torn
file. ``--resume`` restores parameters, optimiser state, step, PRNG key and
data position from the checkpoint and continues bit for bit as if the run had
not stopped.

``--init CHECKPOINT`` starts a new run (step 0, fresh Adam state, its own
``--seed`` and schedule) from another run's parameters: a second stage with a
lower learning rate or larger batch. The source may also be an exported model
folder (``models/``): its ONNX initializers are the feature, absorption and
decoder parameters (the encoder, which the export drops, starts fresh). The
source must have the same networks and data; its step and parameter hash are
recorded in the run config. ``--init-other-data`` admits a source trained on
another data set (e.g. the previous format's frame): its standardisation is
folded into the first feature layer and the last decoder layer, so the run
starts from the same map of raw features to raw exits.

``--ema DECAY`` keeps an exponential moving average of the parameters
(Polyak averaging), which validation, export, ``bench/model_quality.py`` and
a later ``--init`` read: the iterates of a noisy stage wander about a point
that their average lies nearer (jax_train/README.md, "A moving average").

``--mirror`` replaces each batch row (a sample, or a whole config) by its
mirror image y -> -y with probability 1/2 (``model.MIRROR_FEATURE_SIGNS``):
the mirrored shape's exits are the mirrored exits, an exact symmetry that
doubles the configs the networks see (jax_train/README.md, "The mirror").
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import math
import os
import signal
import sys
import time
import zipfile
from pathlib import Path
from typing import Callable, NamedTuple

if __package__ in (None, ""):  # run as `python jax_train/train.py`
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from jax_train.venv import use_project_venv

    use_project_venv()

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jax_train import data as data_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402

CHECKPOINT_NAME = "checkpoint.npz"
LOG_NAME = "log.csv"
PLOT_NAME = "loss.png"
#: Checkpoint file format version.
CHECKPOINT_VERSION = 1


class LossWeights(NamedTuple):
    """Weights of the loss terms (authors' code: 1, 100, 5000).

    ``exit`` (w0) weighs the exit term of either objective: the MSE of the VAE
    or the energy score; ``kl`` is used by the VAE only.
    """

    kl: float = 1.0
    exit: float = 100.0
    absorption: float = 5000.0


OBJECTIVES = ("vae", "energy")
#: What ``--batch`` counts: single exits (rows), or whole configs with all their exits.
BATCH_UNITS = ("exit", "config")


class Objective(NamedTuple):
    """How the decoder learns the exit distribution (see the module doc).

    Attributes:
      kind: "vae" (the paper's ELBO) or "energy" (energy score of prior samples).
      samples: decoder draws per training exit of the energy score (m >= 2);
        the VAE uses them only for its validation energy score.
    """

    kind: str = "vae"
    samples: int = 8


class Schedule(NamedTuple):
    """Optimiser hyper-parameters (authors' values except ``lr``, see module doc)."""

    lr: float = 1e-3
    decay_steps: int = 100_000
    decay_rate: float = 0.8
    floor_ratio: float = 1.0 / 8.0
    clip_norm: float = 100.0


class Metrics(NamedTuple):
    """Scalar diagnostics of one step or one evaluation (all float32 [])."""

    loss: jax.Array  # weighted total
    kl: jax.Array  # batch mean of KL(q || N(0, I))
    exit_mse: jax.Array  # MSE of standardised exit positions (VAE reconstruction; NaN for energy)
    energy_score: jax.Array  # energy score of prior samples, standardised (NaN in VAE training steps)
    absorption_mse: jax.Array  # MSE of absorption probabilities
    absorption_mae: jax.Array  # mean |a(f) - absorption|
    grad_norm: jax.Array  # global gradient norm before clipping (0 in evaluation)


class TrainState(NamedTuple):
    """Everything that determines the rest of a run."""

    params: model_lib.Params
    opt_state: optax.OptState
    key: jax.Array  # typed PRNG key, split once per step
    step: int  # steps taken so far; also the data position (data.BatchOrder)
    ema: model_lib.Params | None = None  # exponential moving average of params (--ema), else None

    @property
    def model_params(self) -> model_lib.Params:
        """The parameters the run produces: its moving average where it keeps one."""
        return self.params if self.ema is None else self.ema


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


def _mean_metrics(metrics: list[Metrics], drop: tuple[str, ...] = ()) -> dict[str, float]:
    """Host-side means of a list of Metrics (device_get first to avoid op-by-op dispatch)."""
    values = np.asarray(jax.device_get([tuple(m) for m in metrics]), np.float64)  # [n, fields]
    return {k: float(v) for k, v in zip(Metrics._fields, values.mean(axis=0)) if k not in drop}


# ---- Loss -------------------------------------------------------------------


def kl_divergence(mean: jax.Array, log_variance: jax.Array) -> jax.Array:
    """KL(N(mean, diag(exp(log_variance))) || N(0, I)) per sample.

    Args:
      mean: [B, k] float32.
      log_variance: [B, k] float32.

    Returns:
      [B] float32: 0.5 * sum_j (mean_j^2 + exp(logvar_j) - 1 - logvar_j).

    References:
      Kingma, Welling. Auto-Encoding Variational Bayes. ICLR 2014, Appendix B.
    """
    return 0.5 * jnp.sum(jnp.square(mean) + jnp.exp(log_variance) - 1.0 - log_variance, axis=-1)


def _norm(d: jax.Array) -> jax.Array:
    """|d| over the last axis, with a tiny floor so the gradient stays finite at d = 0."""
    return jnp.sqrt(jnp.sum(jnp.square(d), axis=-1) + 1e-12)


def _pair_distance_sum(samples: jax.Array) -> jax.Array:
    """sum_{j, k} |X_j - X_k| over each row's draws, [B, m, d] -> [B] (j = k adds only the norm's floor)."""
    return jnp.sum(_norm(samples[:, :, None, :] - samples[:, None, :, :]), axis=(1, 2))


def energy_score(samples: jax.Array, target: jax.Array) -> jax.Array:
    """Unbiased estimate of the energy score ES(P, x) = E|X - x| - 1/2 E|X - X'| per row.

    Args:
      samples: [B, m, d] float32, m >= 2 independent draws X_j ~ P per row.
      target: [B, d] float32, the observed x.

    Returns:
      [B] float32: mean_j |X_j - x| - sum_{j != k} |X_j - X_k| / (2 m (m - 1)).

    References:
      Gneiting, Raftery. Strictly Proper Scoring Rules, Prediction, and
      Estimation. JASA 102(477), 2007, Sec. 4.3.
    """
    m = samples.shape[1]
    fit = jnp.mean(_norm(samples - target[:, None, :]), axis=1)
    return fit - _pair_distance_sum(samples) / (2 * m * (m - 1))


def config_energy_score(samples: jax.Array, targets: jax.Array, count: jax.Array) -> jax.Array:
    """Sum of the energy scores of each config's exits against its shared draws.

    Args:
      samples: [C, m, d] float32, m >= 2 independent draws X_j ~ P_c per config.
      targets: [C, K, d] float32, the config's observed exits; rows >= count ignored.
      count: [C] float32, exits of each config.

    Returns:
      [C] float32: sum_{k < count} ES(P_c, x_ck), each term estimated as in
      :func:`energy_score` with the same m draws.
    """
    m, k = samples.shape[1], targets.shape[1]
    valid = jnp.arange(k)[None, :] < count[:, None]  # [C, K]
    fit = jnp.mean(_norm(samples[:, :, None, :] - targets[:, None, :, :]), axis=1)  # [C, K]
    return jnp.sum(jnp.where(valid, fit, 0.0), axis=1) - count * _pair_distance_sum(samples) / (2 * m * (m - 1))


def standardize(x: jax.Array, mean: np.ndarray, std: np.ndarray) -> jax.Array:
    """(x - mean) / std, the exact ops of the exported graphs."""
    return (x - mean) / std


def latent_and_exits(
    params: model_lib.Params, batch: data_lib.Batch | data_lib.ConfigBatch, stats: data_lib.Standardization
) -> tuple[jax.Array, jax.Array]:
    """Latent features [B, 64] of the standardised features, and the standardised exits
    ([B, 3], or [B, K, 3] for a ConfigBatch)."""
    features = standardize(batch.features, stats.feature_mean, stats.feature_std)  # [B, 23]
    exits = standardize(batch.exits, stats.exit_mean, stats.exit_std)
    return model_lib.feature_net(params, features), exits


def decode(
    params: model_lib.Params,
    latent: jax.Array,
    z: jax.Array,
    coefficients: jax.Array,
    stats: data_lib.Standardization,
    surface_steps: int,
) -> jax.Array:
    """Standardised exits [B, 3] of the decoder, pulled onto P = 0 when ``surface_steps`` > 0.

    The steps act in the raw scaled frame, where P's raw coefficients [B, 20] live.
    """
    exits = model_lib.decoder(params, latent, z)
    if surface_steps == 0:
        return exits
    raw = exits * stats.exit_std + stats.exit_mean
    raw = model_lib.project_to_surface(coefficients, raw, surface_steps)
    return standardize(raw, stats.exit_mean, stats.exit_std)


def prior_samples(
    params: model_lib.Params,
    latent: jax.Array,
    coefficients: jax.Array,
    key: jax.Array,
    m: int,
    stats: data_lib.Standardization,
    surface_steps: int,
) -> jax.Array:
    """m draws per row with z ~ N(0, I) as at render time: [B, m, 3], standardised."""
    b = latent.shape[0]
    k = params["decoder"][0].weight.shape[0] - latent.shape[1]  # z size: decoder input minus latent
    z = jax.random.normal(key, (b * m, k), latent.dtype)
    repeat = lambda a: jnp.repeat(a, m, axis=0)  # noqa: E731
    return decode(params, repeat(latent), z, repeat(coefficients), stats, surface_steps).reshape(b, m, -1)


def loss_fn(
    params: model_lib.Params,
    batch: data_lib.Batch,
    key: jax.Array,
    stats: data_lib.Standardization,
    weights: LossWeights,
    objective: Objective = Objective(),
    surface_steps: int = 0,
) -> tuple[jax.Array, Metrics]:
    """The training loss of one batch (module doc), VAE or energy objective.

    Args:
      params: model parameters.
      batch: raw features [B, 23], exits [B, 3], absorption [B]; or a
        ConfigBatch of whole configs (energy objective only), whose exits and
        absorption errors are weighted by each config's exit count, so that
        every exit counts once as in a batch of rows.
      key: PRNG key of the z samples (reparameterised posterior, or prior).
      stats: training-split standardisation.
      weights: loss term weights.
      objective: which exit term.
      surface_steps: ModelConfig.surface_steps, applied to every decoded exit.

    Returns:
      (total loss [], metrics with grad_norm = 0).
    """
    latent, exits = latent_and_exits(params, batch, stats)  # [B, 64], [B, 3]
    coefficients = batch.features[:, : model_lib.NUM_COEFFICIENTS]
    absorption = model_lib.absorption_net(params, latent)[:, 0]  # [B]
    absorption_error = absorption - batch.absorption
    by_config = isinstance(batch, data_lib.ConfigBatch)
    if by_config:  # each config weighted by its exits, as its rows would be
        weight = batch.count / jnp.sum(batch.count)
        absorption_mse = jnp.sum(weight * jnp.square(absorption_error))
        absorption_mae = jnp.sum(weight * jnp.abs(absorption_error))
    else:
        absorption_mse = jnp.mean(jnp.square(absorption_error))
        absorption_mae = jnp.mean(jnp.abs(absorption_error))
    nan = jnp.full((), jnp.nan, jnp.float32)
    if by_config and objective.kind != "energy":
        raise ValueError("whole-config batches train the energy objective only")
    if objective.kind == "vae":
        mean, log_variance = model_lib.encoder(params, exits, latent)  # [B, 4] x 2
        eps = jax.random.normal(key, mean.shape, mean.dtype)
        z = mean + jnp.exp(0.5 * log_variance) * eps  # reparameterisation trick
        reconstruction = decode(params, latent, z, coefficients, stats, surface_steps)  # [B, 3]
        kl = jnp.mean(kl_divergence(mean, log_variance))
        exit_mse = jnp.mean(jnp.square(reconstruction - exits))
        score = nan
        exit_term = weights.kl * kl + weights.exit * exit_mse
    elif objective.kind == "energy":
        kl, exit_mse = jnp.zeros((), jnp.float32), nan
        draws = prior_samples(params, latent, coefficients, key, objective.samples, stats, surface_steps)
        if by_config:
            score = jnp.sum(config_energy_score(draws, exits, batch.count)) / jnp.sum(batch.count)
        else:
            score = jnp.mean(energy_score(draws, exits))
        exit_term = weights.exit * score
    else:
        raise ValueError(f"unknown objective {objective.kind!r}; expected one of {OBJECTIVES}")
    loss = exit_term + weights.absorption * absorption_mse
    metrics = Metrics(
        loss=loss,
        kl=kl,
        exit_mse=exit_mse,
        energy_score=score,
        absorption_mse=absorption_mse,
        absorption_mae=absorption_mae,
        grad_norm=jnp.zeros((), jnp.float32),
    )
    return loss, metrics


# ---- Optimiser and step -----------------------------------------------------


def learning_rate_schedule(schedule: Schedule) -> optax.Schedule:
    """lr * decay_rate^floor(step / decay_steps), never below lr * floor_ratio."""
    return optax.exponential_decay(
        init_value=schedule.lr,
        transition_steps=schedule.decay_steps,
        decay_rate=schedule.decay_rate,
        staircase=True,
        end_value=schedule.lr * schedule.floor_ratio,
    )


def make_optimizer(schedule: Schedule) -> optax.GradientTransformation:
    """Global-norm clipping, then Adam with the step-decayed learning rate."""
    return optax.chain(
        optax.clip_by_global_norm(schedule.clip_norm),
        optax.scale_by_adam(),
        optax.scale_by_learning_rate(learning_rate_schedule(schedule)),
    )


def make_train_step(
    optimizer: optax.GradientTransformation,
    stats: data_lib.Standardization,
    weights: LossWeights,
    objective: Objective = Objective(),
    surface_steps: int = 0,
) -> Callable[..., tuple[model_lib.Params, optax.OptState, Metrics]]:
    """Builds the pure training step.

    Returns:
      ``train_step(params, opt_state, batch, key) -> (params, opt_state,
      metrics)``, not jitted (callers jit it, possibly inside a larger function).
    """

    def train_step(params, opt_state, batch, key):
        grads, metrics = jax.grad(loss_fn, has_aux=True)(
            params, batch, key, stats, weights, objective, surface_steps
        )
        updates, opt_state = optimizer.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        return params, opt_state, metrics._replace(grad_norm=optax.tree.norm(grads))

    return train_step


def mirrored_rows(batch: data_lib.Batch | data_lib.ConfigBatch, key: jax.Array):
    """The batch with each row (sample or whole config) replaced by its mirror
    image y -> -y with probability 1/2 (model.MIRROR_FEATURE_SIGNS): the same
    medium scatters the mirrored shape into the mirrored exits."""
    flip = jax.random.bernoulli(key, 0.5, batch.features.shape[:1])  # [B]
    features = jnp.where(flip[:, None], batch.features * model_lib.MIRROR_FEATURE_SIGNS, batch.features)
    flip_exits = flip.reshape(flip.shape + (1,) * (batch.exits.ndim - 1))
    exits = jnp.where(flip_exits, batch.exits * model_lib.MIRROR_EXIT_SIGNS, batch.exits)
    return batch._replace(features=features, exits=exits)


def make_advance(
    train_step: Callable, ema_decay: float | None = None, mirror: bool = False
) -> Callable[[TrainState, data_lib.Batch], tuple[TrainState, Metrics]]:
    """Jitted ``advance(state, batch) -> (state, metrics)``: split the key, mirror
    rows of the batch (``mirror``, :func:`mirrored_rows`), take a step, and move
    ``state.ema`` (if kept) by ``ema <- decay ema + (1 - decay) params``.

    ``state.step`` is a Python int and is incremented outside the jit.
    """

    @jax.jit
    def _advance(params, opt_state, ema, key, batch):
        if mirror:
            key, step_key, mirror_key = jax.random.split(key, 3)
            batch = mirrored_rows(batch, mirror_key)
        else:
            key, step_key = jax.random.split(key)
        params, opt_state, metrics = train_step(params, opt_state, batch, step_key)
        if ema is not None:
            ema = optax.incremental_update(params, ema, 1.0 - ema_decay)
        return params, opt_state, ema, key, metrics

    def advance(state: TrainState, batch: data_lib.Batch) -> tuple[TrainState, Metrics]:
        params, opt_state, ema, key, metrics = _advance(state.params, state.opt_state, state.ema, state.key, batch)
        return TrainState(params, opt_state, key, state.step + 1, ema), metrics

    return advance


def make_evaluate(
    stats: data_lib.Standardization,
    weights: LossWeights,
    objective: Objective = Objective(),
    surface_steps: int = 0,
) -> Callable[[model_lib.Params, list[data_lib.Batch], jax.Array], dict[str, float]]:
    """Builds ``evaluate(params, batches, key) -> {metric: mean over batches}``.

    Both objectives report the energy score of ``objective.samples`` prior
    draws, so validation curves of VAE and energy runs compare on one measure
    of sample quality.

    Batch i draws its z with the i-th key of ``split(key, len(batches))``: the
    same key gives the same numbers, so validation curves are comparable
    across steps and resumption.
    """

    def eval_batch(params, batch, key):
        metrics = loss_fn(params, batch, key, stats, weights, objective, surface_steps)[1]
        if objective.kind == "energy":
            return metrics
        latent, exits = latent_and_exits(params, batch, stats)  # merged with loss_fn's by XLA
        coefficients = batch.features[:, : model_lib.NUM_COEFFICIENTS]
        draws = prior_samples(
            params, latent, coefficients, jax.random.fold_in(key, 1), objective.samples, stats, surface_steps
        )
        return metrics._replace(energy_score=jnp.mean(energy_score(draws, exits)))

    eval_batch = jax.jit(eval_batch)

    def evaluate(params, batches, key):
        if not batches:
            return {}
        keys = jax.random.split(key, len(batches))
        rows = jax.device_get([eval_batch(params, b, k) for b, k in zip(batches, keys)])
        return _mean_metrics(rows, drop=("grad_norm",))

    return evaluate


def initial_state(
    run: RunConfig, optimizer: optax.GradientTransformation, params: model_lib.Params | None = None
) -> TrainState:
    """Step 0: ``params`` (fresh ones when None), a fresh optimiser state, the
    moving average (``run.ema``) starting at ``params``; all randomness from ``run.seed``."""
    params = model_lib.init_params(run.seed, run.model) if params is None else params
    # jitted: op-by-op execution would compile each zeros_like separately.
    opt_state = jax.jit(optimizer.init)(params)
    return TrainState(params, opt_state, jax.random.key(run.seed), 0, None if run.ema is None else params)


def validation_key(seed: int) -> jax.Array:
    """Fixed key of the validation z samples (independent of the training keys)."""
    return jax.random.key(seed ^ 0x7A11D)


# ---- Checkpoints, log and plot -----------------------------------------------


def atomic_write_bytes(path: Path, payload: bytes) -> None:
    """Writes ``path`` via a temporary file in the same folder and os.replace."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(payload)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def save_checkpoint(
    path: Path,
    state: TrainState,
    run: RunConfig,
    dataset_statistics: dict,
    stats: data_lib.Standardization,
    history: list[dict],
) -> None:
    """Atomically writes the full training state as an .npz.

    Layout: ``params/<layer>.<weight|bias>`` arrays, ``ema/<layer>.<...>`` (the
    moving average, if kept), ``opt_state/<i>`` leaves
    (in jax.tree_util order of the optimiser state), ``key`` (PRNG key data,
    uint32), ``step`` (int64 []) and ``meta`` (JSON: format version, run config,
    the manifest's ``statistics.train``, standardisation, log history).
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
        from jax_train import export as export_lib  # export imports this module

        meta, params, source_stats = export_lib.load_exported(path)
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


LOG_COLUMNS = (
    "step",
    "split",
    "loss",
    "kl",
    "exit_mse",
    "energy_score",
    "absorption_mse",
    "absorption_mae",
    "grad_norm",
    "lr",
    "samples_per_s",
)


def write_log(path: Path, history: list[dict]) -> None:
    """Atomically writes the history as CSV (LOG_COLUMNS; blank where n/a)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(
        buffer, LOG_COLUMNS, restval="", extrasaction="ignore", lineterminator="\n"
    )
    writer.writeheader()
    writer.writerows(history)
    atomic_write_bytes(path, buffer.getvalue().encode())


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def write_plot(path: Path, history: list[dict]) -> None:
    """Atomically writes the loss curves (train and validation, log scale) as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    terms = (
        ("loss", "total loss"),
        ("kl", "KL (VAE)"),
        ("exit_mse", "exit MSE, standardised (VAE)"),
        ("energy_score", "energy score of prior samples, standardised"),
        ("absorption_mse", "absorption MSE"),
    )
    # Terms an objective does not compute are NaN (or a zero KL): no panel.
    series = {
        key: {split: [(r["step"], r[key]) for r in history if r["split"] == split and _positive(r.get(key))]
              for split in ("train", "validation")}
        for key, _ in terms
    }  # fmt: skip
    shown = [(key, title) for key, title in terms if any(series[key].values())] or list(terms[:1])
    columns = min(3, len(shown))
    rows = -(-len(shown) // columns)
    # A fixed layout: constrained_layout costs ~1 s per plot on 2 cores.
    height = 3.5 * rows
    fig, axes = plt.subplots(rows, columns, figsize=(4.7 * columns, height), squeeze=False)
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.5 / height, top=1 - 0.3 / height, wspace=0.22, hspace=0.4)
    for ax in axes.flat[len(shown):]:
        ax.axis("off")
    for ax, (key, title) in zip(axes.flat, shown):
        for split, style in (("train", "-"), ("validation", "o-")):
            if series[key][split]:
                steps, values = zip(*series[key][split])
                ax.plot(steps, values, style, label=split, markersize=3)
        ax.set_title(title)
        ax.set_xlabel("step")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        if ax.lines:
            ax.legend()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


# ---- Main loop --------------------------------------------------------------


class TrainOptions(NamedTuple):
    """Command-line options of a training run (see ``--help``)."""

    data: Path
    out: Path
    steps: int
    batch: int = 512
    batch_unit: str = "exit"
    seed: int = 0
    resume: bool = False
    init: Path | None = None
    init_other_data: bool = False
    ema: float | None = None
    mirror: bool = False
    schedule: Schedule = Schedule()
    weights: LossWeights = LossWeights()
    objective: Objective = Objective()
    model: model_lib.ModelConfig = model_lib.ModelConfig()
    checkpoint_minutes: float = 5.0
    log_every: int = 100
    val_every: int = 5000
    val_samples: int = 65536
    progress: bool = True


def _differences(have: dict, want: dict, prefix: str = "") -> list[str]:
    out = []
    for k in sorted(set(have) | set(want)):
        a, b = have.get(k), want.get(k)
        if isinstance(a, dict) and isinstance(b, dict):
            out += _differences(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k}: checkpoint {a!r}, now {b!r}")
    return out


def train(opts: TrainOptions) -> tuple[TrainState, list[dict]]:
    """Runs (or resumes) training up to ``opts.steps`` total steps.

    Returns:
      (final state, log history).

    Raises:
      data.DataError: on a bad data set or one without training samples.
      ValueError: on a resume whose settings differ from the checkpoint's, or
        an existing checkpoint without ``resume``.
    """
    dataset = data_lib.load_dataset(opts.data)
    if dataset.train.size == 0:
        raise data_lib.DataError(f"{opts.data}: the training split is empty (an evaluation set?)")
    stats = dataset.standardization
    init_params, init = (
        init_source(
            opts.init, opts.model, dataset.manifest_sha256, opts.seed, stats if opts.init_other_data else None
        )
        if opts.init
        else (None, None)
    )
    run = RunConfig(
        batch=opts.batch,
        seed=opts.seed,
        schedule=opts.schedule,
        weights=opts.weights,
        objective=opts.objective,
        model=opts.model,
        manifest_sha256=dataset.manifest_sha256,
        num_train=dataset.train.size,
        init=init,
        batch_unit=opts.batch_unit,
        frame=data_lib.FRAMES[dataset.manifest["version"]],
        ema=opts.ema,
        mirror=opts.mirror,
    )
    optimizer = make_optimizer(opts.schedule)
    lr_at = jax.jit(learning_rate_schedule(opts.schedule))
    opts.out.mkdir(parents=True, exist_ok=True)
    ckpt_path = opts.out / CHECKPOINT_NAME

    history: list[dict] = []
    if ckpt_path.exists():
        if not opts.resume:
            raise ValueError(
                f"{ckpt_path} exists: pass --resume to continue it, or choose another --out"
            )
        ckpt = load_checkpoint(ckpt_path)
        diffs = _differences(ckpt.meta["run"], json.loads(json.dumps(run.to_json())))
        if diffs:
            raise ValueError(
                f"{ckpt_path}: cannot resume with different settings:\n  " + "\n  ".join(diffs)
            )
        state = restore_state(ckpt, optimizer)
        history = ckpt.meta["history"]
        print(f"resuming {ckpt_path} at step {state.step}", file=sys.stderr)
    else:
        if opts.resume:
            print(f"--resume: no checkpoint in {opts.out}, starting from step 0", file=sys.stderr)
        state = initial_state(run, optimizer, init_params)

    train_split = dataset.train
    if opts.batch_unit == "config":
        try:
            train_split = data_lib.group_by_config(dataset.train)
        except data_lib.DataError as e:
            raise data_lib.DataError(f"{opts.data}: {e}") from e
    stream = data_lib.BatchStream(train_split, opts.seed, opts.batch)
    exits_per_unit = float(np.mean(train_split.count)) if opts.batch_unit == "config" else 1.0
    val_batches = data_lib.fixed_batches(dataset.validation, opts.batch, opts.val_samples)
    val_key = validation_key(opts.seed)
    steps = opts.model.surface_steps
    advance = make_advance(
        make_train_step(optimizer, stats, opts.weights, opts.objective, steps), opts.ema, opts.mirror
    )
    evaluate = make_evaluate(stats, opts.weights, opts.objective, steps)

    def checkpoint():
        save_checkpoint(
            ckpt_path, state, run, dataset.manifest["statistics"]["train"], stats, history
        )
        write_log(opts.out / LOG_NAME, history)
        write_plot(opts.out / PLOT_NAME, history)

    def validate():
        if val_batches and not (
            history and history[-1]["split"] == "validation" and history[-1]["step"] == state.step
        ):
            row = evaluate(state.model_params, val_batches, val_key)
            history.append({"step": state.step, "split": "validation", **row})
            return row
        return None

    from tqdm import tqdm

    bar = tqdm(
        total=opts.steps,
        initial=state.step,
        disable=not opts.progress,
        unit="step",
        dynamic_ncols=True,
    )
    pending: list[Metrics] = []
    last_ckpt = time.monotonic()
    last_log = (time.monotonic(), state.step)
    try:
        while state.step < opts.steps:
            state, metrics = advance(state, stream.batch(state.step))
            pending.append(metrics)
            if state.step % opts.log_every == 0 or state.step == opts.steps:
                row = _mean_metrics(pending)
                now = time.monotonic()
                rate = (state.step - last_log[1]) * opts.batch * exits_per_unit / max(now - last_log[0], 1e-9)
                last_log = (now, state.step)
                history.append(
                    {
                        "step": state.step,
                        "split": "train",
                        **row,
                        "lr": float(lr_at(state.step - 1)),
                        "samples_per_s": round(rate, 1),
                    }
                )
                if not math.isfinite(row["loss"]):
                    raise FloatingPointError(f"loss became {row['loss']} by step {state.step}")
                exit_terms = (
                    {"kl": f"{row['kl']:.3g}", "exit": f"{row['exit_mse']:.3g}"}
                    if opts.objective.kind == "vae"
                    else {"es": f"{row['energy_score']:.4g}"}
                )
                bar.set_postfix(loss=f"{row['loss']:.3g}", **exit_terms, abs=f"{row['absorption_mse']:.2e}")
                bar.update(len(pending))
                pending = []
            if state.step % opts.val_every == 0:
                val = validate()
                if val:
                    bar.write(
                        f"step {state.step}: validation loss {val['loss']:.4g} (kl {val['kl']:.3g}, "
                        f"exit {val['exit_mse']:.3g}, energy score {val['energy_score']:.4g}, "
                        f"abs {val['absorption_mse']:.3e})"
                    )
            if time.monotonic() - last_ckpt >= 60.0 * opts.checkpoint_minutes:
                checkpoint()
                last_ckpt = time.monotonic()
        validate()
    except KeyboardInterrupt:
        bar.close()
        # Metrics of the partial log window are dropped; parameters are exact.
        checkpoint()
        print(f"\ninterrupted: checkpoint at step {state.step} in {ckpt_path}", file=sys.stderr)
        raise
    bar.close()
    checkpoint()
    return state, history


def _widths(text: str) -> tuple[int, ...]:
    """'128,128,64' -> (128, 128, 64): positive layer widths."""
    try:
        widths = tuple(int(w) for w in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of integers") from None
    if not all(w > 0 for w in widths):
        raise argparse.ArgumentTypeError(f"{text!r}: every width must be positive")
    return widths


def parse_args(argv: list[str] | None = None) -> TrainOptions:
    """Parses the command line into TrainOptions."""
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--data", type=Path, required=True, help="data set folder (manifest.json + shards)"
    )
    p.add_argument(
        "--out", type=Path, required=True, help="run folder: checkpoint.npz, log.csv, loss.png"
    )
    p.add_argument(
        "--steps", type=int, required=True, help="total steps to reach (also when resuming)"
    )
    p.add_argument(
        "--batch",
        type=int,
        default=TrainOptions._field_defaults["batch"],
        help="samples per step (default 512; authors: 32), exits or configs (--batch-unit)",
    )
    p.add_argument(
        "--batch-unit",
        choices=BATCH_UNITS,
        default=TrainOptions._field_defaults["batch_unit"],
        help="exit: a batch is single exits (default); config: whole configs, each with all its "
        "exits scored against the same draws (energy objective only)",
    )
    p.add_argument(
        "--lr",
        type=float,
        default=Schedule().lr,
        help="initial learning rate (default 1e-3; authors: 2e-4 at batch 32)",
    )
    p.add_argument(
        "--decay-steps",
        type=int,
        default=Schedule().decay_steps,
        help="steps between x0.8 decays (default 100000)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of initialisation, z samples and batch order"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from OUT/checkpoint.npz (starts fresh if there is none)",
    )
    p.add_argument(
        "--init",
        type=Path,
        default=None,
        help="start from the parameters of this checkpoint or exported model folder "
        "(fresh optimiser, step 0; same networks and data)",
    )
    p.add_argument(
        "--init-other-data",
        action="store_true",
        help="admit an --init source trained on another data set: its standardisation "
        "is folded into the first and last layers (the same map of raw features to exits)",
    )
    p.add_argument(
        "--ema",
        type=float,
        default=None,
        metavar="DECAY",
        help="keep a moving average of the parameters, ema <- DECAY ema + (1 - DECAY) params per step, "
        "and validate, export and --init from it (e.g. 0.9998; default: none)",
    )
    p.add_argument(
        "--mirror",
        action="store_true",
        help="mirror each batch row (sample or config) y -> -y with probability 1/2: "
        "the exact symmetry of the normal-aligned frame, taught by augmentation",
    )
    p.add_argument(
        "--checkpoint-minutes",
        type=float,
        default=5.0,
        help="minutes between checkpoints (default 5)",
    )
    p.add_argument(
        "--log-every", type=int, default=100, help="steps per train log row (default 100)"
    )
    p.add_argument(
        "--val-every", type=int, default=5000, help="steps between validation passes (default 5000)"
    )
    p.add_argument(
        "--val-samples", type=int, default=65536, help="validation samples per pass (default 65536)"
    )
    p.add_argument(
        "--exit-weight",
        type=float,
        default=LossWeights().exit,
        help="weight w0 of the exit term, MSE or energy score (default 100, the authors')",
    )
    p.add_argument(
        "--objective",
        choices=OBJECTIVES,
        default=Objective().kind,
        help="vae: the paper's ELBO (default); energy: energy score of prior samples (shipped model)",
    )
    p.add_argument(
        "--exit-samples",
        type=int,
        default=Objective().samples,
        help="decoder draws per exit of the energy score (default 8, at least 2)",
    )
    p.add_argument(
        "--absorption-weight",
        type=float,
        default=LossWeights().absorption,
        help="weight w1 of the absorption MSE (default 5000, the authors')",
    )
    p.add_argument(
        "--surface-steps",
        type=int,
        default=model_lib.ModelConfig().surface_steps,
        help="damped Newton steps pulling each decoded exit onto P = 0 (default 0: the paper's decoder)",
    )
    defaults = model_lib.ModelConfig()
    for net in ("feature", "decoder"):
        widths = getattr(defaults, f"{net}_widths")
        p.add_argument(
            f"--{net}-widths",
            type=_widths,
            default=widths,
            help=f"comma-separated layer widths of the {net} net (default {','.join(map(str, widths))}, the authors')",
        )
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    a = p.parse_args(argv)
    positive = ("steps", "batch", "log_every", "val_every", "decay_steps", "lr", "exit_weight", "absorption_weight")
    for name in positive:
        if not 0 < getattr(a, name) < math.inf:  # also refuses NaN
            p.error(f"--{name.replace('_', '-')} must be positive and finite")
    if a.batch_unit == "config" and a.objective != "energy":
        p.error("--batch-unit config needs --objective energy (the VAE scores one exit at a time)")
    if a.ema is not None and not 0 < a.ema < 1:
        p.error("--ema must lie in (0, 1)")
    if a.exit_samples < 2:
        p.error("--exit-samples must be at least 2 (the energy score's spread term needs pairs)")
    if not 0 <= a.surface_steps <= model_lib.MAX_SURFACE_STEPS:
        p.error(f"--surface-steps must be 0..{model_lib.MAX_SURFACE_STEPS} (the renderer's limit)")
    return TrainOptions(
        data=a.data,
        out=a.out,
        steps=a.steps,
        batch=a.batch,
        batch_unit=a.batch_unit,
        seed=a.seed,
        resume=a.resume,
        init=a.init,
        init_other_data=a.init_other_data,
        ema=a.ema,
        mirror=a.mirror,
        schedule=Schedule(lr=a.lr, decay_steps=a.decay_steps),
        weights=LossWeights(exit=a.exit_weight, absorption=a.absorption_weight),
        objective=Objective(a.objective, a.exit_samples),
        model=model_lib.ModelConfig(
            feature_widths=a.feature_widths, decoder_widths=a.decoder_widths, surface_steps=a.surface_steps
        ),
        checkpoint_minutes=a.checkpoint_minutes,
        log_every=a.log_every,
        val_every=a.val_every,
        val_samples=a.val_samples,
        progress=not a.no_progress,
    )


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    opts = parse_args(argv)
    # SIGTERM, and SIGINT also where a shell started the run in the background
    # (which ignores SIGINT), stop the run like Ctrl-C: checkpoint, then exit.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        state, history = train(opts)
    except (data_lib.DataError, ValueError, FloatingPointError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    last = {r["split"]: r for r in history}
    summary = {
        "step": state.step,
        **{
            split: {k: row.get(k) for k in ("loss", "kl", "exit_mse", "energy_score", "absorption_mse")}
            for split, row in last.items()
        },
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
