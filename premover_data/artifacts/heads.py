"""The train-heads stage's checkpoint: `heads.safetensors`, the heads' weights with their HeadsConfig in the
header, read back into a PremoverHeads in eval mode."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from premover_data.errors import ArtifactError
from premover_data.io import atomic_path, canonical_json

HEADS_FILE = "heads.safetensors"


def save_heads(model, path: Path) -> Path:
    from safetensors.torch import save_file

    with atomic_path(path) as tmp:
        save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(tmp),
                  metadata={"premover": canonical_json({"heads": asdict(model.config)})})
    return Path(path)


def load_heads(path: Path):
    from safetensors import SafetensorError, safe_open
    from safetensors.torch import load_file

    from premover_data.heads.model import HeadsConfig, PremoverHeads

    path = Path(path)
    if path.is_dir():
        path = path / HEADS_FILE
    if not path.is_file():
        raise ArtifactError(f"{path}: no such heads checkpoint; run `premover-data train-heads` to make it")
    try:
        with safe_open(str(path), framework="pt") as f:
            config = HeadsConfig(**json.loads((f.metadata() or {})["premover"])["heads"])
        model = PremoverHeads(config)
        model.load_state_dict(load_file(str(path)))
    except (SafetensorError, KeyError, TypeError, RuntimeError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{path}: not a heads checkpoint this version reads ({str(exc).splitlines()[0]}); "
                            f"re-run `premover-data train-heads`") from None
    return model.eval()
