# Parameters of the embedded default pipeline (dvc.yaml). `dvc repro` re-runs a stage when its parameters change.
demos:
  suites: libero_spatial,libero_object,libero_goal,libero_10
  tasks: "0"
  demos_per_task: 5
  steps: 60
  seed: 0
  workers: 2
