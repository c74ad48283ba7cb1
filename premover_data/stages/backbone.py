"""`backbone`: the embedded default's backbone, a seeded tiny random-init pi05 checkpoint (backbones/tiny.py), with
openpi's action and state statistics computed from the demos, as a checkpoint converted from openpi carries its
training data's; or (`Backbone.groot`) a tiny random-init GR00T-N1.7 (backbones/groot.py) with its statistics.json
computed from them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from premover_data.backbones.options import Backbone
from premover_data.errors import ConfigError
from premover_data.sources.libero import proprio_and_actions
from premover_data.stages.outputs import BACKBONE, check_out


def make_backbone(out: Path, seed: int = 0, demos: Path | None = None, force: bool = False,
                  backbone: Backbone = Backbone.pi05) -> Path:
    """The checkpoint directory `out` (pi05's or GR00T's); with `demos` (a folder of LIBERO-layout demo files) its
    statistics from them."""
    check_out(out, BACKBONE, [demos] if demos is not None else [], force)
    states = actions = None
    if demos is not None:
        files = sorted(Path(demos).rglob("*.hdf5"))
        if not files:
            raise ConfigError(f"--demos {demos}: no .hdf5 demo files to compute the action statistics from")
        pairs = [proprio_and_actions(f) for f in files]
        states, actions = np.concatenate([s for s, _ in pairs]), np.concatenate([a for _, a in pairs])
    if Backbone(backbone) == Backbone.groot:
        from premover_data.backbones.groot import make_tiny_groot, require_extra, statistics

        require_extra(out)
        return make_tiny_groot(Path(out), seed=seed, stats=statistics(states, actions, seed=seed))
    from premover_data.backbones.actions import norm_stats_from
    from premover_data.backbones.tiny import make_tiny_checkpoint

    stats = None if states is None else norm_stats_from(states, actions)
    return make_tiny_checkpoint(Path(out), seed=seed, norm_stats=stats)
