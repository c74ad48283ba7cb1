"""Atomic writes and checksums (no partial file is ever left under its final name); reading ahead."""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
from pathlib import Path
from typing import Any, Iterable, Iterator


@contextlib.contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `target`; it replaces `target` only if the block succeeds."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


def save_png(fig, path: Path) -> None:
    """A matplotlib figure as a PNG whose bytes repeat (no software tag, 120 dpi, cropped to its contents), written
    atomically; the figure is closed."""
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)


def write_text_atomic(target: str | Path, text: str) -> None:
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


SITE_PACKAGES = "{site-packages}"  # how outputs name the interpreter's package folder (XML-safe)


def portable(path: str | Path) -> str:
    """A path as outputs record it, the same bytes in any folder: a packaged file (LIBERO's BDDL and init files)
    as `{site-packages}/...`, a file under the working folder relative to it, any other as given."""
    import sysconfig

    text = str(path)
    for prefix, name in ((sysconfig.get_paths()["purelib"], SITE_PACKAGES), (os.getcwd(), "")):
        if text.startswith(prefix + os.sep):
            return f"{name}/{text[len(prefix) + 1:]}" if name else text[len(prefix) + 1:]
    return text


def portable_text(text: str) -> str:
    """`text` (a model XML, a JSON of paths) with the interpreter's package folder named as `portable` names it."""
    import sysconfig

    return text.replace(sysconfig.get_paths()["purelib"] + os.sep, SITE_PACKAGES + "/")


def finite(obj: Any) -> Any:
    """`obj` with every non-finite float (NaN, inf: a metric of no sample) as None, so the JSON is valid JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {key: finite(value) for key, value in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(value) for value in obj]
    return obj


def canonical_json(obj: Any) -> str:
    """The one JSON form every output and fingerprint uses: sorted keys, valid JSON (NaN and inf are null)."""
    return json.dumps(finite(obj), sort_keys=True, indent=2, default=str, allow_nan=False) + "\n"


def write_json_atomic(target: str | Path, obj: Any) -> None:
    write_text_atomic(target, canonical_json(obj))


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            digest.update(block)
    return digest.hexdigest()


def config_hash(config: Any) -> str:
    """A short, stable hash of a JSON-able configuration."""
    return hashlib.sha256(canonical_json(config).encode()).hexdigest()[:16]


def read_ahead(items: Iterable, depth: int = 2) -> Iterator:
    """`items` produced in a background thread, up to `depth` ahead of the consumer, in order (I/O and the
    consumer's compute overlap; both release the GIL). An exception in the producer is raised in the consumer."""
    import queue
    import threading

    if depth <= 0:
        yield from items
        return
    ready: queue.Queue = queue.Queue(maxsize=depth)
    done, stop = object(), threading.Event()

    def produce():
        try:
            for item in items:
                if stop.is_set():
                    return
                ready.put((item, None))
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer
            ready.put((None, exc))
        ready.put((done, None))

    thread = threading.Thread(target=produce, daemon=True)
    thread.start()
    try:
        while True:
            item, exc = ready.get()
            if exc is not None:
                raise exc
            if item is done:
                return
            yield item
    finally:
        stop.set()
        while thread.is_alive():  # unblock a producer waiting on a full queue
            try:
                ready.get_nowait()
            except queue.Empty:
                thread.join(0.01)
