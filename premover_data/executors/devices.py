"""Which device a stage's torch work runs on: `--device` (parameters.device) resolved."""

from __future__ import annotations


def pick_device(device: str) -> str:
    """auto: cuda when torch sees a GPU, else cpu."""
    if device != "auto":
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"
