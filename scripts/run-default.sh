#!/usr/bin/env bash
# Run the embedded default pipeline (dvc.yaml) with the project's virtual environment, then say where things are.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
dvc repro "$@"
echo
echo "Embedded default done:"
echo "  demos      data/demos/      (LIBERO-layout HDF5 per task, manifest.yaml, meta/info.json)"
