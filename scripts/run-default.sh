#!/usr/bin/env bash
# Run the embedded default pipeline (dvc.yaml) with the project's virtual environment, then say where things are.
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$PWD/.venv/bin:$PATH"
dvc repro "$@"
cat <<'TXT'

Embedded default done:
  demos      data/demos/                 LIBERO-layout HDF5 per task, manifest.yaml (sizes, sha256, split)
  frames     data/frames/data/*.parquet  RGB as the policy sees it, target masks on the 16x16 patch grid
             data/frames/meta/report.json (fidelity, empty masks, problems), data/frames/meta/frames.png
  prefixes   data/prefixes/data/*.parquet four prefixes per frame with readiness labels
             data/prefixes/meta/report.json (label balance, referents), data/prefixes/meta/emergence.png
  backbone   data/backbone/              tiny random-init pi05 checkpoint (LeRobot's architecture, small widths),
             assets/premover/tiny/norm_stats.json (openpi's statistics of the demos' states and actions)
  hidden     data/hidden/data/*.safetensors + data/hidden/index/*.parquet   layer-12 hidden states per (frame, prefix)
  heads      data/heads/heads.safetensors, config.json, metrics.json (dvc metrics show), plots/curves.json (dvc plots show)
  evaluate   data/eval/metrics.json (focus IoU, AUROC, readiness, seconds saved), data/eval/focus.png
  rollout    data/rollout/data/*.parquet (one episode each), metrics.json and table.md (the paper's Table 1 layout),
             data/rollout/videos/*.mp4 (episode 15 under each protocol: focus map and typed prefix)
TXT
