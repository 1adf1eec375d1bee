"""Makes a training set with the Rust tracer when a run names one that does not exist yet.

``train.py --gen-data N`` (set by the default run, ``configs/default.toml``)
runs ``sss gen-data --configs N --seed 0 --out DATA`` before training when
``DATA`` has no ``manifest.json``, so that ``python jax_train/train.py`` works
from a fresh checkout with nothing but the built ``sss`` binary. A data set
that exists is used as it is, whatever its size; an interrupted one is
completed (``gen-data`` resumes, keeping finished shards).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
#: Seed of the data sets made here (the run's own --seed is the training's).
SEED = 0


class GenDataError(RuntimeError):
    """No ``sss`` binary, or ``sss gen-data`` failed."""


def find_sss() -> Path:
    """The ``sss`` binary: ``$SSS_BIN`` (relative to the repository root), else
    ``target/release/sss`` of the repository.

    Raises:
      GenDataError: saying how to build it.
    """
    path = Path(os.environ.get("SSS_BIN", "target/release/sss"))
    path = path if path.is_absolute() else REPO / path
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise GenDataError(
            f"no sss binary at {path} to make the data set: build it with "
            "`cargo build --release --bin sss` (or set SSS_BIN), or give --data"
        )
    return path


def gen_data_command(sss: Path, data: Path, configs: int) -> list[str]:
    """The ``sss gen-data`` command line that makes ``data``."""
    return [str(sss), "gen-data", "--configs", str(configs), "--seed", str(SEED), "--out", str(data)]


def ensure_data(data: Path, configs: int) -> bool:
    """Makes the data set ``data`` of ``configs`` configs unless it has a manifest; True if it made one.

    Raises:
      GenDataError: no binary, or gen-data failed (its own message is on stderr).
    """
    if (data / "manifest.json").exists():
        return False
    command = gen_data_command(find_sss(), data, configs)
    print(f"{data}: no data set yet; making it: {' '.join(command)}", file=sys.stderr, flush=True)
    done = subprocess.run(command, stdout=sys.stderr)
    if done.returncode != 0:
        raise GenDataError(f"sss gen-data exited with status {done.returncode}; {data} is incomplete")
    return True
