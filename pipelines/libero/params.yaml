# The chain over the real LIBERO files you hold (any subset of manifests/libero.yaml: docs/real-data.md, "A few files").
# Paths are relative to this folder (pipelines/libero/). Run: cd pipelines/libero && dvc repro
data:
  root: data/datasets  # LIBERO's download folder: <suite>/<task>_demo.hdf5 (a symlink to it works)
replay:
  splits: train,calibration,evaluation:3  # evaluation demos are rollout initial states; 3 per task for `evaluate`
  recipe: v2  # the revision's (premover_data/recipes.py; docs/recipes.md); v1: the first paper's
  workers: 8
prefixes:
  recipe: v2  # as replay's
cache:
  checkpoint: data/checkpoints/pi05_libero  # a LIBERO-finetuned pi05 folder (docs/inputs.md), or a hub id
  recipe: v2  # as replay's
  layers: 6,9,12,15  # v2: the layers whose patch and token states are stored (every layer's pooled readiness
  # inputs are): four, about 0.9 TB at full size, where all 18 are 3.6-4.4 TB (docs/scale.md); our choice
  batch_size: 64
heads:  # the revision's recipe (Appendix A.3): one pass; v1's heads trained 10 epochs
  epochs: 1
  batch_size: 64
calibrate:  # Appendix A: alpha on the calibration episodes 10-14 of every task (the paper chose 0.2 over all of
  # LIBERO; here each suite chooses its own, from calibrate/<suite>/calibration.json)
  episodes: 10-14
  alpha: 0,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1
rollout:  # the paper's Table 1 (Section 4, Appendix A): tasks 0-9, evaluation episodes 15-49
  suites:  # suite -> the tasks rolled out and the acting budget (0: openpi's limit for the suite); remove a suite
    # to skip it, narrow `tasks` to try a few first
    libero_spatial: {tasks: 0-9, max_steps: 0}
    libero_object: {tasks: 0-9, max_steps: 0}
    libero_goal: {tasks: 0-9, max_steps: 0}
    libero_10: {tasks: 0-9, max_steps: 0}
  steps_per_token: 12  # the paper's streaming clock; 0: the whole prompt from step 0
  delivery: tokens  # the first paper's token clock; the revision's: typing:50, speaking:150 (words a
  # minute, rollout/delivery.py), or schedule:FILE (recorded word arrival times)
  episodes: 15-49
  protocols: full,naive,premover
  videos: 2  # episodes 15 and 16 of each task filmed under every protocol
  workers: 4  # each worker holds its own pi05 (about 7 GB in bf16); --executor ray: one GPU per actor
  executor: local
ablations:  # the first paper's Table 3 (component ablation) on Table 1's episodes and calibrated alpha
  protocols: gate,inject  # the readiness gate alone, the injection alone (Table 1 has full, naive and premover)
table2:  # the revision's Table 2 (arXiv 2605.12160): both deliveries, four methods, three seeds x 35 episodes per task
  suites: [libero_spatial, libero_object, libero_goal, libero_10]
  conditions:
    - {name: typing, delivery: "typing:50"}  # Dhakal et al.'s participant median
    # the revision's replay of recorded recogniser word times (the speech stage's, at 150 WPM: Fair-Speech's
    # active-speech median); speaking:150 for its uniform stream instead
    - {name: speaking, delivery: "schedule:data/speech/schedule.json"}
    # beyond the paper: each check shows the recogniser's hypothesis then, revisions included
    - {name: hypotheses, delivery: "hypotheses:data/speech/hypotheses.json"}
  tasks: 0-9
  max_steps: 0  # openpi's limit for each suite
  episodes: 15-49
  protocols: full,naive,noun,consensus  # Full-prompt, Right-away, Noun-triggered, Premover (with its consensus)
  weighting: region  # the revision's w = alpha + (1 - alpha) 1[i in R]; soft: the first paper's
  alpha: 0.4  # the revision's region floor for LIBERO (Section 3.3)
  seeds: 0,1,2
  clock: simulated  # host: the revision's measured time, calibrated on states 10 and 11 (rollout/hostclock.py);
  # its bytes differ run to run
fixed:  # the revision's fixed-fraction baselines (its Table 5 is GR00T's; here pi05's), on table2's suites, tasks,
  # episodes and seeds
  delivery: "schedule:data/speech/schedule.json"  # table2's speaking condition: table5 joins the two
  protocols: fixed:0,fixed:25,fixed:50,fixed:75,fixed:100
sweep:  # the revision's rate sweep (Figure 6): uniform text at each rate, Full-prompt and Premover, three seeds
  suite: libero_spatial
  tasks: 0-9
  max_steps: 0  # openpi's limit for the suite
  delivery: typing  # typing:<rate> for each rate below
  rates: [25, 50, 75, 100, 125, 150, 175, 200]
  protocols: full,consensus  # Full-prompt and Premover, at table2's weighting and alpha
  seeds: 0,1,2
speech:  # every LIBERO instruction spoken and recognised (stages/speech.py)
  voice: slt
  # the revision's recogniser, run online (the audio so far re-transcribed every chunk_s, LocalAgreement-2); its
  # word times are table2's speaking condition. Word error rate 0.07 over libero_spatial with tiny.en
  # (docs/speech.md). pocketsphinx instead: recogniser: pocketsphinx, language_model: instructions (0.01, closed
  # domain: the benchmarks' own sentences only) and no whisper_model
  recogniser: faster-whisper
  whisper_model: tiny.en  # the model the whisper extra installs; the revision's large-v3: your CTranslate2 folder
  chunk_s: 0.5
