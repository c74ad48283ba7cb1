"""The policy's transforms, shared by replay, cache-hidden and the rollout: named, composable steps (steps.py), the
180-degree turn from robosuite's frames (orientation.py) and the 256 -> 224 resize of the checkpoint's training
pipeline (resize.py)."""
