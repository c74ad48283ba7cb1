"""Pictures of stage outputs, for a person to check at a glance."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from premover_data.schema import GRID, VIEWS


def _decode_png(blob: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(blob)).convert("RGB"))


def _heat(values: np.ndarray, size: int) -> np.ndarray:
    """A 16x16 grid of [0, 1] values as an RGB image of `size` px (black to yellow)."""
    grid = np.asarray(values, dtype=np.float32).reshape(GRID, GRID)
    up = np.kron(grid, np.ones((size // GRID, size // GRID), dtype=np.float32))
    return (np.stack([up, up, up * 0.2], axis=-1) * 255).astype(np.uint8)


def _overlay(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    size = rgb.shape[0]
    up = np.kron(np.asarray(mask, dtype=np.float32).reshape(GRID, GRID), np.ones((size // GRID, size // GRID)))
    out = rgb.astype(np.float32)
    out[up > 0] = 0.5 * out[up > 0] + 0.5 * np.array([255, 40, 40])
    edges = np.zeros(size, dtype=bool)
    edges[:: size // GRID] = True
    out[edges, :] *= 0.85
    out[:, edges] *= 0.85
    return out.astype(np.uint8)


def frames_grid(frames_dir: Path, out_png: Path, count: int = 4) -> Path:
    """PNG grid: a row per frame, per view RGB | target coverage | patch mask over RGB; frames spread evenly."""
    import pyarrow.dataset as ds
    from PIL import Image, ImageDraw

    table = ds.dataset(Path(frames_dir) / "data", format="parquet").to_table()
    if table.num_rows == 0:
        raise ValueError(f"{frames_dir}: no frames")
    picks = np.unique(np.linspace(0, table.num_rows - 1, num=min(count, table.num_rows)).round().astype(int))
    rows = []
    for i in picks.tolist():
        row = table.slice(i, 1).to_pylist()[0]
        tiles = []
        for view in VIEWS:
            rgb = _decode_png(row[f"{view}_image"])
            size = rgb.shape[0] - rgb.shape[0] % GRID
            rgb = rgb[:size, :size]
            tiles += [rgb, _heat(row[f"{view}_coverage"], size), _overlay(rgb, row[f"{view}_mask"])]
        strip = np.concatenate(tiles, axis=1)
        label = Image.fromarray(np.full((18, strip.shape[1], 3), 255, np.uint8))
        ImageDraw.Draw(label).text((4, 3), f"{row['frame_key']}  [{row['split']}]  targets: "
                                            f"{', '.join(row['targets'])}", fill=(0, 0, 0))
        rows += [np.asarray(label), strip]
    header = Image.fromarray(np.full((18, rows[1].shape[1], 3), 230, np.uint8))
    tile_w = rows[1].shape[1] // (3 * len(VIEWS))
    draw = ImageDraw.Draw(header)
    for j, name in enumerate(f"{v}: {kind}" for v in VIEWS for kind in ("RGB", "target coverage", "patch mask")):
        draw.text((j * tile_w + 4, 3), name, fill=(0, 0, 0))
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate([np.asarray(header), *rows], axis=0)).save(out_png)
    return out_png


def focus_grid(frames_dir: Path, maps: dict[str, np.ndarray], out_png: Path, count: int = 4,
               threshold: float = 0.8) -> Path:
    """As the paper's qualitative figure: per frame and view the RGB, the focus map, the patches with p >= threshold
    over the RGB, and the target mask over the RGB. `maps` holds each frame's focus map (both views' patches)."""
    import pyarrow.compute as pc
    import pyarrow.dataset as ds
    from PIL import Image, ImageDraw

    keys = sorted(maps)[:: max(1, len(maps) // count)][:count]
    table = ds.dataset(Path(frames_dir) / "data", format="parquet").to_table(
        filter=pc.field("frame_key").isin(keys))
    rows = []
    for row in sorted(table.to_pylist(), key=lambda r: r["frame_key"]):
        p = np.asarray(maps[row["frame_key"]], dtype=np.float32).reshape(len(VIEWS), -1)
        tiles = []
        for v, view in enumerate(VIEWS):
            rgb = _decode_png(row[f"{view}_image"])
            size = rgb.shape[0] - rgb.shape[0] % GRID
            rgb = rgb[:size, :size]
            tiles += [rgb, _heat(p[v], size), _overlay(rgb, p[v] >= threshold), _overlay(rgb, row[f"{view}_mask"])]
        strip = np.concatenate(tiles, axis=1)
        label = Image.fromarray(np.full((18, strip.shape[1], 3), 255, np.uint8))
        ImageDraw.Draw(label).text((4, 3), f"{row['frame_key']}  targets: {', '.join(row['targets'])}", fill=(0, 0, 0))
        rows += [np.asarray(label), strip]
    header = Image.fromarray(np.full((18, rows[1].shape[1], 3), 230, np.uint8))
    tile_w = rows[1].shape[1] // (4 * len(VIEWS))
    draw = ImageDraw.Draw(header)
    for j, name in enumerate(f"{v}: {kind}" for v in VIEWS for kind in ("RGB", "focus map", f"p >= {threshold}",
                                                                          "target mask")):
        draw.text((j * tile_w + 4, 3), name, fill=(0, 0, 0))
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.concatenate([np.asarray(header), *rows], axis=0)).save(out_png)
    return out_png
