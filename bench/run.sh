#!/usr/bin/env bash
# The side-by-side of telestudy's solver and SciPy: bench/run.sh [N] [SEED] [REPEATS].
# Makes bench/.venv (numpy, scipy from PyPI) on first use; builds telestudy in release mode.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! bench/.venv/bin/python -c 'import numpy, scipy' >/dev/null 2>&1; then
  echo "bench: creating bench/.venv with numpy and scipy" >&2
  python3 -m venv bench/.venv
  bench/.venv/bin/pip install --quiet --disable-pip-version-check numpy scipy
fi
cargo build --release -p orchestrator --bin telestudy >&2
exec bench/.venv/bin/python bench/compare.py target/release/telestudy "${1:-500}" "${2:-1}" "${3:-3}"
