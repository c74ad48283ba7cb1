"""Premover's heads: the model and its inference API (`model.py`) and the metrics that judge it (`metrics.py`),
used by train-heads, evaluate and, at deployment, the rollout."""
