# The embedded default: synthesized demos in real LIBERO scenes -> ... (later stages are wired in as they land).
# Outputs are whole folders (DVC slows down with many tracked files); stages are resumable, so outputs persist.
stages:
  demos:
    cmd: >-
      premover-data demos --out data/demos --suites ${demos.suites} --tasks ${demos.tasks}
      --demos-per-task ${demos.demos_per_task} --steps ${demos.steps} --seed ${demos.seed} --workers ${demos.workers}
    deps:
      - premover_data/stages/demos.py
    params:
      - demos
    outs:
      - data/demos:
          persist: true
