"""How close the model's architecture gets when trained on the evaluation configs themselves.

`model_quality.py` measures a model against configs it has never been
trained on. This script asks what the same networks can represent at all:
it fine-tunes a training checkpoint on the first 4096 tracer exits of every
config of an evaluation set (same loss, surface steps and standardisation as
the checkpoint's run), then draws 4096 samples per config, as the renderer
does with 8 surface steps, and compares them with the *other* 4096 exits
(exits 4096..8191), next to the noise floor between the two halves. A
ratio that stays high here is the decoder family's limit; one that falls
fast says the shipped model's error is in learning the map from shapes to
distributions across the whole training set.

    python bench/capacity.py --checkpoint data/runs/v5/checkpoint.npz --data data/seen-v2 \\
        --steps 36000 --out bench/results/capacity.json

Prints the ratio (mean distance over mean floor) and the per-config median
before fine-tuning and every `--eval-every` steps.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from common import ROOT, write_json
from model_quality import SAMPLES, energy_distance, load_eval_set, mean_distance, params_sampler

sys.path.insert(0, str(ROOT))
import jax  # noqa: E402

from jax_train import data as data_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402
from jax_train import train as train_lib  # noqa: E402

#: Surface steps of the samples compared (what the shipped model.json prescribes).
EVAL_SURFACE_STEPS = 8


def load_configs(data: Path, limit: int):
    """Configs with 2 x SAMPLES tracer exits: (config, raw features [23], training exits, held-out exits)."""
    configs = []
    for n, (config, features, exits) in enumerate(load_eval_set(data)):
        if n >= limit:
            break
        if len(exits) >= 2 * SAMPLES:
            configs.append((config, np.asarray(features, np.float32), np.asarray(exits[:SAMPLES], np.float32),
                            np.asarray(exits[SAMPLES : 2 * SAMPLES], np.float64)))
    return configs


def evaluate(params, stats, configs, latent_z: int, seed: int) -> dict:
    """Energy distance of the model's samples to each config's held-out exits, and the noise floor."""
    sample = params_sampler(params, stats, EVAL_SURFACE_STEPS)
    rng = np.random.default_rng(seed)
    rows = []
    for config, features, trained, held_out in configs:
        exits, _ = sample(features, rng.standard_normal((SAMPLES, latent_z)).astype(np.float32))
        yy = mean_distance(held_out, held_out)
        rows.append({"config": int(config["config"]),
                     "model_distance": energy_distance(held_out, exits, yy),
                     "noise_floor": energy_distance(held_out, np.asarray(trained, np.float64), yy)})
    ratios = [r["model_distance"] / r["noise_floor"] for r in rows]
    return {"ratio": float(np.mean([r["model_distance"] for r in rows]) / np.mean([r["noise_floor"] for r in rows])),
            "median": float(np.median(ratios)), "configs": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--data", type=Path, required=True, help="an evaluation set (8192 tracer exits per config)")
    parser.add_argument("--configs", type=int, default=240, help="use the first N configs")
    parser.add_argument("--steps", type=int, default=36000)
    parser.add_argument("--eval-every", type=int, default=12000)
    parser.add_argument("--lr", type=float, default=2.5e-4, help="constant learning rate of Adam")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()

    from tqdm import tqdm

    ckpt = train_lib.load_checkpoint(args.checkpoint)
    run = ckpt.meta["run"]
    stats = data_lib.Standardization.from_json(ckpt.meta["standardization"])
    configs = load_configs(args.data, args.configs)
    features = np.concatenate([np.repeat(f[None], SAMPLES, 0) for _, f, _, _ in configs])
    exits = np.concatenate([e for _, _, e, _ in configs])
    absorption = np.repeat(np.array([c["absorption"] for c, _, _, _ in configs], np.float32), SAMPLES)

    model = model_lib.ModelConfig.from_json(run["model"])
    # Constant learning rate: the first decay would come after the last step.
    optimizer = train_lib.make_optimizer(train_lib.Schedule(lr=args.lr, decay_steps=args.steps + 1))
    step = jax.jit(train_lib.make_train_step(
        optimizer, stats, train_lib.LossWeights(**run["weights"]), train_lib.Objective(**run["objective"]),
        model.surface_steps))  # fmt: skip
    params, opt_state = ckpt.params, optimizer.init(ckpt.params)
    key, rng = jax.random.PRNGKey(args.seed), np.random.default_rng(args.seed)
    batch = run["batch"]

    history = [{"step": 0, **evaluate(params, stats, configs, model.latent_dim, args.seed)}]
    print(f"{len(configs)} configs; step 0: ratio {history[-1]['ratio']:.2f}, median {history[-1]['median']:.2f}")
    bar = tqdm(range(1, args.steps + 1), desc="fine-tuning", unit="step")
    for s in bar:
        rows = rng.integers(0, len(features), batch)
        key, step_key = jax.random.split(key)
        params, opt_state, metrics = step(
            params, opt_state, data_lib.Batch(features[rows], exits[rows], absorption[rows]), step_key)  # fmt: skip
        if s % 500 == 0:
            bar.set_postfix(energy_score=f"{float(metrics.energy_score):.4f}")
        if s % args.eval_every == 0 or s == args.steps:
            history.append({"step": s, **evaluate(params, stats, configs, model.latent_dim, args.seed)})
            bar.write(f"step {s}: ratio {history[-1]['ratio']:.2f}, median {history[-1]['median']:.2f}")
    if args.out:
        write_json(args.out, {"checkpoint": str(args.checkpoint), "data": str(args.data), "lr": args.lr,
                              "history": history})


if __name__ == "__main__":
    main()
