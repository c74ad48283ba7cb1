# vla_arena: the same chain as the embedded default, over the demo files of manifests/vla_arena.yaml that you hold
# (any subset: `verify` writes the manifest of those present, and replay reads that one).
# A DVC project of its own, so the repository root's DVC shows the embedded default only:
#   cd pipelines/vla_arena && dvc repro          (paths here and in params.yaml are relative to this folder)
stages:
  verify:  # the files present under data.root, pinned (size, sha256): data/manifest.yaml; the tracked list stays
    cmd: premover-data verify ../../manifests/vla_arena.yaml --root ${data.root} --out data/manifest.yaml
    deps:
      - ../../manifests/vla_arena.yaml
      - ${data.root}
      - ../../premover_data/__init__.py
      - ../../premover_data/benchmarks.py
      - ../../premover_data/errors.py
      - ../../premover_data/executors
      - ../../premover_data/io.py
      - ../../premover_data/manifest.py
      - ../../premover_data/numerics.py
      - ../../premover_data/paths.py
      - ../../premover_data/sim
      - ../../premover_data/sources
      - ../../premover_data/stages/outputs.py
      - ../../premover_data/stages/verify.py
    params:
      - data
    outs:
      - data/manifest.yaml:
          cache: false
  replay:
    cmd: premover-data replay --params params.yaml:replay --manifest data/manifest.yaml --out data/frames
    deps:
      - data/manifest.yaml
      - ../../premover_data/__init__.py
      - ../../premover_data/artifacts
      - ../../premover_data/benchmarks.py
      - ../../premover_data/errors.py
      - ../../premover_data/executors
      - ../../premover_data/io.py
      - ../../premover_data/language
      - ../../premover_data/manifest.py
      - ../../premover_data/numerics.py
      - ../../premover_data/paper.py
      - ../../premover_data/parameters.py
      - ../../premover_data/paths.py
      - ../../premover_data/recipes.py
      - ../../premover_data/schema.py
      - ../../premover_data/sim
      - ../../premover_data/sources
      - ../../premover_data/stages/base.py
      - ../../premover_data/stages/outputs.py
      - ../../premover_data/stages/replay.py
      - ../../premover_data/transforms
    params:
      - replay
    outs:
      - data/frames:
          persist: true
          cache: false
  prefixes:
    cmd: premover-data prefixes data/frames --params params.yaml:prefixes --out data/prefixes
    deps:
      - data/frames
      - ../../premover_data/__init__.py
      - ../../premover_data/artifacts
      - ../../premover_data/errors.py
      - ../../premover_data/executors
      - ../../premover_data/io.py
      - ../../premover_data/language
      - ../../premover_data/numerics.py
      - ../../premover_data/paper.py
      - ../../premover_data/parameters.py
      - ../../premover_data/paths.py
      - ../../premover_data/recipes.py
      - ../../premover_data/schema.py
      - ../../premover_data/stages/base.py
      - ../../premover_data/stages/outputs.py
      - ../../premover_data/stages/prefixes.py
    params:
      - prefixes
    outs:
      - data/prefixes:
          persist: true
  cache-hidden:
    cmd: premover-data cache-hidden data/frames data/prefixes --params params.yaml:cache --out data/hidden
    deps:
      - data/frames
      - data/prefixes
      - ../../premover_data/__init__.py
      - ../../premover_data/artifacts
      - ../../premover_data/backbones
      - ../../premover_data/benchmarks.py
      - ../../premover_data/errors.py
      - ../../premover_data/executors
      - ../../premover_data/io.py
      - ../../premover_data/manifest.py
      - ../../premover_data/numerics.py
      - ../../premover_data/paper.py
      - ../../premover_data/parameters.py
      - ../../premover_data/paths.py
      - ../../premover_data/recipes.py
      - ../../premover_data/schema.py
      - ../../premover_data/sim
      - ../../premover_data/sources
      - ../../premover_data/stages/base.py
      - ../../premover_data/stages/cache_hidden.py
      - ../../premover_data/stages/outputs.py
      - ../../premover_data/transforms
    params:
      - cache
    outs:
      - data/hidden:
          persist: true
          cache: false
  train-heads:
    cmd: >-
      premover-data train-heads data/hidden data/frames --params params.yaml:heads --prefixes data/prefixes
      --out data/heads
    deps:
      - data/hidden
      - data/frames
      - data/prefixes
      - ../../premover_data/__init__.py
      - ../../premover_data/artifacts
      - ../../premover_data/benchmarks.py
      - ../../premover_data/code_deps.py
      - ../../premover_data/errors.py
      - ../../premover_data/executors
      - ../../premover_data/heads
      - ../../premover_data/io.py
      - ../../premover_data/manifest.py
      - ../../premover_data/numerics.py
      - ../../premover_data/paper.py
      - ../../premover_data/parameters.py
      - ../../premover_data/paths.py
      - ../../premover_data/recipes.py
      - ../../premover_data/schema.py
      - ../../premover_data/sim
      - ../../premover_data/sources
      - ../../premover_data/stages/base.py
      - ../../premover_data/stages/outputs.py
      - ../../premover_data/stages/train_heads.py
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
      - ../../premover_data/__init__.py
      - ../../premover_data/artifacts
      - ../../premover_data/benchmarks.py
      - ../../premover_data/errors.py
      - ../../premover_data/executors
      - ../../premover_data/heads
      - ../../premover_data/io.py
      - ../../premover_data/manifest.py
      - ../../premover_data/numerics.py
      - ../../premover_data/paper.py
      - ../../premover_data/parameters.py
      - ../../premover_data/paths.py
      - ../../premover_data/recipes.py
      - ../../premover_data/schema.py
      - ../../premover_data/show.py
      - ../../premover_data/sim
      - ../../premover_data/sources
      - ../../premover_data/stages/base.py
      - ../../premover_data/stages/evaluate.py
      - ../../premover_data/stages/outputs.py
    outs:
      - data/eval/focus.png
      - data/eval/plots/cutoff.png  # recipe v2's heads only (the revision's Figure 5): drop both for v1's
    metrics:
      - data/eval/metrics.json:
          cache: false
    plots:
      - data/eval/cutoff.json:
          cache: false
          x: position
          y: readiness
  rollout:  # the paper's VLA-Arena table: level 1, 5 tasks per suite, evaluation episodes 15-49, three protocols, in
    # VLA-Arena's own simulator (.venv-arena: link the asset tree into it with
    # VLA_ARENA_ASSETS=pipelines/vla_arena/data/assets bash scripts/setup-vla-arena.sh, from the repository root)
    foreach: ${rollout.suites}  # suite -> its tasks and acting budget
    do:
      cmd: >-
        premover-data rollout data/heads/heads.safetensors --checkpoint ${cache.checkpoint}
        --suite ${key}/level_${item.level} --tasks ${item.tasks} --max-steps ${item.max_steps}
        --steps-per-token ${rollout.steps_per_token} --delivery ${rollout.delivery} --episodes ${rollout.episodes}
        --protocol ${rollout.protocols} --alpha ${rollout.alpha} --videos ${rollout.videos}
        --workers ${rollout.workers} --executor ${rollout.executor} --out data/rollout/${key}
      deps:
        - data/heads/heads.safetensors
        - data/heads/config.json
        - ../../premover_data/__init__.py
        - ../../premover_data/artifacts
        - ../../premover_data/backbones
        - ../../premover_data/benchmarks.py
        - ../../premover_data/errors.py
        - ../../premover_data/executors
        - ../../premover_data/heads
        - ../../premover_data/io.py
        - ../../premover_data/language
        - ../../premover_data/numerics.py
        - ../../premover_data/paper.py
        - ../../premover_data/parameters.py
        - ../../premover_data/paths.py
        - ../../premover_data/recipes.py
        - ../../premover_data/rollout
        - ../../premover_data/schema.py
        - ../../premover_data/sim
        - ../../premover_data/sources
        - ../../premover_data/stages/base.py
        - ../../premover_data/stages/outputs.py
        - ../../premover_data/stages/rollout.py
        - ../../premover_data/transforms
      params:
        - rollout
      outs:
        - data/rollout/${key}/data:
            persist: true
        - data/rollout/${key}/meta:
            persist: true
        - data/rollout/${key}/videos:
            persist: true
        - data/rollout/${key}/table.md
        - data/rollout/${key}/table.png
        - data/rollout/${key}/split.png
      metrics:
        - data/rollout/${key}/metrics.json:  # Table 1: success and wall-clock per protocol
            cache: false
  table2:  # the revision's VLA-Arena row of Table 2 (arXiv 2605.12160, Section 4): speaking, its four methods (its
    # Premover: the consensus protocol, region weighting at its alpha), three evaluation seeds, the episodes matched
    # by (seed, task, episode); the speaking condition reads the speech stage's schedule
    foreach: ${rollout.suites}
    do:
      cmd: >-
        premover-data rollout data/heads/heads.safetensors --checkpoint ${cache.checkpoint}
        --suite ${key}/level_${item.level} --tasks ${item.tasks} --max-steps ${item.max_steps}
        --delivery ${table2.delivery} --clock ${table2.clock} --seeds ${table2.seeds} --episodes ${rollout.episodes}
        --protocol ${table2.protocols} --weighting ${table2.weighting} --alpha ${table2.alpha} --videos 0
        --workers ${rollout.workers} --executor ${rollout.executor} --out data/table2/${key}
      deps:
        - data/heads/heads.safetensors
        - data/speech/schedule.json
        - data/heads/config.json
        - ../../premover_data/__init__.py
        - ../../premover_data/artifacts
        - ../../premover_data/backbones
        - ../../premover_data/benchmarks.py
        - ../../premover_data/errors.py
        - ../../premover_data/executors
        - ../../premover_data/heads
        - ../../premover_data/io.py
        - ../../premover_data/language
        - ../../premover_data/numerics.py
        - ../../premover_data/paper.py
        - ../../premover_data/parameters.py
        - ../../premover_data/paths.py
        - ../../premover_data/recipes.py
        - ../../premover_data/rollout
        - ../../premover_data/schema.py
        - ../../premover_data/sim
        - ../../premover_data/sources
        - ../../premover_data/stages/base.py
        - ../../premover_data/stages/outputs.py
        - ../../premover_data/stages/rollout.py
        - ../../premover_data/transforms
      params:
        - table2
        - rollout.episodes
        - rollout.workers
        - rollout.executor
      outs:
        - data/table2/${key}/data:
            persist: true
        - data/table2/${key}/meta:
            persist: true
        - data/table2/${key}/videos:
            persist: true
        - data/table2/${key}/table.md
        - data/table2/${key}/table.png
        - data/table2/${key}/split.png
      metrics:
        - data/table2/${key}/metrics.json:  # mean +/- the seeds' standard deviation of success and wall-clock, and
          # each seed's table
            cache: false
  tables:  # the revision's VLA-Arena row of Table 2, from table2's folders, beside the paper's numbers
    cmd: premover-data show tables data/table2 --out data/tables
    deps:
      - data/table2
      - ../../premover_data/__init__.py
      - ../../premover_data/errors.py
      - ../../premover_data/io.py
      - ../../premover_data/numerics.py
      - ../../premover_data/tables.py
    outs:
      - data/tables/tables.md
      - data/tables/tables.png
      - data/tables/tables.json:
          cache: false
  speech:  # the rollout suites' level-1 instructions spoken at 150 WPM and recognised as a stream (faster-whisper, as
    # the revision's: params.yaml); schedule.json is their recognised word times, for `--delivery
    # schedule:data/speech/schedule.json` (table2's), hypotheses.json every hypothesis as it was made, for `--delivery
    # hypotheses:data/speech/hypotheses.json`
    cmd: premover-data speech --params params.yaml:speech --out data/speech
    deps:
      - ../../premover_data/__init__.py
      - ../../premover_data/artifacts
      - ../../premover_data/backbones
      - ../../premover_data/benchmarks.py
      - ../../premover_data/errors.py
      - ../../premover_data/executors
      - ../../premover_data/io.py
      - ../../premover_data/language
      - ../../premover_data/numerics.py
      - ../../premover_data/paper.py
      - ../../premover_data/parameters.py
      - ../../premover_data/paths.py
      - ../../premover_data/recipes.py
      - ../../premover_data/rollout
      - ../../premover_data/schema.py
      - ../../premover_data/sim
      - ../../premover_data/sources
      - ../../premover_data/speech
      - ../../premover_data/stages/base.py
      - ../../premover_data/stages/outputs.py
      - ../../premover_data/stages/speech.py
      - ../../premover_data/transforms
    params:
      - speech
    outs:
      - data/speech/data
      - data/speech/schedule.json:
          cache: false
      - data/speech/hypotheses.json:
          cache: false
    metrics:
      - data/speech/meta/report.json:
          cache: false
