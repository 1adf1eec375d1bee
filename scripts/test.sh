#!/usr/bin/env bash
# The project's single full-test command (also what CI runs via .ci/run).
#
#   1. Python venv at .venv with the pinned jax_train requirements
#      (re-created when requirements.txt / constraints.txt change).
#   2. cargo fmt --check, clippy (-D warnings), cargo test --release.
#   3. cargo build --release --bin sss, then pytest over tests/python.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

PYTHON="${PYTHON:-python3}"
VENV="$ROOT/.venv"
REQ="jax_train/requirements.txt"
CONSTRAINTS="jax_train/constraints.txt"
STAMP="$VENV/.requirements.sha256"

export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
export PIP_DISABLE_PIP_VERSION_CHECK=1
export PIP_NO_INPUT=1
# The venv is the only copy needed; a wheel cache would double its disk use.
export PIP_NO_CACHE_DIR=1
export PYTHONDONTWRITEBYTECODE=1

SECONDS=0
section() {
    printf '\n==================== %s ====================  [t=%ss]\n' "$1" "$SECONDS"
}

# ---------------------------------------------------------------------------
section "python venv"
"$PYTHON" - <<'PY' || { echo "error: Python >= 3.11 required (set PYTHON=...)" >&2; exit 1; }
import sys
sys.exit(0 if sys.version_info[:2] >= (3, 11) else 1)
PY

# The stamp covers both pin files and the interpreter version.
want_hash="$(
    {
        cat "$REQ" "$CONSTRAINTS"
        "$PYTHON" -c 'import sys; print(sys.version)'
    } | sha256sum | cut -d' ' -f1
)"
have_hash="$(cat "$STAMP" 2>/dev/null || true)"

if [[ ! -x "$VENV/bin/python" ]] || ! "$VENV/bin/python" -c '' 2>/dev/null \
    || [[ "$want_hash" != "$have_hash" ]]; then
    echo "(re)creating $VENV and installing $REQ"
    rm -rf "$VENV"
    "$PYTHON" -m venv "$VENV"
    # -q keeps the log short; pip still prints errors (and exits non-zero).
    "$VENV/bin/python" -m pip install -q -r "$REQ"
    "$VENV/bin/python" -m pip check
    echo "$want_hash" > "$STAMP"
    echo "venv ready"
else
    echo "venv up to date ($STAMP matches)"
fi
"$VENV/bin/python" --version

# ---------------------------------------------------------------------------
section "cargo fmt --check"
cargo fmt --all --check

section "cargo clippy"
cargo clippy --all-targets --release -- -D warnings

section "cargo test"
cargo test --release

section "cargo build --bin sss"
cargo build --release --bin sss

# ---------------------------------------------------------------------------
section "pytest tests/python"
export SSS_BIN="${CARGO_TARGET_DIR:-$ROOT/target}/release/sss"
echo "SSS_BIN=$SSS_BIN"
set +e
"$VENV/bin/python" -m pytest -q -p no:cacheprovider tests/python
rc=$?
set -e
if [[ $rc -eq 5 ]]; then
    echo "error: pytest collected no tests in tests/python" >&2
fi
if [[ $rc -ne 0 ]]; then
    echo "FAILED: pytest exited with $rc" >&2
    exit "$rc"
fi

section "all checks passed"
