"""The replay stage's output: frames with RGB, target masks and the robot state (schema FRAMES; recipe v2: FRAMES_V2,
with every instance's coverage and the phase of each frame, from which `phase_regions` builds the supervised
region)."""

from __future__ import annotations

import io

import numpy as np

from premover_data.artifacts.base import RowShards
from premover_data.paper import V2_POSITIVE_COVERAGE
from premover_data.recipes import TARGET
from premover_data.schema import FRAMES, FRAMES_V2, PATCHES, VIEWS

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


def instance_region(row: dict, view: str, instance: str | None) -> np.ndarray:
    """Recipe v2: the (PATCHES,) patches of `view` an instance covers more than V2_POSITIVE_COVERAGE of (A.2); none
    for an instance the scene does not list, or None."""
    if instance not in row["scene_instances"]:
        return np.zeros(PATCHES, dtype=bool)
    coverage = np.asarray(row[f"{view}_instance_coverage"][row["scene_instances"].index(instance)], np.float16)
    return coverage > np.float16(V2_POSITIVE_COVERAGE)  # as stored: a coverage of 0.02 is not above it


def phase_region(row: dict, view: str) -> np.ndarray:
    """Recipe v2: the region a frame's phase supervises: the manipulated object's, then the destination's."""
    return instance_region(row, view, row["manipulated"] if row["phase"] == TARGET else row["destination"])


class Frames(RowShards):
    """A replay output folder, opened and checked."""

    stage = STAGE
    schema = FRAMES
    variants = (FRAMES_V2,)

    def masks(self, keys: set[str] | None = None, views: tuple[str, ...] = VIEWS) -> dict[str, np.ndarray]:
        """Each frame's target patch mask, `views` concatenated in VIEWS order (as the cache's image tokens)."""
        table = self.table(columns=["frame_key", *[f"{v}_mask" for v in views]])
        return {row["frame_key"]: np.concatenate([row[f"{v}_mask"] for v in views]) for row in table.to_pylist()
                if keys is None or row["frame_key"] in keys}

    def region_rows(self, keys: set[str], views: tuple[str, ...] = VIEWS) -> dict[str, dict]:
        """Recipe v2: per frame of `keys` the columns its regions are built from (artifacts/regions.py), each
        view's instance coverage as an (instances, PATCHES) float16 array; one line for a v1 folder."""
        from premover_data.errors import ArtifactError

        if self.schema is not FRAMES_V2:
            raise ArtifactError(f"{self.folder}: v1 frames hold no instance coverage or phase; replay with --recipe v2")
        import pyarrow.compute as pc

        columns = ["frame_key", "phase", "manipulated", "destination", "scene_instances",
                   *[f"{v}_instance_coverage" for v in views]]
        out = {}
        for batch in self.table(columns=columns, filter=pc.field("frame_key").isin(sorted(keys))).to_batches(256):
            for row in batch.to_pylist():  # a batch at a time: the coverage lists become arrays at once
                for v in views:
                    row[f"{v}_instance_coverage"] = np.asarray(row[f"{v}_instance_coverage"], np.float16).reshape(
                        len(row["scene_instances"]), PATCHES)
                out[row["frame_key"]] = row
        return out

    def rows_by_key(self, keys) -> list[dict]:
        import pyarrow.compute as pc

        return sorted(self.table(filter=pc.field("frame_key").isin(sorted(keys))).to_pylist(),
                      key=lambda r: r["frame_key"])
