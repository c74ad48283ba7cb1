#!/usr/bin/env bash
# VLA-Arena's simulator for `premover-data rollout` on VLA-Arena's suites, in .venv-arena beside the checkout: the
# package's own `premover-data setup-arena` (premover_data/sim/arena_setup.py: robosuite 1.5.1, vla-arena 1.0.0 in
# their own venv, the assets and task files linked, the place recorded). Set VLA_ARENA_ASSETS to VLA-Arena's asset
# tree (its hub download) to have its objects; LIBERO's fill in the rest. Run by scripts/setup.sh after .venv
# exists; idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/premover-data setup-arena .venv-arena ${VLA_ARENA_ASSETS:+--assets "$VLA_ARENA_ASSETS"} \
  ${PYTHON:+--python "$PYTHON"}
