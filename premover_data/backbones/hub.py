"""A checkpoint is a local directory or a hub id (`<org>/<name>`); one place finds its files, and says at once, in
one line, when it is neither: no hub request for what is plainly a path (`../../data/checkpoints/pi05_libero`, or
`data/x` where `data/` exists), and no traceback from the hub client."""

from __future__ import annotations

import re
from pathlib import Path

from premover_data.errors import ConfigError

HUB_ID = re.compile(r"^[A-Za-z0-9][\w.-]*/[\w.-]+$")


def looks_local(checkpoint: str | Path) -> bool:
    text = str(checkpoint)
    return not HUB_ID.match(text) or Path(text).parts[0] in (".", "..") or Path(Path(text).parts[0]).is_dir()


def checkpoint_file(checkpoint: str | Path, name: str) -> Path | None:
    """`name` in the checkpoint (a local directory's, else the hub snapshot's); None when the checkpoint has no
    such file."""
    local = Path(checkpoint)
    if local.is_dir():
        return local / name if (local / name).is_file() else None
    if looks_local(checkpoint):
        raise ConfigError(f"{checkpoint}: no such checkpoint directory, and not a hub id (<org>/<name>): put the "
                          f"checkpoint there, or name it by its hub id")
    from huggingface_hub import hf_hub_download
    from huggingface_hub.errors import EntryNotFoundError

    try:
        return Path(hf_hub_download(str(checkpoint), name))
    except EntryNotFoundError:
        return None
    except Exception as exc:  # noqa: BLE001 - any other hub failure is the same refusal
        raise ConfigError(f"{checkpoint}: not a local checkpoint directory, and its {name} could not be fetched "
                          f"from the hub ({exc.__class__.__name__})") from None
