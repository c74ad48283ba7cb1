# libero: the same chain as the embedded default, over the demo files of manifests/libero.yaml that you hold
# (any subset: `verify` writes the manifest of those present, and replay reads that one).
# A DVC project of its own, so the repository root's DVC shows the embedded default only:
#   cd pipelines/libero && dvc repro          (paths here and in params.yaml are relative to this folder)
stages:
  verify:  # the files present under data.root, pinned (size, sha256): data/manifest.yaml; the tracked list stays
    cmd: premover-data verify ../../manifests/libero.yaml --root ${data.root} --out data/manifest.yaml
    deps:
      - ../../manifests/libero.yaml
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
  calibrate:  # App. A: alpha swept on the calibration episodes 10-14, the highest mean success chosen
    foreach: ${rollout.suites}  # suite -> its tasks and acting budget
    do:
      cmd: >-
        premover-data rollout data/heads/heads.safetensors --checkpoint ${cache.checkpoint} --suite ${key}
        --tasks ${item.tasks} --max-steps ${item.max_steps} --steps-per-token ${rollout.steps_per_token}
        --delivery ${rollout.delivery} --episodes ${calibrate.episodes} --protocol premover --alpha ${calibrate.alpha}
        --workers ${rollout.workers} --executor ${rollout.executor} --out data/calibrate/${key}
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
        - calibrate
        - rollout
      outs:
        - data/calibrate/${key}/data:
            persist: true
        - data/calibrate/${key}/meta:
            persist: true
        - data/calibrate/${key}/videos:
            persist: true
        - data/calibrate/${key}/table.md
        - data/calibrate/${key}/table.png
        - data/calibrate/${key}/split.png
        - data/calibrate/${key}/calibration.json
        - data/calibrate/${key}/calibration.png
      metrics:
        - data/calibrate/${key}/metrics.json:  # Table 1: success and wall-clock per protocol
            cache: false
      plots:
        - data/calibrate/${key}/plots/calibration.json:  # the calibration curve: success against alpha
            cache: false
            x: alpha
            y: success
  rollout:  # the paper's Table 1: 35 evaluation episodes per task, the same initial states for each protocol,
    # premover at its suite's calibrated alpha; a few episodes filmed
    foreach: ${rollout.suites}  # suite -> its tasks and acting budget
    do:
      cmd: >-
        premover-data rollout data/heads/heads.safetensors --checkpoint ${cache.checkpoint} --suite ${key}
        --tasks ${item.tasks} --max-steps ${item.max_steps} --steps-per-token ${rollout.steps_per_token}
        --delivery ${rollout.delivery} --episodes ${rollout.episodes} --protocol ${rollout.protocols}
        --calibration data/calibrate/${key}/calibration.json --videos ${rollout.videos} --workers ${rollout.workers}
        --executor ${rollout.executor} --out data/rollout/${key}
      deps:
        - data/heads/heads.safetensors
        - data/calibrate/${key}/calibration.json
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
  ablations:  # the first paper's Table 3 (component ablation): the gate alone and the injection alone, on Table 1's
    # episodes and alpha; `table3` joins them to Table 1's folders
    foreach: ${rollout.suites}  # suite -> its tasks and acting budget
    do:
      cmd: >-
        premover-data rollout data/heads/heads.safetensors --checkpoint ${cache.checkpoint} --suite ${key}
        --tasks ${item.tasks} --max-steps ${item.max_steps} --steps-per-token ${rollout.steps_per_token}
        --delivery ${rollout.delivery} --episodes ${rollout.episodes} --protocol ${ablations.protocols}
        --calibration data/calibrate/${key}/calibration.json --videos 0 --workers ${rollout.workers}
        --executor ${rollout.executor} --out data/ablations/${key}
      deps:
        - data/heads/heads.safetensors
        - data/calibrate/${key}/calibration.json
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
        - ablations
        - rollout
      outs:
        - data/ablations/${key}/data:
            persist: true
        - data/ablations/${key}/meta:
            persist: true
        - data/ablations/${key}/videos:
            persist: true
        - data/ablations/${key}/table.md
        - data/ablations/${key}/table.png
        - data/ablations/${key}/split.png
      metrics:
        - data/ablations/${key}/metrics.json:  # Table 1: success and wall-clock per protocol
            cache: false
  table2:  # the revision's Table 2 (arXiv 2605.12160, Section 4): typing and speaking, its four methods (its
    # Premover: the consensus protocol, region weighting at its alpha), three evaluation seeds, the episodes matched
    # by (seed, task, initial state); the speaking conditions read the speech stage's files
    matrix:
      suite: ${table2.suites}
      condition: ${table2.conditions}  # {name, delivery}: data/table2/<suite>/<name>
    cmd: >-
      premover-data rollout data/heads/heads.safetensors --checkpoint ${cache.checkpoint} --suite ${item.suite}
      --tasks ${table2.tasks} --max-steps ${table2.max_steps} --delivery ${item.condition.delivery}
      --clock ${table2.clock} --seeds ${table2.seeds} --episodes ${table2.episodes} --protocol ${table2.protocols}
      --weighting ${table2.weighting} --alpha ${table2.alpha} --videos 0 --workers ${rollout.workers}
      --executor ${rollout.executor} --out data/table2/${item.suite}/${item.condition.name}
    deps:
      - data/heads/heads.safetensors
      - data/speech/schedule.json
      - data/speech/hypotheses.json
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
      - rollout.workers
      - rollout.executor
    outs:
      - data/table2/${item.suite}/${item.condition.name}/data:
          persist: true
      - data/table2/${item.suite}/${item.condition.name}/meta:
          persist: true
      - data/table2/${item.suite}/${item.condition.name}/videos:
          persist: true
      - data/table2/${item.suite}/${item.condition.name}/table.md
      - data/table2/${item.suite}/${item.condition.name}/table.png
      - data/table2/${item.suite}/${item.condition.name}/split.png
    metrics:
      - data/table2/${item.suite}/${item.condition.name}/metrics.json:  # mean +/- the seeds' standard deviation of
        # success and wall-clock, and each seed's table
          cache: false
  sweep:  # the revision's rate sweep (Figure 6): Full-prompt and Premover under uniform text at 25..200 words a
    # minute on one suite, three seeds; `sweep-plot` joins them
    foreach: ${sweep.rates}
    do:
      cmd: >-
        premover-data rollout data/heads/heads.safetensors --checkpoint ${cache.checkpoint} --suite ${sweep.suite}
        --tasks ${sweep.tasks} --max-steps ${sweep.max_steps} --delivery ${sweep.delivery}:${item}
        --seeds ${sweep.seeds} --episodes ${rollout.episodes} --protocol ${sweep.protocols}
        --weighting ${table2.weighting} --alpha ${table2.alpha} --videos 0 --workers ${rollout.workers}
        --executor ${rollout.executor} --out data/sweep/runs/${item}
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
        - sweep
        - table2.weighting
        - table2.alpha
        - rollout.episodes
        - rollout.workers
        - rollout.executor
      outs:
        - data/sweep/runs/${item}/data:
            persist: true
        - data/sweep/runs/${item}/meta:
            persist: true
        - data/sweep/runs/${item}/videos:
            persist: true
        - data/sweep/runs/${item}/table.md
        - data/sweep/runs/${item}/table.png
        - data/sweep/runs/${item}/split.png
      metrics:
        - data/sweep/runs/${item}/metrics.json:  # mean +/- the seeds' standard deviation of success and wall-clock,
          # and each seed's table
            cache: false
  fixed:  # the revision's fixed-fraction baselines (its Table 5's layout, here under pi05): act once 0, 25, 50, 75 or
    # 100% of the instruction is heard, on table2's speaking episodes and seeds; `table5` joins them to table2's
    # speaking folders
    foreach: ${table2.suites}
    do:
      cmd: >-
        premover-data rollout data/heads/heads.safetensors --checkpoint ${cache.checkpoint} --suite ${item}
        --tasks ${table2.tasks} --max-steps ${table2.max_steps} --delivery ${fixed.delivery} --clock ${table2.clock}
        --seeds ${table2.seeds} --episodes ${table2.episodes} --protocol ${fixed.protocols} --videos 0
        --workers ${rollout.workers} --executor ${rollout.executor} --out data/fixed/${item}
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
        - fixed
        - table2
        - rollout.workers
        - rollout.executor
      outs:
        - data/fixed/${item}/data:
            persist: true
        - data/fixed/${item}/meta:
            persist: true
        - data/fixed/${item}/videos:
            persist: true
        - data/fixed/${item}/table.md
        - data/fixed/${item}/table.png
        - data/fixed/${item}/split.png
      metrics:
        - data/fixed/${item}/metrics.json:  # mean +/- the seeds' standard deviation of success and wall-clock, and
          # each seed's table
            cache: false
  tables:  # the revision's Table 2 (LIBERO the mean over its suites, per condition), the Wall per suite and Figure
    # 1's waiting share, from table2's folders, beside the paper's numbers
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
  table3:  # the first paper's Table 3: Table 1's protocols and the ablations, mean success over the suites
    cmd: premover-data show tables data/rollout data/ablations --title "Table 3" --out data/table3
    deps:
      - data/rollout
      - data/ablations
      - ../../premover_data/__init__.py
      - ../../premover_data/errors.py
      - ../../premover_data/io.py
      - ../../premover_data/numerics.py
      - ../../premover_data/tables.py
    outs:
      - data/table3/tables.md
      - data/table3/tables.png
      - data/table3/tables.json:
          cache: false
  table5:  # the revision's Table 5 layout: the fixed fractions beside table2's methods, speaking
    cmd: premover-data show tables data/table2 data/fixed --title "Table 5" --condition speaking --out data/table5
    deps:
      - data/table2
      - data/fixed
      - ../../premover_data/__init__.py
      - ../../premover_data/errors.py
      - ../../premover_data/io.py
      - ../../premover_data/numerics.py
      - ../../premover_data/tables.py
    outs:
      - data/table5/tables.md
      - data/table5/tables.png
      - data/table5/tables.json:
          cache: false
  sweep-plot:  # Figure 6: success and wall-clock against words a minute, a line per method
    cmd: premover-data show rates data/sweep/runs --out data/sweep
    deps:
      - data/sweep/runs
      - ../../premover_data/__init__.py
      - ../../premover_data/artifacts
      - ../../premover_data/errors.py
      - ../../premover_data/io.py
      - ../../premover_data/numerics.py
      - ../../premover_data/paper.py
      - ../../premover_data/parameters.py
      - ../../premover_data/paths.py
      - ../../premover_data/recipes.py
      - ../../premover_data/schema.py
      - ../../premover_data/show.py
      - ../../premover_data/stages/outputs.py
    outs:
      - data/sweep/rates.png
      - data/sweep/rates.json:
          cache: false
  speech:  # LIBERO's 130 instructions spoken at 150 WPM and recognised as a stream (faster-whisper, as the
    # revision's: params.yaml); schedule.json is their recognised word times, for `--delivery
    # schedule:data/speech/schedule.json`, hypotheses.json every hypothesis as it was made, for `--delivery
    # hypotheses:data/speech/hypotheses.json` (table2's conditions)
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
plots:
  - data/sweep/rates.json:
      x: wpm
      y: [full_success, consensus_success]
      title: "Rate sweep: success against words a minute"
  - rate sweep wall-clock:
      x: wpm
      y:
        data/sweep/rates.json: [full_wall_s, consensus_wall_s]
      title: "Rate sweep: mean wall-clock (s) against words a minute"
