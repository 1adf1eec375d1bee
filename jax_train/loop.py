"""The training loop: runs (or resumes) a run to its step count.

Feeds batches to the step of ``step.py`` and writes, into the run folder,
``checkpoint.npz`` (``checkpoint.py``: every ``--checkpoint-minutes``, at
the end and on Ctrl-C), ``log.csv`` and ``loss.png`` (``runlog.py``). A
resumption restores parameters, optimiser state, step, PRNG key and data
position from the checkpoint and continues bit for bit as if the run had not
stopped; it is refused when the run's settings (:class:`checkpoint.RunConfig`)
differ from the checkpoint's.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path
from typing import NamedTuple

import jax
import numpy as np

from jax_train import data as data_lib
from jax_train import model as model_lib
from jax_train.checkpoint import (
    CHECKPOINT_NAME,
    RunConfig,
    initial_state,
    load_checkpoint,
    restore_state,
    save_checkpoint,
)
from jax_train.losses import LossWeights, Metrics, Objective, mean_metrics
from jax_train.runlog import LOG_NAME, PLOT_NAME, write_log, write_plot
from jax_train.step import (
    Schedule,
    TrainState,
    learning_rate_schedule,
    make_advance,
    make_evaluate,
    make_optimizer,
    make_train_step,
    validation_key,
)
from jax_train.warm_start import init_source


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
    gen_data: int | None = None  # configs of the data set train.py makes when ``data`` has none
    export: Path | None = None  # model folder train.py exports the finished run into
    recipe: dict | None = None  # the config section the settings came from (config.expand)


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
    recipe = opts.recipe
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
        recipe = ckpt.meta.get("recipe") if recipe is None else recipe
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
            ckpt_path, state, run, dataset.manifest["statistics"]["train"], stats, history, recipe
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
                row = mean_metrics(pending)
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
