"""Pictures of stage outputs, for a person to check at a glance."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from premover_data.artifacts.frames import Frames, decode_image, phase_region
from premover_data.errors import ArtifactError, ConfigError
from premover_data.paper import FIGURE_THRESHOLD
from premover_data.recipes import DESTINATION, TARGET
from premover_data.schema import GRID, VIEWS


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


def _rgb(row: dict, view: str) -> np.ndarray:
    rgb = decode_image(row[f"{view}_image"])
    size = rgb.shape[0] - rgb.shape[0] % GRID
    return rgb[:size, :size]


def _figure(rows: list[tuple[str, list[np.ndarray]]], columns: list[str], out_png: Path) -> Path:
    """One labelled strip of equal tiles per row, under a header naming the columns; written atomically."""
    from PIL import Image, ImageDraw

    from premover_data.io import atomic_path

    strips = [(label, np.concatenate(tiles, axis=1)) for label, tiles in rows]
    width, tile_w = strips[0][1].shape[1], strips[0][1].shape[1] // len(columns)
    header = Image.fromarray(np.full((18, width, 3), 230, np.uint8))
    draw = ImageDraw.Draw(header)
    for j, name in enumerate(columns):
        draw.text((j * tile_w + 4, 3), name, fill=(0, 0, 0))
    parts = [np.asarray(header)]
    for text, strip in strips:
        label = Image.fromarray(np.full((18, width, 3), 255, np.uint8))
        ImageDraw.Draw(label).text((4, 3), text, fill=(0, 0, 0))
        parts += [np.asarray(label), strip]
    with atomic_path(out_png) as tmp:
        Image.fromarray(np.concatenate(parts, axis=0)).save(tmp, format="png")
    return Path(out_png)


def phase_switch(table) -> list[int]:
    """Recipe v2: the rows around the first demo's phase switch (its first frame, the last target frame, the
    first destination frame, its last frame); [] when no demo switches."""
    episodes, phases = table.column("episode").to_pylist(), table.column("phase").to_pylist()
    for i in range(1, len(phases)):
        if episodes[i] == episodes[i - 1] and (phases[i - 1], phases[i]) == (TARGET, DESTINATION):
            own = [j for j, e in enumerate(episodes) if e == episodes[i]]
            return sorted({own[0], i - 1, i, own[-1]})
    return []


def frames_grid(frames_dir: Path, out_png: Path, count: int = 4) -> Path:
    """PNG grid: a row per frame, per view RGB | target coverage | patch mask over RGB; frames spread evenly.
    Recipe v2's frames: the frames around a demo's phase switch, and per view the region the phase supervises."""
    table = Frames(frames_dir).table()
    if table.num_rows == 0:
        raise ArtifactError(f"{frames_dir}: no frames to show")
    v2 = "phase" in table.column_names
    picks = phase_switch(table) if v2 else []
    if not picks:
        picks = np.unique(np.linspace(0, table.num_rows - 1, num=min(count, table.num_rows)).round().astype(int))
    kinds = ("RGB", "target coverage", "patch mask", *(("phase region",) if v2 else ()))
    rows = []
    for i in list(picks):
        row = table.slice(int(i), 1).to_pylist()[0]
        tiles = []
        for view in VIEWS:
            rgb = _rgb(row, view)
            tiles += [rgb, _heat(row[f"{view}_coverage"], rgb.shape[0]), _overlay(rgb, row[f"{view}_mask"])]
            tiles += [_overlay(rgb, phase_region(row, view))] if v2 else []
        phase = (f"  phase: {row['phase']} ({row['manipulated'] if row['phase'] == TARGET else row['destination']}"
                 f"; grasp at step {row['grasp_step']})") if v2 else ""
        rows.append((f"{row['frame_key']}  [{row['split']}]  targets: {', '.join(row['targets'])}{phase}", tiles))
    return _figure(rows, [f"{v}: {kind}" for v in VIEWS for kind in kinds], out_png)


def frames_picture(frames_dir: Path, out: Path, count: int = 4) -> Path:
    """`show frames`: frames_grid into `out`, a new file or a picture (never another kind of file)."""
    from premover_data.stages.outputs import check_file_out, is_png

    if Path(out).suffix != ".png":
        raise ConfigError(f"--out {out}: a picture's name ends in .png")
    check_file_out(Path(out), "PNG picture", is_png)
    return frames_grid(Path(frames_dir), Path(out), count)


def focus_grid(frames: Frames, maps: dict[str, np.ndarray], out_png: Path, count: int = 4,
               threshold: float = FIGURE_THRESHOLD, views: tuple[str, ...] = VIEWS) -> Path:
    """As the paper's qualitative figure: per frame and view the RGB, the focus map, the patches with p >= threshold
    over the RGB, and the target mask over the RGB. `maps` holds each frame's focus map (`views`' patches)."""
    keys = sorted(maps)[:: max(1, len(maps) // count)][:count]
    rows = []
    for row in frames.rows_by_key(keys):
        p = np.asarray(maps[row["frame_key"]], dtype=np.float32).reshape(len(views), -1)
        tiles = []
        for v, view in enumerate(views):
            rgb = _rgb(row, view)
            tiles += [rgb, _heat(p[v], rgb.shape[0]), _overlay(rgb, p[v] >= threshold),
                      _overlay(rgb, row[f"{view}_mask"])]
        rows.append((f"{row['frame_key']}  targets: {', '.join(row['targets'])}", tiles))
    return _figure(rows, [f"{v}: {kind}" for v in views for kind in ("RGB", "focus map", f"p >= {threshold}",
                                                                       "target mask")], out_png)


def rate_sweep(sweep_dir: Path) -> list[dict]:
    """The revision's rate sweep (Figure 6) from rollouts at several word rates, one folder each under `sweep_dir`
    (`--delivery typing:WPM` or `speaking:WPM`): a row per rate, with each protocol's success and mean wall-clock
    (`<protocol>_success`, `<protocol>_wall_s`, and their seed-level spread where the rollout ran several seeds),
    ordered by rate. A folder without a finished rollout at a word rate is one line."""
    import json

    rows = []
    for run in sorted(p for p in Path(sweep_dir).iterdir() if p.is_dir()):
        try:
            delivery = json.loads((run / "meta" / "info.json").read_text())["details"]["delivery"]
            metrics = json.loads((run / "metrics.json").read_text())["protocols"]
            wpm = float(delivery["wpm"])
        except (OSError, ValueError, KeyError) as exc:
            raise ArtifactError(f"{run}: not a finished rollout at a word rate (--delivery typing:WPM or "
                                f"speaking:WPM): {exc.__class__.__name__} {exc}") from None
        row = {"wpm": wpm, "delivery": delivery["kind"]}
        for protocol, m in metrics.items():
            row[f"{protocol}_success"], row[f"{protocol}_wall_s"] = m["success"], m["wall_clock_all_s"]
            if "success_std" in m:
                row[f"{protocol}_success_std"], row[f"{protocol}_wall_s_std"] = m["success_std"], m[
                    "wall_clock_all_s_std"]
        rows.append(row)
    if not rows:
        raise ArtifactError(f"{sweep_dir}: no rollout folders to sweep")
    return sorted(rows, key=lambda r: r["wpm"])


def rate_sweep_files(sweep_dir: Path, out: Path) -> tuple[Path, Path]:
    """`rates.json` (`rate_sweep`'s rows, the file DVC plots) and `rates.png` (success and wall-clock against
    words a minute, a line per protocol) under `out`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from premover_data.io import save_png, write_json_atomic

    rows = rate_sweep(sweep_dir)
    protocols = [k.removesuffix("_success") for k in rows[0] if k.endswith("_success")]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    wpm = [r["wpm"] for r in rows]
    for protocol in protocols:
        for ax, key, scale in ((axes[0], "success", 100), (axes[1], "wall_s", 1)):
            values = [r.get(f"{protocol}_{key}") for r in rows]
            values = [np.nan if v is None else v * scale for v in values]
            ax.plot(wpm, values, marker="o", label=protocol)
            if f"{protocol}_{key}_std" in rows[0]:
                std = np.array([r[f"{protocol}_{key}_std"] or 0.0 for r in rows]) * scale
                ax.fill_between(wpm, np.array(values) - std, np.array(values) + std, alpha=0.2)
    axes[0].set(xlabel="words a minute", ylabel="success (%)", title="success against rate")
    axes[1].set(xlabel="words a minute", ylabel="mean wall-clock (s)", title="wall-clock against rate")
    axes[0].legend(fontsize=8)
    out = Path(out)
    write_json_atomic(out / "rates.json", rows)
    save_png(fig, out / "rates.png")
    return out / "rates.json", out / "rates.png"
