"""`premover_recorded`: a LeRobot policy type that serves recorded robot commands, one per `select_action`, then
LIBERO's dummy action, so that LeRobot's own evaluation (`lerobot-eval`: its LIBERO environment, its loop, its
success check) replays an episode recorded elsewhere, e.g. the scripted policy's through our loop
(rollout/scripted.py), which succeeds. The counterpart of `rollout/openpi_server.py --actions` for openpi's clients.

LeRobot 0.6.1 finds a plugin policy by naming convention: the registered config class's `configuration_<name>` module
gives `modeling_<name>` (its `<Name>Policy`) and `processor_<name>` (its `make_<name>_pre_post_processors`):

    lerobot-eval --policy.discover_packages_path=premover_data.rollout.lerobot_recorded \\
        --policy.type=premover_recorded --policy.actions=ACTIONS.npy --policy.device=cpu --env.type=libero ...

ACTIONS.npy: float, (steps, 7), the commands LIBERO's env.step takes (OSC_POSE deltas and the gripper), unnormalised:
the policy's pre- and post-processors only batch and move tensors.
"""

from premover_data.rollout.lerobot_recorded.configuration_premover_recorded import PremoverRecordedConfig

__all__ = ["PremoverRecordedConfig"]
