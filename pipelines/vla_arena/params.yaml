# The chain over the real VLA-Arena files: put the LIBERO-layout <task>_demo.hdf5 files under
# data/vla_arena/<suite>/level_1/ (manifests/vla_arena.yaml; `premover-data verify manifests/vla_arena.yaml`),
# and a pi05 checkpoint directory (e.g. a local copy of a LIBERO-finetuned pi05) at `cache.checkpoint`. Suite
# folders carry vla-arena 1.0.0's names (distractor_*, extrapolation_*, safety_state_preservation,
# safety_cautious_grasp); the outputs use the same names whichever generation recorded a file.
replay:
  resize: openpi  # as the checkpoint's prompt format: lerobot for a LeRobot-trained pi05
  splits: train,calibration,evaluation:3  # evaluation demos are rollout initial states; 3 per task for `evaluate`
  frame_stride: 4
  asset_root: ../../data/vla_arena/assets  # VLA-Arena's asset tree (its ~69 objects beyond LIBERO's)
  workers: 8
  executor: local  # or ray: set RAY_ADDRESS to the cluster's head
prefixes:
  instruction: policy
  seed: 0
cache:
  checkpoint: ../../data/checkpoints/pi05_vla_arena
  layer: 12
  prompt_format: auto
  batch_size: 64
  executor: local
heads:  # the paper's recipe (Appendix A)
  epochs: 10
  batch_size: 64
  lr: 0.0001
  seed: 0
rollout:  # the paper's VLA-Arena table (Section 4): the 11 level-1 suites, 5 tasks each, episodes 15-49
  suites: [safety_static_obstacles, safety_cautious_grasp, safety_hazard_avoidance, safety_state_preservation,
           safety_dynamic_obstacles, distractor_static_distractors, distractor_dynamic_distractors,
           extrapolation_preposition_combinations, extrapolation_task_workflows, extrapolation_unseen_objects,
           long_horizon]
  tasks: 0-4
  episodes: 15-49
  protocols: full,naive,premover
  alpha: 0.2  # the paper reuses LIBERO's calibrated alpha on VLA-Arena (App. A): put LIBERO's choice here
  videos: 2
  workers: 4
  executor: local
