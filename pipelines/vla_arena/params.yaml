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
