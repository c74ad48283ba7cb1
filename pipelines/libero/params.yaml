# The chain over the real LIBERO files: put the downloaded <task>_demo.hdf5 files under data/libero/<suite>/
# (manifests/libero.yaml says which; `premover-data verify manifests/libero.yaml` pins their sizes and sha256),
# and a pi05 checkpoint directory (e.g. a local copy of a LIBERO-finetuned pi05) at `cache.checkpoint`.
replay:
  frame_stride: 4
  workers: 8
  executor: local  # or ray: set RAY_ADDRESS to the cluster's head
prefixes:
  instruction: policy
  seed: 0
cache:
  checkpoint: ../../data/checkpoints/pi05_libero
  layer: 12
  prompt_format: openpi
  batch_size: 64
  executor: local
heads:  # the paper's recipe (Appendix A)
  epochs: 10
  batch_size: 64
  lr: 0.0001
  seed: 0
