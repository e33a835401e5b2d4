#!/usr/bin/env bash
# The Python tier: builds the `brume` CLI and the `brume` wheel (crates/brume-py, maturin),
# installs the wheel into a fresh venv, and runs the pytest suite there (the module against
# the CLI: bit-identical images, the CLI's messages, Ctrl-C, info, grids, compare, the
# README's example). Needs python3 (3.11+ for the tests' tomllib) and PyPI for maturin,
# numpy and pytest. Extra arguments go to pytest (e.g. -k ctrl_c).
#   tools/python_tests.sh [PYTEST ARGS...]
# BRUME_PY_VENV: the venv to (re)create (default target/python-venv).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
venv=${BRUME_PY_VENV:-$root/target/python-venv}
export CARGO_INCREMENTAL=${CARGO_INCREMENTAL:-0}
# One target folder: the module's dependencies build once for both workspaces.
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$root/target}

cargo build --release --locked -p brume-cli --manifest-path "$root/Cargo.toml"
python3 -m venv --clear "$venv"
"$venv/bin/pip" install --quiet maturin numpy pytest
rm -rf "$CARGO_TARGET_DIR/wheels"
(cd "$root/crates/brume-py" && "$venv/bin/maturin" build --release --locked --out "$CARGO_TARGET_DIR/wheels")
"$venv/bin/pip" install --quiet --force-reinstall "$CARGO_TARGET_DIR"/wheels/brume-*.whl
cd "$root/crates/brume-py/tests"
BRUME_ROOT="$root" BRUME_CLI="$CARGO_TARGET_DIR/release/brume" "$venv/bin/python" -m pytest -q "$@" .
