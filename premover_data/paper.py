"""The method's numbers, as the paper (v1, the default) gives them: the heads' thresholds and K, the injection floor,
the streaming clock. The data contract's numbers (patch grid, views, tensor keys) are in schema.py."""

# Heads and their evaluation.
FOCUS_THRESHOLD = 0.5  # a patch is in the focus map when p >= this (IoU against the target mask)
FIGURE_THRESHOLD = 0.8  # the qualitative figure's highlighted patches, as the paper's figure
TOP_K = 10  # K of readiness's top-K mean and of precision at K
PAPER_ALPHA = 0.2  # the injection floor the paper calibrated on LIBERO (App. A)

# The streaming clock (paper Appendix D): one tokenizer token every 12 simulator steps, the policy at ~13 Hz.
STEPS_PER_TOKEN = 12
POLICY_HZ = 13.0

# The revision (arXiv 2605.12160, Appendix A: recipes.py's v2).
V2_POSITIVE_COVERAGE = 0.02  # a patch is in an instance's region when its coverage exceeds this (A.2)
V2_FRAMES_AFTER_GRASP = 3  # the target's region lasts through the first gripper close and this many frames after
V2_FRAMES_PER_DEMO = 16  # sampled frames per demonstration, at most (A.1)
V2_PREFIXES_PER_FRAME = 8  # prefixes per frame, at most: the complete one, the last not-ready, the first ready (A.1)
# The region-contrastive loss's weight of a negative region by the prefix's status of its object (A.2).
V2_NEGATIVE_WEIGHTS = {"excluded": 4.0, "unnamed": 2.0, "named": 1.0}
# The revision's heads (Sections 3.1-3.2, A.1, A.3): heads/mixed.py.
V2_READY_HIDDEN = 256  # the readiness MLP's hidden width
V2_TAU_INIT = 0.1  # the learned threshold's start
V2_READY_FRACTION_CLIP = 0.05  # the ready fraction rho of the class weights is clipped to [this, 1 - this] (ours)
V2_FOCUS_GAP_TOP = 16  # Figure 5's focus gap: the mean of the top-16 patches minus the mean of the rest
V2_START_UPDATES = 2  # execution starts at this many consecutive ready updates with distinct word counts
