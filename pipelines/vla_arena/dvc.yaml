# vla_arena: the same chain as the embedded default, over the real demo files that manifests/vla_arena.yaml pins.
# Run from the repository root: dvc repro pipelines/vla_arena/dvc.yaml
stages:
  verify:
    cmd: premover-data verify ../../manifests/vla_arena.yaml --no-pin
    deps:
      - ../../manifests/vla_arena.yaml
      - ../../premover_data/manifest.py
      - ../../premover_data/api.py
      - ../../premover_data/io.py
      - ../../premover_data/errors.py
  replay:
    cmd: >-
      premover-data replay --manifest ../../manifests/vla_arena.yaml --out ../../data/vla_arena/frames
      --frame-stride ${replay.frame_stride} --asset-root ${replay.asset_root}
      --resize ${replay.resize} --splits ${replay.splits} --workers ${replay.workers} --executor ${replay.executor}
    deps:
      - ../../manifests/vla_arena.yaml
      - ../../data/vla_arena/distractor_dynamic_distractors
      - ../../data/vla_arena/distractor_static_distractors
      - ../../data/vla_arena/extrapolation_preposition_combinations
      - ../../data/vla_arena/extrapolation_task_workflows
      - ../../data/vla_arena/extrapolation_unseen_objects
      - ../../data/vla_arena/long_horizon
      - ../../data/vla_arena/safety_cautious_grasp
      - ../../data/vla_arena/safety_dynamic_obstacles
      - ../../data/vla_arena/safety_hazard_avoidance
      - ../../data/vla_arena/safety_state_preservation
      - ../../data/vla_arena/safety_static_obstacles
      - ../../premover_data/stages/replay.py
      - ../../premover_data/sim
      - ../../premover_data/sources
      - ../../premover_data/api.py
      - ../../premover_data/stages/base.py
      - ../../premover_data/schema.py
      - ../../premover_data/artifacts
      - ../../premover_data/io.py
      - ../../premover_data/layout.py
      - ../../premover_data/errors.py
      - ../../premover_data/executors
    params:
      - replay
    outs:
      - ../../data/vla_arena/frames:
          persist: true
          cache: false
  prefixes:
    cmd: >-
      premover-data prefixes ../../data/vla_arena/frames --out ../../data/vla_arena/prefixes
      --instruction ${prefixes.instruction} --seed ${prefixes.seed}
    deps:
      - ../../data/vla_arena/frames
      - ../../premover_data/stages/prefixes.py
      - ../../premover_data/language
      - ../../premover_data/api.py
      - ../../premover_data/stages/base.py
      - ../../premover_data/schema.py
      - ../../premover_data/artifacts
      - ../../premover_data/io.py
      - ../../premover_data/layout.py
      - ../../premover_data/errors.py
      - ../../premover_data/executors
    params:
      - prefixes
    outs:
      - ../../data/vla_arena/prefixes:
          persist: true
  cache-hidden:
    cmd: >-
      premover-data cache-hidden ../../data/vla_arena/frames ../../data/vla_arena/prefixes --checkpoint ${cache.checkpoint}
      --out ../../data/vla_arena/hidden --layer ${cache.layer} --prompt-format ${cache.prompt_format}
      --batch-size ${cache.batch_size} --executor ${cache.executor}
    deps:
      - ../../data/vla_arena/frames
      - ../../data/vla_arena/prefixes
      - ../../premover_data/stages/cache.py
      - ../../premover_data/backbones
      - ../../premover_data/api.py
      - ../../premover_data/stages/base.py
      - ../../premover_data/schema.py
      - ../../premover_data/artifacts
      - ../../premover_data/io.py
      - ../../premover_data/layout.py
      - ../../premover_data/errors.py
      - ../../premover_data/executors
    params:
      - cache
    outs:
      - ../../data/vla_arena/hidden:
          persist: true
          cache: false
  train-heads:
    cmd: >-
      premover-data train-heads ../../data/vla_arena/hidden ../../data/vla_arena/frames --out ../../data/vla_arena/heads
      --epochs ${heads.epochs} --batch-size ${heads.batch_size} --lr ${heads.lr} --seed ${heads.seed}
    deps:
      - ../../data/vla_arena/hidden
      - ../../premover_data/stages/heads.py
      - ../../premover_data/heads
      - ../../premover_data/api.py
      - ../../premover_data/stages/base.py
      - ../../premover_data/schema.py
      - ../../premover_data/artifacts
      - ../../premover_data/io.py
      - ../../premover_data/layout.py
      - ../../premover_data/errors.py
      - ../../premover_data/executors
    params:
      - heads
    outs:
      - ../../data/vla_arena/heads/heads.safetensors
      - ../../data/vla_arena/heads/config.json
    metrics:
      - ../../data/vla_arena/heads/metrics.json:
          cache: false
    plots:
      - ../../data/vla_arena/heads/plots/curves.json:
          cache: false
          x: epoch
          y: eval_loss
  evaluate:
    cmd: >-
      premover-data evaluate ../../data/vla_arena/heads/heads.safetensors ../../data/vla_arena/hidden ../../data/vla_arena/frames
      ../../data/vla_arena/prefixes --out ../../data/vla_arena/eval
    deps:
      - ../../data/vla_arena/heads/heads.safetensors
      - ../../data/vla_arena/hidden
      - ../../premover_data/stages/evaluate.py
      - ../../premover_data/stages/heads.py
      - ../../premover_data/heads
      - ../../premover_data/show.py
      - ../../premover_data/api.py
      - ../../premover_data/stages/base.py
      - ../../premover_data/schema.py
      - ../../premover_data/artifacts
      - ../../premover_data/io.py
      - ../../premover_data/layout.py
      - ../../premover_data/errors.py
      - ../../premover_data/executors
    metrics:
      - ../../data/vla_arena/eval/metrics.json:
          cache: false
    outs:
      - ../../data/vla_arena/eval/focus.png
  rollout:  # the paper's VLA-Arena table: level 1, 5 tasks per suite, evaluation episodes 15-49, three protocols,
    # in VLA-Arena's own simulator (.venv-arena: link the asset tree into it with
    # VLA_ARENA_ASSETS=data/vla_arena/assets bash scripts/setup-vla-arena.sh)
    foreach: ${rollout.suites}
    do:
      cmd: >-
        premover-data rollout ../../data/vla_arena/heads/heads.safetensors --checkpoint ${cache.checkpoint}
        --out ../../data/vla_arena/rollout/${item} --suite ${item}/level_1 --tasks ${rollout.tasks}
        --episodes ${rollout.episodes} --protocol ${rollout.protocols} --alpha ${rollout.alpha}
        --videos ${rollout.videos} --workers ${rollout.workers} --executor ${rollout.executor}
      deps:
        - ../../data/vla_arena/heads/heads.safetensors
        - ../../data/vla_arena/heads/config.json
        - ../../premover_data/rollout
        - ../../premover_data/stages/rollout.py
        - ../../premover_data/backbones
        - ../../premover_data/heads
        - ../../premover_data/sim
        - ../../premover_data/sources
        - ../../premover_data/api.py
        - ../../premover_data/stages/base.py
        - ../../premover_data/schema.py
        - ../../premover_data/io.py
        - ../../premover_data/executors
      params:
        - rollout
      outs:
        - ../../data/vla_arena/rollout/${item}:
            persist: true
