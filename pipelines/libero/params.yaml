# The chain over the real LIBERO files: put the downloaded <task>_demo.hdf5 files under data/libero/<suite>/
# (manifests/libero.yaml says which; `premover-data verify manifests/libero.yaml` pins their sizes and sha256),
# and a pi05 checkpoint directory (e.g. a local copy of a LIBERO-finetuned pi05) at `cache.checkpoint`.
replay:
  resize: openpi  # as the checkpoint's prompt format: lerobot for a LeRobot-trained pi05
  splits: train,calibration,evaluation:3  # evaluation demos are rollout initial states; 3 per task for `evaluate`
  frame_stride: 4
  workers: 8
  executor: local  # or ray: set RAY_ADDRESS to the cluster's head
prefixes:
  instruction: policy
  seed: 0
cache:
  checkpoint: ../../data/checkpoints/pi05_libero
  layer: 12
  prompt_format: auto
  batch_size: 64
  executor: local
heads:  # the paper's recipe (Appendix A)
  epochs: 10
  batch_size: 64
  lr: 0.0001
  seed: 0
calibrate:  # Appendix A: alpha on the calibration episodes 10-14 of every task (the paper chose 0.2 over all of
  # LIBERO; here each suite chooses its own, from calibrate/<suite>/calibration.json)
  episodes: 10-14
  alpha: 0,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1
rollout:  # the paper's Table 1 (Section 4, Appendix A): tasks 0-9, evaluation episodes 15-49
  suites: [libero_spatial, libero_object, libero_goal, libero_10]
  tasks: 0-9
  episodes: 15-49
  protocols: full,naive,premover
  videos: 2  # episodes 15 and 16 of each task filmed under every protocol
  workers: 4  # each worker holds its own pi05 (about 7 GB in bf16); --executor ray: one GPU per episode
  executor: local
