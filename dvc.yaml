# The embedded default: synthesized demos in real LIBERO scenes -> replay -> prefixes -> cache-hidden on a tiny
# random-init pi05 -> train-heads -> evaluate (on the evaluation split). Outputs are whole folders (DVC slows down
# with many tracked files); the stages are resumable (their completion markers decide what is redone), so outputs
# persist between runs. The heads train with lr 1e-3 here (the paper's 1e-4 needs far more steps than 2 cores give).
# Written by scripts/dvc_yaml.py from premover_data/graphs.py: edit there.
stages:
  demos:
    cmd: premover-data demos --params params.yaml:demos --out data/demos
    deps:
      - premover_data/__init__.py
      - premover_data/artifacts
      - premover_data/benchmarks.py
      - premover_data/errors.py
      - premover_data/executors
      - premover_data/io.py
      - premover_data/manifest.py
      - premover_data/numerics.py
      - premover_data/paper.py
      - premover_data/parameters.py
      - premover_data/paths.py
      - premover_data/recipes.py
      - premover_data/schema.py
      - premover_data/sim
      - premover_data/sources
      - premover_data/stages/base.py
      - premover_data/stages/demos.py
      - premover_data/stages/outputs.py
    params:
      - demos
    outs:
      - data/demos:
          persist: true
  replay:
    cmd: >-
      premover-data replay --params params.yaml:replay --manifest data/demos/manifest.yaml --out data/frames
      && premover-data show frames data/frames --out data/frames/meta/frames.png
    deps:
      - data/demos
      - premover_data/__init__.py
      - premover_data/artifacts
      - premover_data/benchmarks.py
      - premover_data/errors.py
      - premover_data/executors
      - premover_data/io.py
      - premover_data/language
      - premover_data/manifest.py
      - premover_data/numerics.py
      - premover_data/paper.py
      - premover_data/parameters.py
      - premover_data/paths.py
      - premover_data/recipes.py
      - premover_data/schema.py
      - premover_data/show.py
      - premover_data/sim
      - premover_data/sources
      - premover_data/stages/base.py
      - premover_data/stages/outputs.py
      - premover_data/stages/replay.py
      - premover_data/transforms
    params:
      - replay
    outs:
      - data/frames:
          persist: true
  prefixes:
    cmd: premover-data prefixes data/frames --params params.yaml:prefixes --out data/prefixes
    deps:
      - data/frames
      - premover_data/__init__.py
      - premover_data/artifacts
      - premover_data/errors.py
      - premover_data/executors
      - premover_data/io.py
      - premover_data/language
      - premover_data/numerics.py
      - premover_data/paper.py
      - premover_data/parameters.py
      - premover_data/paths.py
      - premover_data/recipes.py
      - premover_data/schema.py
      - premover_data/stages/base.py
      - premover_data/stages/outputs.py
      - premover_data/stages/prefixes.py
    params:
      - prefixes
    outs:
      - data/prefixes:
          persist: true
  backbone:
    cmd: premover-data backbone --params params.yaml:backbone --demos data/demos --out data/backbone
    deps:
      - data/demos
      - premover_data/__init__.py
      - premover_data/backbones
      - premover_data/errors.py
      - premover_data/io.py
      - premover_data/numerics.py
      - premover_data/paths.py
      - premover_data/schema.py
      - premover_data/sources
      - premover_data/stages/backbone.py
      - premover_data/stages/outputs.py
      - premover_data/transforms
    params:
      - backbone
    outs:
      - data/backbone:
          persist: true
  cache-hidden:
    cmd: >-
      premover-data cache-hidden data/frames data/prefixes --params params.yaml:cache --checkpoint data/backbone
      --out data/hidden
    deps:
      - data/frames
      - data/prefixes
      - data/backbone
      - premover_data/__init__.py
      - premover_data/artifacts
      - premover_data/backbones
      - premover_data/benchmarks.py
      - premover_data/errors.py
      - premover_data/executors
      - premover_data/io.py
      - premover_data/manifest.py
      - premover_data/numerics.py
      - premover_data/paper.py
      - premover_data/parameters.py
      - premover_data/paths.py
      - premover_data/recipes.py
      - premover_data/schema.py
      - premover_data/sim
      - premover_data/sources
      - premover_data/stages/base.py
      - premover_data/stages/cache_hidden.py
      - premover_data/stages/outputs.py
      - premover_data/transforms
    params:
      - cache
    outs:
      - data/hidden:
          persist: true
  train-heads:
    cmd: premover-data train-heads data/hidden data/frames --params params.yaml:heads --out data/heads
    deps:
      - data/hidden
      - data/frames
      - premover_data/__init__.py
      - premover_data/artifacts
      - premover_data/benchmarks.py
      - premover_data/code_deps.py
      - premover_data/errors.py
      - premover_data/executors
      - premover_data/heads
      - premover_data/io.py
      - premover_data/manifest.py
      - premover_data/numerics.py
      - premover_data/paper.py
      - premover_data/parameters.py
      - premover_data/paths.py
      - premover_data/recipes.py
      - premover_data/schema.py
      - premover_data/sim
      - premover_data/sources
      - premover_data/stages/base.py
      - premover_data/stages/outputs.py
      - premover_data/stages/train_heads.py
    params:
      - heads
    outs:
      - data/heads/heads.safetensors
      - data/heads/config.json
    metrics:
      - data/heads/metrics.json:
          cache: false
    plots:
      - data/heads/plots/curves.json:
          cache: false
          x: epoch
          y: eval_loss
  evaluate:
    cmd: premover-data evaluate data/heads/heads.safetensors data/hidden data/frames data/prefixes --out data/eval
    deps:
      - data/heads/heads.safetensors
      - data/hidden
      - data/frames
      - data/prefixes
      - premover_data/__init__.py
      - premover_data/artifacts
      - premover_data/benchmarks.py
      - premover_data/errors.py
      - premover_data/executors
      - premover_data/heads
      - premover_data/io.py
      - premover_data/manifest.py
      - premover_data/numerics.py
      - premover_data/paper.py
      - premover_data/parameters.py
      - premover_data/paths.py
      - premover_data/recipes.py
      - premover_data/schema.py
      - premover_data/show.py
      - premover_data/sim
      - premover_data/sources
      - premover_data/stages/base.py
      - premover_data/stages/evaluate.py
      - premover_data/stages/outputs.py
    outs:
      - data/eval/focus.png
    metrics:
      - data/eval/metrics.json:
          cache: false
  rollout:  # a scripted policy (rollout/scripted.py) at the paper's 12 steps per token: 160 acting steps, episodes
    # 15-16
    cmd: >-
      premover-data rollout data/heads/heads.safetensors --params params.yaml:rollout --checkpoint data/backbone
      --out data/rollout
    deps:
      - data/heads/heads.safetensors
      - data/heads/config.json
      - data/backbone
      - premover_data/__init__.py
      - premover_data/artifacts
      - premover_data/backbones
      - premover_data/benchmarks.py
      - premover_data/errors.py
      - premover_data/executors
      - premover_data/heads
      - premover_data/io.py
      - premover_data/language
      - premover_data/numerics.py
      - premover_data/paper.py
      - premover_data/parameters.py
      - premover_data/paths.py
      - premover_data/recipes.py
      - premover_data/rollout
      - premover_data/schema.py
      - premover_data/sim
      - premover_data/sources
      - premover_data/stages/base.py
      - premover_data/stages/outputs.py
      - premover_data/stages/rollout.py
      - premover_data/transforms
    params:
      - rollout
    outs:
      - data/rollout/data:
          persist: true
      - data/rollout/meta:
          persist: true
      - data/rollout/videos:
          persist: true
      - data/rollout/table.md
      - data/rollout/table.png
      - data/rollout/split.png
    metrics:
      - data/rollout/metrics.json:  # Table 1: success and wall-clock per protocol
          cache: false
