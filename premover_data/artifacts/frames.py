"""The replay stage's output: frames with RGB, target masks and the robot state (schema FRAMES)."""

from __future__ import annotations

import io

import numpy as np

from premover_data.artifacts.base import RowShards
from premover_data.schema import FRAMES, VIEWS

STAGE = "replay"


def encode_png(rgb: np.ndarray) -> bytes:
    """PNG bytes of an (H, W, 3) uint8 RGB image (decode_image's inverse)."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def decode_image(cell) -> np.ndarray:
    """(H, W, 3) uint8 RGB of a frames image cell: the Image feature's {bytes, path} struct."""
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(cell["bytes"])).convert("RGB"))


def image_cell(png: bytes) -> dict:
    return {"bytes": png, "path": None}


class Frames(RowShards):
    """A replay output folder, opened and checked."""

    stage = STAGE
    schema = FRAMES

    def masks(self, keys: set[str] | None = None, views: tuple[str, ...] = VIEWS) -> dict[str, np.ndarray]:
        """Each frame's target patch mask, `views` concatenated in VIEWS order (as the cache's image tokens)."""
        table = self.table(columns=["frame_key", *[f"{v}_mask" for v in views]])
        return {row["frame_key"]: np.concatenate([row[f"{v}_mask"] for v in views]) for row in table.to_pylist()
                if keys is None or row["frame_key"] in keys}

    def rows_by_key(self, keys) -> list[dict]:
        import pyarrow.compute as pc

        return sorted(self.table(filter=pc.field("frame_key").isin(sorted(keys))).to_pylist(),
                      key=lambda r: r["frame_key"])
