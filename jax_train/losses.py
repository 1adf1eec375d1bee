"""The training objectives of the learned BSSRDF: what one batch's loss is.

Kept apart from the loop so that the loss is a pure function of parameters,
batch and key that tests, ``bench/capacity.py`` and ``scale.py`` (which
samples a model's exits with :func:`prior_samples`) call without a run.

Two objectives train the same render-time networks (``train.py --objective``):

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
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jax_train import data as data_lib
from jax_train import model as model_lib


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


class Metrics(NamedTuple):
    """Scalar diagnostics of one step or one evaluation (all float32 [])."""

    loss: jax.Array  # weighted total
    kl: jax.Array  # batch mean of KL(q || N(0, I))
    exit_mse: jax.Array  # MSE of standardised exit positions (VAE reconstruction; NaN for energy)
    energy_score: jax.Array  # energy score of prior samples, standardised (NaN in VAE training steps)
    absorption_mse: jax.Array  # MSE of absorption probabilities
    absorption_mae: jax.Array  # mean |a(f) - absorption|
    grad_norm: jax.Array  # global gradient norm before clipping (0 in evaluation)


def mean_metrics(metrics: list[Metrics], drop: tuple[str, ...] = ()) -> dict[str, float]:
    """Host-side means of a list of Metrics (device_get first to avoid op-by-op dispatch)."""
    values = np.asarray(jax.device_get([tuple(m) for m in metrics]), np.float64)  # [n, fields]
    return {k: float(v) for k, v in zip(Metrics._fields, values.mean(axis=0)) if k not in drop}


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

