"""Runs a jax_train script under the project's virtualenv when a Python without
the pinned packages starts it (`python jax_train/train.py` outside `.venv`).

Imports nothing beyond the standard library, so that it can run first."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

#: What `bash scripts/test.sh` creates, with jax_train/requirements.txt installed.
PROJECT_VENV = Path(__file__).resolve().parent.parent / ".venv"

#: The packages every jax_train script imports.
REQUIRED = ("jax", "optax", "numpy", "onnx", "onnxruntime")


def use_project_venv(venv: Path = PROJECT_VENV) -> None:
    """Returns if this Python has the packages; else re-executes the script under
    ``venv``'s Python (saying so in one line), or exits saying how to make it."""
    missing = [name for name in REQUIRED if importlib.util.find_spec(name) is None]
    if not missing:
        return
    python = venv / "bin" / "python"
    lacks = f"{sys.executable} lacks {', '.join(missing)}"
    if python.exists() and Path(sys.prefix).resolve() != venv.resolve():
        print(f"{lacks}: running under {python}", file=sys.stderr)
        os.execv(python, [str(python), *sys.argv])
    sys.exit(
        f"error: {lacks}; `bash scripts/test.sh` makes {venv} with the pinned packages "
        "(or: pip install -r jax_train/requirements.txt)"
    )
