# Parameters of the embedded default pipeline (dvc.yaml). `dvc repro` re-runs a stage when its parameters change.
demos:
  workers: 2
replay:
  workers: 2
prefixes: {}  # every parameter at its default: premover-data prefixes --help
backbone: {}  # seed 0
cache:
  workers: 2  # torch runs one thread per worker (--threads): two workers use both cores
heads:
  lr: 0.001
rollout:  # the closed loop, acted by a scripted pick and place (pi05's tiny random policy never succeeds): one task,
  # two episodes, four protocols at the paper's 12 steps per token, so the table shows the trade-off
  episodes: "15,16"
  protocols: full,naive,noun,premover
  policy: scripted  # rollout/scripted.py; the tiny pi05 and the heads still time premover's start. pi05: it acts
  max_steps: 160
  videos: 1  # episode 15 filmed under each protocol
  workers: 2
