"""A checkpoint is a local directory or a hub id (`<org>/<name>`); one place finds its files, and says at once, in
one line, when it is neither: no hub request for what is plainly a path (`../../data/checkpoints/pi05_libero`, or
`data/x` where `data/` exists), and no traceback from the hub client."""

from __future__ import annotations

import re
from functools import lru_cache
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
        return Path(hf_hub_download(str(checkpoint), name, local_files_only=True))  # the hub cache: no request
    except Exception:  # noqa: BLE001 - not cached (LocalEntryNotFoundError and others): ask the hub, if it answers
        pass
    if not hub_reachable():
        raise ConfigError(f"{checkpoint}: no such checkpoint directory, and as a hub id not in the hub cache while "
                          f"the hub cannot be reached (offline?): download it once, or give its local directory")
    try:
        return Path(hf_hub_download(str(checkpoint), name))
    except EntryNotFoundError:
        return None
    except Exception as exc:  # noqa: BLE001 - any other hub failure is the same refusal
        raise ConfigError(f"{checkpoint}: not a local checkpoint directory, and its {name} could not be fetched "
                          f"from the hub ({exc.__class__.__name__})") from None


@lru_cache(maxsize=1)
def hub_reachable(timeout: float = 3.0) -> bool:
    """One connection attempt to the hub (none when HF_HUB_OFFLINE is set), instead of the hub client's retries
    (about 49 s offline)."""
    import os
    import socket
    from urllib.parse import urlparse

    if os.environ.get("HF_HUB_OFFLINE", "").lower() in ("1", "true", "yes"):
        return False
    host = urlparse(os.environ.get("HF_ENDPOINT", "https://huggingface.co")).hostname
    try:
        socket.create_connection((host, 443), timeout=timeout).close()
        return True
    except OSError:
        return False


HUB_FOLDER = re.compile(r"^([A-Za-z0-9][\w.-]*/[\w.-]+)(?:/([\w./-]+))?$")  # org/name, or org/name/subfolder


def checkpoint_folder(checkpoint: str | Path) -> Path:
    """A checkpoint as a local folder: itself, or a hub repository's snapshot (`org/name`, or `org/name/sub` for a
    checkpoint in a subfolder, as NVIDIA's nvidia/GR00T-N1.7-LIBERO/<suite>): the hub cache first, then the hub
    when it answers; one line when neither has it."""
    local = Path(checkpoint)
    if local.is_dir():
        return local
    found = HUB_FOLDER.match(str(checkpoint))
    if found is None or local.parts[0] in (".", "..") or Path(local.parts[0]).is_dir():
        raise ConfigError(f"{checkpoint}: no such checkpoint directory, and not a hub id (<org>/<name>, or "
                          f"<org>/<name>/<subfolder>): put the checkpoint there, or name it by its hub id")
    from huggingface_hub import snapshot_download

    repo, sub = found.groups()
    patterns = [f"{sub}/**"] if sub else None
    try:
        root = snapshot_download(repo, allow_patterns=patterns, local_files_only=True)
    except Exception:  # noqa: BLE001 - not in the cache: ask the hub, if it answers
        if not hub_reachable():
            raise ConfigError(f"{checkpoint}: not in the hub cache, and the hub cannot be reached (offline?): "
                              f"download it once, or give its local directory") from None
        try:
            root = snapshot_download(repo, allow_patterns=patterns)
        except Exception as exc:  # noqa: BLE001 - any hub failure is one line
            raise ConfigError(f"{checkpoint}: could not be fetched from the hub ({exc.__class__.__name__})") from None
    folder = Path(root) / sub if sub else Path(root)
    if not folder.is_dir():
        raise ConfigError(f"{checkpoint}: the hub repository {repo} has no folder {sub}")
    return folder
