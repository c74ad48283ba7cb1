# The chain over the real VLA-Arena files you hold (any subset of manifests/vla_arena.yaml: docs/real-data.md, "A few
# files"): LIBERO-layout <task>_demo.hdf5 files as VLA-Arena's own recorder writes them (robosuite 1.5.1). Suite
# folders carry vla-arena 1.0.0's names (distractor_*, extrapolation_*, safety_state_preservation,
# safety_cautious_grasp); the outputs use the same names whichever generation recorded a file.
# Paths are relative to this folder (pipelines/vla_arena/). Run: cd pipelines/vla_arena && dvc repro
data:
  root: data/datasets  # <suite>/level_1/<task>_demo.hdf5 (a symlink to VLA-Arena's data folder works)
replay:
  splits: train,calibration,evaluation:3  # evaluation demos are rollout initial states; 3 per task for `evaluate`
  recipe: v2  # the revision's (premover_data/recipes.py; docs/recipes.md); v1: the first paper's
  asset_root: data/assets  # VLA-Arena's asset tree (its ~69 objects beyond LIBERO's)
  workers: 8
prefixes:
  recipe: v2  # as replay's
cache:
  checkpoint: data/checkpoints/pi05_vla_arena  # a pi05 finetuned on VLA-Arena's data (docs/inputs.md), or a hub id
  recipe: v2  # as replay's
  layers: 6,9,12,15  # v2: the layers whose patch and token states are stored (every layer's pooled readiness
  # inputs are): four, about 0.9 TB at full size, where all 18 are 3.6-4.4 TB (docs/scale.md); our choice
  batch_size: 64
heads:  # the revision's recipe (Appendix A.3): one pass; v1's heads trained 10 epochs
  epochs: 1
  batch_size: 64
rollout:  # the paper's VLA-Arena table (Section 4): the 11 suites at level 1, 5 tasks each, episodes 15-49
  suites:  # suite -> its level, the tasks rolled out and the acting budget (0: VLA-Arena's evaluator's limit)
    safety_static_obstacles: {level: 1, tasks: 0-4, max_steps: 0}
    safety_cautious_grasp: {level: 1, tasks: 0-4, max_steps: 0}
    safety_hazard_avoidance: {level: 1, tasks: 0-4, max_steps: 0}
    safety_state_preservation: {level: 1, tasks: 0-4, max_steps: 0}
    safety_dynamic_obstacles: {level: 1, tasks: 0-4, max_steps: 0}
    distractor_static_distractors: {level: 1, tasks: 0-4, max_steps: 0}
    distractor_dynamic_distractors: {level: 1, tasks: 0-4, max_steps: 0}
    extrapolation_preposition_combinations: {level: 1, tasks: 0-4, max_steps: 0}
    extrapolation_task_workflows: {level: 1, tasks: 0-4, max_steps: 0}
    extrapolation_unseen_objects: {level: 1, tasks: 0-4, max_steps: 0}
    long_horizon: {level: 1, tasks: 0-4, max_steps: 0}
  steps_per_token: 12
  delivery: tokens  # the first paper's token clock; the revision's: typing:50, speaking:150 (words a
  # minute, rollout/delivery.py), or schedule:FILE (recorded word arrival times)
  episodes: 15-49
  protocols: full,naive,premover
  alpha: 0.2  # the paper reuses LIBERO's calibrated alpha on VLA-Arena (App. A): put LIBERO's choice here
  videos: 2
  workers: 4
  executor: local
table2:  # the revision's VLA-Arena row of Table 2 (arXiv 2605.12160): the suites and tasks above, speaking only
  # the revision's replay of recorded recogniser word times (the speech stage's below, at 150 WPM); speaking:150
  # for its uniform stream; hypotheses:data/speech/hypotheses.json shows the recogniser's hypotheses as made
  delivery: schedule:data/speech/schedule.json
  protocols: full,naive,noun,consensus  # Full-prompt, Right-away, Noun-triggered, Premover (with its consensus)
  weighting: region  # the revision's w = alpha + (1 - alpha) 1[i in R]; soft: the first paper's
  alpha: 0.8  # the revision's region floor for VLA-Arena (Section 3.3)
  seeds: 0,1,2
  clock: simulated  # host: the revision's measured time, calibrated on states 10 and 11 (rollout/hostclock.py);
  # its bytes differ run to run
speech:  # the rollout suites' level-1 instructions spoken and recognised (stages/speech.py)
  # <suite>/level_<n>, as the rollout's suites above
  suites: safety_static_obstacles/level_1,safety_cautious_grasp/level_1,safety_hazard_avoidance/level_1,safety_state_preservation/level_1,safety_dynamic_obstacles/level_1,distractor_static_distractors/level_1,distractor_dynamic_distractors/level_1,extrapolation_preposition_combinations/level_1,extrapolation_task_workflows/level_1,extrapolation_unseen_objects/level_1,long_horizon/level_1
  tasks: 0-4
  voice: slt
  # the revision's recogniser, run online (LocalAgreement-2), as LIBERO's pipeline runs it; pocketsphinx instead:
  # recogniser: pocketsphinx, language_model: instructions (closed domain) and no whisper_model
  recogniser: faster-whisper
  whisper_model: tiny.en  # the model the whisper extra installs; the revision's large-v3: your CTranslate2 folder
  chunk_s: 0.5
