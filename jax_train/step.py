"""One training step and one evaluation pass, as jitted pure functions of the state.

The loop (``loop.py``) only feeds batches to what this module builds, so
the state below is all that a run carries from step to step, and a
checkpoint of it (``checkpoint.py``) continues bit for bit.

Optimiser: Adam (optax defaults b1 0.9, b2 0.999, eps 1e-8) after global-norm
clipping at 100; learning rate lr * 0.8^floor(step / 100k), floored at lr / 8
(the authors' schedule).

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

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax

from jax_train import data as data_lib
from jax_train import model as model_lib
from jax_train.losses import (
    LossWeights,
    Metrics,
    Objective,
    energy_score,
    latent_and_exits,
    loss_fn,
    mean_metrics,
    prior_samples,
)


class Schedule(NamedTuple):
    """Optimiser hyper-parameters (authors' values except ``lr``, see module doc)."""

    lr: float = 1e-3
    decay_steps: int = 100_000
    decay_rate: float = 0.8
    floor_ratio: float = 1.0 / 8.0
    clip_norm: float = 100.0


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
        return mean_metrics(rows, drop=("grad_norm",))

    return evaluate


def validation_key(seed: int) -> jax.Array:
    """Fixed key of the validation z samples (independent of the training keys)."""
    return jax.random.key(seed ^ 0x7A11D)

