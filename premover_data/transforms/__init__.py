"""The policy's image transforms, shared by replay and the rollout: the 180-degree turn from robosuite's frames
(orientation.py) and the 256 -> 224 resize of the checkpoint's training pipeline (resize.py)."""
