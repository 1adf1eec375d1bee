"""Trains the learned BSSRDF (feature, absorption and sampling nets) on ``sss gen-data`` output.

Usage::

    python jax_train/train.py
    python jax_train/train.py --config jax_train/configs/shipped.toml --stage stage1 [--resume]
    python jax_train/train.py --data data/v1 --out out/train-v1 --steps 1000000
    python jax_train/train.py --data data/v1 --out out/train-v1 --steps 2000000 --resume

With neither ``--config``, ``--data`` nor ``--out`` it runs the default
recipe, ``configs/default.toml``: it makes a small data set with ``sss
gen-data`` (``data/default``, ``--gen-data``) unless it is there, trains the
shipped model's objective for a few minutes on 2 cores into
``out/default`` and exports the model to ``out/default/model``
(``--export``), which ``render --model`` renders with; flags given beside it
override its settings. ``--config FILE --stage NAME`` applies a section of a
config file the same way (``config.py``): ``configs/shipped.toml`` holds the
stages of the shipped model, and the run records the section it came from in
its checkpoint and in the exported ``model.json``.

The pieces: ``losses.py`` (the VAE and energy objectives, ``--objective``),
``step.py`` (optimiser, the jitted step, ``--ema``, ``--mirror``),
``checkpoint.py`` (the run's state on disk, ``--resume``),
``warm_start.py`` (``--init``), ``runlog.py`` (log and plot), ``loop.py``
(the loop), ``gen_data.py`` and ``export.py``; this file is the command
line.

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
folder (``models/``). The source must have the same networks and data; its
step and parameter hash are recorded in the run config.
``--init-other-data`` admits a source trained on another data set
(``warm_start.py``).
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as `python jax_train/train.py`
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    from jax_train.venv import use_project_venv

    use_project_venv()

from jax_train import config as config_lib  # noqa: E402
from jax_train import data as data_lib  # noqa: E402
from jax_train import export as export_lib  # noqa: E402
from jax_train import gen_data as gen_data_lib  # noqa: E402
from jax_train import model as model_lib  # noqa: E402
from jax_train.checkpoint import CHECKPOINT_NAME  # noqa: E402
from jax_train.loop import TrainOptions, train  # noqa: E402
from jax_train.losses import BATCH_UNITS, OBJECTIVES, LossWeights, Objective  # noqa: E402
from jax_train.step import Schedule  # noqa: E402

# bench/ imports these from here (as `train_lib.<name>`), as it did before the split.
from jax_train.checkpoint import load_checkpoint  # noqa: E402, F401
from jax_train.step import make_optimizer, make_train_step  # noqa: E402, F401

#: The recipe of a run given neither --config, --data nor --out.
DEFAULT_CONFIG = config_lib.CONFIG_DIR / "default.toml"


def layer_widths(text: str) -> tuple[int, ...]:
    """'128,128,64' -> (128, 128, 64): positive layer widths."""
    try:
        widths = tuple(int(w) for w in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of integers") from None
    if not all(w > 0 for w in widths):
        raise argparse.ArgumentTypeError(f"{text!r}: every width must be positive")
    return widths


def build_parser() -> argparse.ArgumentParser:
    """train.py's options (``--help``); a config's keys are their names (config.py)."""
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    config_lib.add_options(p)
    p.add_argument("--data", type=Path, default=None, help="data set folder (manifest.json + shards)")
    p.add_argument(
        "--gen-data",
        type=int,
        default=None,
        metavar="CONFIGS",
        help=f"if --data has no manifest.json, first make it: sss gen-data --configs CONFIGS --seed "
        f"{gen_data_lib.SEED} (sss from $SSS_BIN, else target/release/sss)",
    )
    p.add_argument("--out", type=Path, default=None, help="run folder: checkpoint.npz, log.csv, loss.png")
    p.add_argument("--steps", type=int, default=None, help="total steps to reach (also when resuming)")
    p.add_argument(
        "--export",
        type=Path,
        default=None,
        metavar="MODEL_DIR",
        help="at the end, export the run's model into this folder (as export.py does, with the run's surface steps)",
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
            type=layer_widths,
            default=widths,
            help=f"comma-separated layer widths of the {net} net (default {','.join(map(str, widths))}, the authors')",
        )
    p.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    return p


def parse_args(argv: list[str] | None = None) -> TrainOptions:
    """Parses the command line, with its --config's settings or else the default run's, into TrainOptions."""
    p = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        expanded, recipe = config_lib.expand(p, argv)
        a = p.parse_args(expanded)
        if recipe is None and a.data is None and a.out is None:
            expanded, recipe = config_lib.expand(p, ["--config", str(DEFAULT_CONFIG), *argv])
            a = p.parse_args(expanded)
            recipe = {**recipe, "command_line": argv}  # what was typed: the default is no choice
    except config_lib.ConfigError as e:
        p.error(str(e))
    missing = [f"--{name}" for name in ("data", "out", "steps") if getattr(a, name) is None]
    if missing:
        p.error(
            f"{', '.join(missing)} needed, or a --config that sets them (with neither --config, --data "
            f"nor --out, train.py runs {config_lib.shown(DEFAULT_CONFIG)})"
        )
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
    if a.gen_data is not None and a.gen_data <= 0:
        p.error("--gen-data must be positive")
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
        gen_data=a.gen_data,
        export=a.export,
        recipe=recipe,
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
    shown = config_lib.shown
    model = f"the model will be written to {shown(opts.export)}" if opts.export else (
        f"export a model of it with: python jax_train/export.py --checkpoint {shown(opts.out / CHECKPOINT_NAME)} "
        "--out MODEL_DIR"
    )
    print(f"training {opts.steps} steps into {shown(opts.out)}; {model}", file=sys.stderr, flush=True)
    try:
        if opts.gen_data is not None:
            gen_data_lib.ensure_data(opts.data, opts.gen_data)
        state, history = train(opts)
        if opts.export:
            exported = export_lib.export(opts.out / CHECKPOINT_NAME, opts.export)
    except (
        data_lib.DataError, ValueError, FloatingPointError, gen_data_lib.GenDataError, export_lib.ExportError
    ) as e:  # fmt: skip
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    if opts.export:
        print(
            f"wrote the model of step {exported.metadata['training']['steps']} to {shown(opts.export)}; render "
            f"with it: target/release/render --model {shown(opts.export)} (cargo build --release --bin render)",
            file=sys.stderr,
        )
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
