# Parameters of the embedded default pipeline (dvc.yaml). `dvc repro` re-runs a stage when its parameters change.
demos:
  suites: libero_spatial,libero_object,libero_goal,libero_10
  tasks: "0"
  demos_per_task: 5
  steps: 60
  seed: 0
  workers: 2
replay:
  frame_stride: 4
  render_size: 256
  image_size: 224
  mask_threshold: 0.25
  orientation: policy
  resize: openpi
  demos_per_shard: 5
  fidelity_frames: 3
  recipe: v1  # the first paper's; v2: the revision's (premover_data/recipes.py says what it changes)
  workers: 2
prefixes:
  instruction: policy
  seed: 0
  readiness: identified  # the label turns where the target is singled out of its look-alikes; named: the paper's
  # literal rule (where its category is named)
  recipe: v1  # as replay's
backbone:
  seed: 0
cache:
  layer: 12
  prompt_format: auto
  batch_size: 16
  workers: 2  # torch runs one thread per worker (--threads): two workers use both cores
heads:
  epochs: 5
  batch_size: 32
  lr: 0.001
  seed: 0
rollout:  # the closed loop, acted by a scripted pick and place (pi05's tiny random policy never succeeds): one task,
  # two episodes, four protocols at the paper's 12 steps per token, so the table shows the trade-off
  suite: libero_spatial
  tasks: "0"
  episodes: "15,16"
  protocols: full,naive,noun,premover
  policy: scripted  # rollout/scripted.py; the tiny pi05 and the heads still time premover's start. pi05: it acts
  alpha: 0.2
  steps_per_token: 12
  delivery: tokens  # the first paper's token clock; typing:50, speaking:150 or schedule:FILE: the revision's
  max_steps: 160
  seed: 0
  videos: 1  # episode 15 filmed under each protocol
  workers: 2
