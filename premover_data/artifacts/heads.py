"""The train-heads stage's checkpoint: `heads.safetensors`, the heads' weights with their config in the header,
read back in eval mode: a PremoverHeads (recipe v1, whose header names no recipe) or a heads.mixed.MixedHeads
(`"recipe": "v2"`)."""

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
                  metadata={"premover": canonical_json({"heads": asdict(model.config),
                                                        **({"recipe": model.recipe.recorded} if model.recipe.recorded else {})})})
    return Path(path)


def load_heads(path: Path):
    from safetensors import SafetensorError, safe_open
    from safetensors.torch import load_file

    from premover_data.heads.mixed import MixedHeads, MixedHeadsConfig
    from premover_data.heads.model import HeadsConfig, PremoverHeads

    path = Path(path)
    if path.is_dir():
        path = path / HEADS_FILE
    if not path.is_file():
        raise ArtifactError(f"{path}: no such heads checkpoint; run `premover-data train-heads` to make it")
    try:
        with safe_open(str(path), framework="pt") as f:
            header = json.loads((f.metadata() or {})["premover"])
        heads, config = {"v1": (PremoverHeads, HeadsConfig), "v2": (MixedHeads, MixedHeadsConfig)}[
            header.get("recipe", "v1")]
        model = heads(config(**header["heads"]))
        model.load_state_dict(load_file(str(path)))
    except (SafetensorError, KeyError, TypeError, RuntimeError, json.JSONDecodeError) as exc:
        raise ArtifactError(f"{path}: not a heads checkpoint this version reads ({str(exc).splitlines()[0]}); "
                            f"re-run `premover-data train-heads`") from None
    return model.eval()
