"""Shared pytest fixtures for the Python-side tests."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def sss_bin() -> Path:
    """Path to the release `sss` binary.

    Taken from $SSS_BIN (relative paths are resolved against the repo root),
    defaulting to target/release/sss. Fails, rather than skips, when the binary
    is missing: scripts/test.sh builds it before running pytest, so a missing
    binary means the build step was skipped or broken.
    """
    path = Path(os.environ.get("SSS_BIN", "target/release/sss"))
    if not path.is_absolute():
        path = REPO_ROOT / path
    if not path.is_file():
        pytest.fail(
            f"sss binary not found at {path}; build it with "
            "`cargo build --release --bin sss` (or set SSS_BIN)",
            pytrace=False,
        )
    if not os.access(path, os.X_OK):
        pytest.fail(f"sss binary at {path} is not executable", pytrace=False)
    return path
