# libero: the same chain as the embedded default, over the real demo files that manifests/libero.yaml pins.
# Run from the repository root: dvc repro pipelines/libero/dvc.yaml
stages:
  verify:
    cmd: premover-data verify ../../manifests/libero.yaml --no-pin
    deps:
      - ../../manifests/libero.yaml
      - ../../premover_data/manifest.py
      - ../../premover_data/api.py
      - ../../premover_data/io.py
      - ../../premover_data/errors.py
  replay:
    cmd: >-
      premover-data replay --manifest ../../manifests/libero.yaml --out ../../data/libero/frames
      --frame-stride ${replay.frame_stride} --resize ${replay.resize} --splits ${replay.splits} --workers ${replay.workers} --executor ${replay.executor}
    deps:
      - ../../manifests/libero.yaml
      - ../../data/libero/libero_10
      - ../../data/libero/libero_goal
      - ../../data/libero/libero_object
      - ../../data/libero/libero_spatial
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
      - ../../data/libero/frames:
          persist: true
          cache: false
  prefixes:
    cmd: >-
      premover-data prefixes ../../data/libero/frames --out ../../data/libero/prefixes
      --instruction ${prefixes.instruction} --seed ${prefixes.seed}
    deps:
      - ../../data/libero/frames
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
      - ../../data/libero/prefixes:
          persist: true
  cache-hidden:
    cmd: >-
      premover-data cache-hidden ../../data/libero/frames ../../data/libero/prefixes --checkpoint ${cache.checkpoint}
      --out ../../data/libero/hidden --layer ${cache.layer} --prompt-format ${cache.prompt_format}
      --batch-size ${cache.batch_size} --executor ${cache.executor}
    deps:
      - ../../data/libero/frames
      - ../../data/libero/prefixes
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
      - ../../data/libero/hidden:
          persist: true
          cache: false
  train-heads:
    cmd: >-
      premover-data train-heads ../../data/libero/hidden ../../data/libero/frames --out ../../data/libero/heads
      --epochs ${heads.epochs} --batch-size ${heads.batch_size} --lr ${heads.lr} --seed ${heads.seed}
    deps:
      - ../../data/libero/hidden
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
      - ../../data/libero/heads/heads.safetensors
      - ../../data/libero/heads/config.json
    metrics:
      - ../../data/libero/heads/metrics.json:
          cache: false
    plots:
      - ../../data/libero/heads/plots/curves.json:
          cache: false
          x: epoch
          y: eval_loss
  evaluate:
    cmd: >-
      premover-data evaluate ../../data/libero/heads/heads.safetensors ../../data/libero/hidden ../../data/libero/frames
      ../../data/libero/prefixes --out ../../data/libero/eval
    deps:
      - ../../data/libero/heads/heads.safetensors
      - ../../data/libero/hidden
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
      - ../../data/libero/eval/metrics.json:
          cache: false
    outs:
      - ../../data/libero/eval/focus.png
  calibrate:  # App. A: alpha swept on the calibration episodes 10-14, the highest mean success chosen
    foreach: ${rollout.suites}
    do:
      cmd: >-
        premover-data rollout ../../data/libero/heads/heads.safetensors --checkpoint ${cache.checkpoint}
        --out ../../data/libero/calibrate/${item} --suite ${item} --tasks ${rollout.tasks}
        --episodes ${calibrate.episodes} --protocol premover --alpha ${calibrate.alpha}
        --workers ${rollout.workers} --executor ${rollout.executor}
      deps:
        - ../../data/libero/heads/heads.safetensors
        - ../../data/libero/heads/config.json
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
        - calibrate
        - rollout
      outs:
        - ../../data/libero/calibrate/${item}:
            persist: true
  rollout:  # the paper's Table 1: 35 evaluation episodes per task, the same initial states for each protocol,
    # premover at its suite's calibrated alpha; a few episodes filmed
    foreach: ${rollout.suites}
    do:
      cmd: >-
        premover-data rollout ../../data/libero/heads/heads.safetensors --checkpoint ${cache.checkpoint}
        --out ../../data/libero/rollout/${item} --suite ${item} --tasks ${rollout.tasks} --episodes ${rollout.episodes}
        --protocol ${rollout.protocols} --calibration ../../data/libero/calibrate/${item}/calibration.json
        --videos ${rollout.videos} --workers ${rollout.workers} --executor ${rollout.executor}
      deps:
        - ../../data/libero/calibrate/${item}
        - ../../data/libero/heads/heads.safetensors
        - ../../data/libero/heads/config.json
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
        - ../../data/libero/rollout/${item}:
            persist: true
