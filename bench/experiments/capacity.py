"""How close the model's architecture gets when trained on the evaluation configs themselves.

`bench/eval/model_quality.py` measures a model against configs it has never been
trained on. This script asks what the same networks can represent at all:
it fine-tunes a training checkpoint on the first 4096 tracer exits of every
config of an evaluation set (same loss, surface steps and standardisation as
the checkpoint's run), then draws 4096 samples per config, as the renderer
does with 8 surface steps, and compares them with the *other* 4096 exits
(exits 4096..8191), next to the noise floor between the two halves. A
ratio that stays high here is the limit of the networks' capacity (or of
the optimisation); one that falls fast says the shipped model's error is in
learning the map from shapes to distributions across the whole training set.
With `--per-config` each config gets its own copy of the checkpoint, so the
ratio is what the decoder family can represent one distribution at a time.

    python bench/experiments/capacity.py --checkpoint data/runs/v5/checkpoint.npz --data data/seen-v2 \\
        --steps 36000 --out docs/notebook/2026-12-14-capacity/capacity.json
    python bench/experiments/capacity.py --checkpoint data/runs/v5/checkpoint.npz --data data/seen-v2 --configs 48 \\
        --per-config --steps 2000 --decay-steps 500 --eval-every 500 --out docs/notebook/2026-12-14-capacity/capacity_per_config.json
    python bench/experiments/capacity.py --checkpoint data/runs/v5/checkpoint.npz --data data/seen-v2 --configs 48 \\
        --steps 96000 --decay-steps 24000 --eval-every 24000 --out docs/notebook/2026-12-14-capacity/capacity_joint48.json

The last two give each config the same 1M training samples (2000 x 512),
alone and sharing one network. `--widen 128` first widens the hidden layers
(`model.widen`: the same function, more units to learn with).

Prints the ratio (mean distance over mean floor) and the per-config median
before fine-tuning and every `--eval-every` steps (of each config's copy
with `--per-config`), then over all configs at each of those steps.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the repository root: bench, jax_train
from bench.common import ROOT, write_json  # noqa: E402
from bench.evaluation import SAMPLES, floored_configs, params_sampler  # noqa: E402
from bench.metrics import energy_distance, mean_distance  # noqa: E402

import jax  # noqa: E402

from jax_train import data as data_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402
from jax_train import train as train_lib  # noqa: E402

#: Surface steps of the samples compared (what the shipped model.json prescribes).
EVAL_SURFACE_STEPS = 8


class Config(NamedTuple):
    """One evaluation config, split into the exits fine-tuned on and those compared with."""

    config: dict  # its row of configs.npy
    features: np.ndarray  # raw features [23], float32
    trained: np.ndarray  # exits 0..SAMPLES-1, float32
    held_out: np.ndarray  # exits SAMPLES..2 SAMPLES-1, float64
    held_out_spread: float  # E|Y - Y'| of the held-out exits, shared by every distance to them
    noise_floor: float  # energy distance between the trained and held-out exits


def load_configs(data: Path, limit: int, frame: str) -> list[Config]:
    """The first `limit` configs that have 2 x SAMPLES tracer exits, with their (fixed) noise
    floors; refused where a checkpoint trained in ``frame`` cannot read their incident frame
    (``model_quality.load_eval_set``)."""
    configs = []
    for config, features, trained, held_out in floored_configs(data, frame, limit):
        spread = mean_distance(held_out, held_out)
        floor = energy_distance(held_out, trained, spread)
        features = np.asarray(features, np.float32)
        configs.append(Config(config, features, trained.astype(np.float32), held_out, spread, floor))
    return configs


def summarise(rows: list[dict]) -> dict:
    """Ratio (mean distance over mean floor) and per-config median of evaluation rows."""
    ratios = [r["model_distance"] / r["noise_floor"] for r in rows]
    return {"ratio": float(np.mean([r["model_distance"] for r in rows]) / np.mean([r["noise_floor"] for r in rows])),
            "median": float(np.median(ratios)), "configs": rows}


def evaluate(params, stats, configs: list[Config], latent_z: int, seed: int) -> list[dict]:
    """Energy distance of the model's samples to each config's held-out exits, and the noise floor."""
    sample = params_sampler(params, stats, EVAL_SURFACE_STEPS)
    rng = np.random.default_rng(seed)
    rows = []
    for c in configs:
        exits, _ = sample(c.features, rng.standard_normal((SAMPLES, latent_z)).astype(np.float32))
        rows.append({"config": int(c.config["config"]),
                     "model_distance": energy_distance(c.held_out, exits, c.held_out_spread),
                     "noise_floor": c.noise_floor})
    return rows


def training_rows(configs: list[Config]) -> data_lib.Batch:
    """Every config's training exits, each with its config's raw features and absorption."""
    return data_lib.Batch(
        np.concatenate([np.repeat(c.features[None], SAMPLES, 0) for c in configs]),
        np.concatenate([c.trained for c in configs]),
        np.repeat(np.array([c.config["absorption"] for c in configs], np.float32), SAMPLES))


def fine_tune(step, optimizer, params, rows: data_lib.Batch, steps: int, batch: int, seed: int, eval_every: int,
              evaluate_at, desc: str) -> list[dict]:
    """`steps` Adam steps from a fresh optimiser state, each on `batch` rows drawn uniformly with replacement.

    Returns ``evaluate_at(params)`` before the first step, every `eval_every` steps and after the last,
    each with its step."""
    from tqdm import tqdm

    opt_state = optimizer.init(params)
    key, rng = jax.random.PRNGKey(seed), np.random.default_rng(seed)
    history = [{"step": 0, "configs": evaluate_at(params)}]
    bar = tqdm(range(1, steps + 1), desc=desc, unit="step", leave=False)

    def report() -> None:
        result = summarise(history[-1]["configs"])
        bar.write(f"{desc}, step {history[-1]['step']}: ratio {result['ratio']:.2f}, median {result['median']:.2f}")

    report()
    for s in bar:
        drawn = rng.integers(0, len(rows.exits), batch)
        key, step_key = jax.random.split(key)
        params, opt_state, metrics = step(params, opt_state, data_lib.Batch(*(x[drawn] for x in rows)), step_key)
        if s % 500 == 0:
            bar.set_postfix(energy_score=f"{float(metrics.energy_score):.4f}")
        if s % eval_every == 0 or s == steps:
            history.append({"step": s, "configs": evaluate_at(params)})
            report()
    return history


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True, help="an evaluation set (8192 tracer exits per config)")
    parser.add_argument("--configs", type=int, default=240, help="use the first N configs")
    parser.add_argument("--per-config", action="store_true",
                        help="fine-tune a separate copy of the checkpoint on each config alone")
    parser.add_argument("--steps", type=int, default=36000, help="fine-tuning steps (per config with --per-config)")
    parser.add_argument("--eval-every", type=int, default=12000)
    parser.add_argument("--lr", type=float, default=2.5e-4, help="learning rate of Adam")
    parser.add_argument("--decay-steps", type=int, default=None,
                        help="multiply the learning rate by 0.8 every N steps (default: constant)")
    parser.add_argument("--widen", type=int, default=None,
                        help="first widen the feature net's and decoder's hidden layers to N units "
                             "(same function, model.widen)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    if args.decay_steps is not None and args.decay_steps < 1:
        parser.error("--decay-steps must be at least 1")

    ckpt = train_lib.load_checkpoint(args.checkpoint)
    run = ckpt.meta["run"]
    stats = data_lib.Standardization.from_json(ckpt.meta["standardization"])
    configs = load_configs(args.data, args.configs, run["frame"])
    model = model_lib.ModelConfig.from_json(run["model"])
    params = ckpt.model_params
    if args.widen:
        params, model = model_lib.widen(params, model, args.widen, seed=args.seed)
    # Without --decay-steps the learning rate is constant: the first decay comes after the last step.
    decay_steps = args.decay_steps or args.steps + 1
    optimizer = train_lib.make_optimizer(train_lib.Schedule(lr=args.lr, decay_steps=decay_steps))
    step = jax.jit(train_lib.make_train_step(
        optimizer, stats, train_lib.LossWeights(**run["weights"]), train_lib.Objective(**run["objective"]),
        model.surface_steps))  # fmt: skip

    def tune(selected, desc):
        return fine_tune(step, optimizer, params, training_rows(selected), args.steps, run["batch"], args.seed,
                         args.eval_every, lambda p: evaluate(p, stats, selected, model.latent_dim, args.seed), desc)

    if args.per_config:
        runs = [tune([c], f"config {int(c.config['config'])} ({n + 1}/{len(configs)})") for n, c in enumerate(configs)]
        history = [{"step": at[0]["step"], "configs": [row for r in at for row in r["configs"]]} for at in zip(*runs)]
    else:
        history = tune(configs, "fine-tuning")
    history = [{"step": h["step"], **summarise(h["configs"])} for h in history]
    print(f"{len(configs)} configs{', each fine-tuned alone' if args.per_config else ''}:")
    for h in history:
        print(f"  step {h['step']}: ratio {h['ratio']:.2f}, median {h['median']:.2f}")
    if args.out:
        write_json(args.out, {"checkpoint": str(args.checkpoint), "data": str(args.data),
                              "per_config": args.per_config, "widen": args.widen, "lr": args.lr,
                              "decay_steps": args.decay_steps, "history": history})


if __name__ == "__main__":
    main()
