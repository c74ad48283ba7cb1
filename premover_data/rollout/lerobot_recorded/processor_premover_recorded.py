"""The `premover_recorded` policy's processors (this package's __init__): batch and move; no normalisation, since the
recording holds the robot's own commands."""

from __future__ import annotations

from lerobot.processor import AddBatchDimensionProcessorStep, DeviceProcessorStep
from lerobot.processor.factory import make_policy_processor_pipelines
from premover_data.rollout.lerobot_recorded.configuration_premover_recorded import PremoverRecordedConfig


def make_premover_recorded_pre_post_processors(config: PremoverRecordedConfig, dataset_stats=None):
    return make_policy_processor_pipelines(
        input_steps=[AddBatchDimensionProcessorStep(), DeviceProcessorStep(device=config.device)],
        output_steps=[DeviceProcessorStep(device="cpu")])
