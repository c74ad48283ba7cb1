"""The cache-hidden stage's output, its one reader: per shard `data/shard-NNNNN.safetensors` (TENSOR_IMAGE,
TENSOR_LANG) and `index/shard-NNNNN.parquet` (HIDDEN_INDEX) pointing each (frame, prefix) pair at its rows. Tensors
are read through safetensors memory maps, a pair or a batch at a time, never the whole cache. A recipe v2 cache
holds those per stored layer (`layers`) and every layer's pooled readiness inputs (stages/cache_hidden.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from premover_data import paths
from premover_data.artifacts.base import open_folder
from premover_data.errors import ArtifactError
from premover_data.schema import (HIDDEN_INDEX, TENSOR_IMAGE, TENSOR_LANG, TENSOR_POOLED_IMAGE,
                                  TENSOR_POOLED_LANG, VIEWS, layer_key)

STAGE = "cache-hidden"


class HiddenCache:
    """A cache-hidden output folder, opened and checked; only the shards its meta/info.json lists are read."""

    def __init__(self, folder: Path):
        import pyarrow.parquet as pq

        self.folder = Path(folder)
        self.info = open_folder(self.folder, STAGE, HIDDEN_INDEX)
        self.index = [row for s in self.info.shards
                      for row in pq.read_table(paths.index_path(self.folder, s.shard)).to_pylist()]
        self.width = int(self.info.details["width"])
        # the views whose image tokens the cache holds, in VIEWS order (a one-camera checkpoint: one)
        self.views = tuple(self.info.details.get("views", VIEWS))
        self.layers = tuple(self.info.details.get("layers", ()))  # recipe v2's stored layers; () for v1's one
        self._files: dict = {}

    def rows(self, split: str | None = None) -> list[dict]:
        return [r for r in self.index if split is None or r["split"] == split]

    def _file(self, shard: int):
        from safetensors import safe_open

        if shard not in self._files:
            self._files[shard] = safe_open(str(paths.tensors_path(self.folder, shard)), framework="pt")
        return self._files[shard]

    def _row(self, row: dict | int) -> dict:
        if isinstance(row, int):
            if not -len(self.index) <= row < len(self.index):
                raise ArtifactError(f"{self.folder}: pair {row} of {len(self.index)}")
            row = self.index[row]
        return row

    def pair(self, row: dict | int, layer: int | None = None):
        """(image hidden (image tokens, d), prefix-token hidden (lang_len, d)) of one index row, or of the i-th; of
        `layer`, one of a recipe v2 cache's `layers`."""
        row = self._row(row)
        if (layer is None) != (not self.layers) or (layer is not None and layer not in self.layers):
            raise ArtifactError(f"{self.folder}: " + (f"a recipe v2 cache of layers {list(self.layers)}: name one"
                                                      if self.layers else "a v1 cache of one layer")
                                + (f", not {layer}" if layer is not None else ""))
        image, lang = ((TENSOR_IMAGE, TENSOR_LANG) if layer is None else
                       (layer_key(TENSOR_IMAGE, layer), layer_key(TENSOR_LANG, layer)))
        f = self._file(row["shard"])
        return (f.get_slice(image)[row["row"]],
                f.get_slice(lang)[row["lang_offset"]:row["lang_offset"] + row["lang_len"]])

    def pooled(self, row: dict | int):
        """Recipe v2: (mean image patch, mean prompt token) of every layer, each (depth, d), of one index row."""
        row = self._row(row)
        if not self.layers:
            raise ArtifactError(f"{self.folder}: a v1 cache holds no pooled readiness inputs (cache with --recipe v2)")
        f = self._file(row["shard"])
        return f.get_slice(TENSOR_POOLED_IMAGE)[row["row"]], f.get_slice(TENSOR_POOLED_LANG)[row["row"]]

    def samples(self, split: str, frames, prefixes=None) -> "Samples":
        """The pairs of one split with what their focus maps are trained towards (`frames`: the artifacts.frames.Frames
        the cache was built from): a v1 cache's target masks; a v2 cache's supervision masks and contrastive regions,
        which need the `prefixes` (artifacts.prefixes.Prefixes) it was built from."""
        from premover_data.manifest import SPLITS

        if split not in SPLITS:
            raise ArtifactError(f"split {split!r} is not one of {', '.join(SPLITS)}")
        rows = self.rows(split)
        if not rows:  # nothing to look up (a v2 split's empty key filter is an error to pyarrow)
            return Samples(self, [], {})
        if not self.layers:
            return Samples(self, rows, frames.masks({r["frame_key"] for r in rows}, self.views))
        if prefixes is None or "target_identified" not in prefixes.schema.names:  # PREFIXES_V2 (or heard)
            raise ArtifactError(f"{self.folder}: a recipe v2 cache's heads learn the regions each prefix identifies: "
                                f"give the v2 prefixes folder it was built from"
                                + (f", not {prefixes.folder} ({prefixes.schema.name})" if prefixes else ""))
        keys = {r["frame_key"] for r in rows}
        table = prefixes.table(columns=["frame_key", "prefix_id", "target_identified", "destination_identified",
                                        "object_status"])
        wanted = {(r["frame_key"], r["prefix_id"]) for r in rows}
        by_pair = {(p["frame_key"], p["prefix_id"]): p for p in table.to_pylist()
                   if (p["frame_key"], p["prefix_id"]) in wanted}
        return RegionSamples(self, rows, frames.region_rows(keys, self.views), by_pair)

    def nonempty_samples(self, split: str, frames, needed_by: str, prefixes=None) -> "Samples":
        """`samples`, or one line when the split holds no pair (`needed_by`: who needs it, "evaluate measures")."""
        samples = self.samples(split, frames, prefixes)
        if not len(samples):
            raise ArtifactError(f"{self.folder}: no cached pairs in split {split!r}, which {needed_by}: give it demos "
                                f"(replay's manifest, `split.{split}`) and re-run replay")
        return samples


def padded(sequences, width: int, dtype):
    """(B, L, d) of token sequences (each (L_i, d)) right-padded to the longest, and the (B, L) mask of real ones."""
    import torch

    longest = max(1, max(len(x) for x in sequences))
    out = torch.zeros((len(sequences), longest, width), dtype=dtype)
    mask = torch.zeros((len(sequences), longest), dtype=torch.bool)
    for i, x in enumerate(sequences):
        out[i, :len(x)] = x
        mask[i, :len(x)] = True
    return out, mask


class Samples:
    """The (frame, prefix) pairs of one split with their target masks, batched for the heads."""

    def __init__(self, cache: HiddenCache, rows: list[dict], masks: dict[str, np.ndarray]):
        self.cache, self.rows, self.masks, self.width, self.views = cache, rows, masks, cache.width, cache.views

    def __len__(self) -> int:
        return len(self.rows)

    def batch(self, picks) -> dict:
        """h_img (B, image tokens, d), h_lang (B, L, d) right-padded with lang_mask (B, L), masks, labels."""
        import torch

        rows = [self.rows[i] for i in picks]
        images, langs = zip(*(self.cache.pair(r) for r in rows))
        lang, lang_mask = padded(langs, self.width, images[0].dtype)
        return {"h_img": torch.stack(images), "h_lang": lang, "lang_mask": lang_mask,
                "masks": torch.as_tensor(np.stack([self.masks[r["frame_key"]] for r in rows])),
                "labels": torch.tensor([r["label"] for r in rows])}

    def batches(self, batch_size: int, order=None, device: str = "cpu", read_ahead: int = 2):
        """Batches in `order` (default: index order), read from the memory maps `read_ahead` batches ahead in a
        background thread so reads overlap the heads' compute, moved to `device` in the cache's dtype (the heads
        compute in float32)."""
        from premover_data.io import read_ahead as ahead

        order = np.arange(len(self)) if order is None else order
        cuda = str(device).startswith("cuda")

        def read(picks):
            batch = self.batch(picks)
            return {k: v.pin_memory() for k, v in batch.items()} if cuda else batch

        picks = (order[start:start + batch_size] for start in range(0, len(order), batch_size))
        for batch in ahead(map(read, picks), read_ahead):
            yield {k: v.to(device, non_blocking=True) for k, v in batch.items()} if cuda else batch


class RegionSamples(Samples):
    """A recipe v2 cache's pairs, batched for heads.mixed.MixedHeads: every stored layer's states, every layer's
    pooled inputs, and the regions artifacts/regions.py builds from the frame's and the prefix's columns."""

    def __init__(self, cache: HiddenCache, rows: list[dict], frames: dict[str, dict], prefixes: dict[tuple, dict]):
        super().__init__(cache, rows, {})
        self.frames, self.prefixes = frames, prefixes

    def batch(self, picks) -> dict:
        """h_img (B, layers, image tokens, d), h_lang (B, layers, L, d) with lang_mask (B, L), pooled_img and
        pooled_lang (B, depth, d), masks (B, patches) the supervision masks, positive (B, patches), negatives
        (B, N, patches) with negative_weights (B, N) (0: padding), labels."""
        import torch

        from premover_data.artifacts.regions import contrastive_regions, supervision_mask

        rows = [self.rows[i] for i in picks]
        states = [[self.cache.pair(r, k) for k in self.cache.layers] for r in rows]
        dtype = states[0][0][0].dtype
        langs = [padded([s[k][1] for s in states], self.width, dtype) for k in range(len(self.cache.layers))]
        pooled = [self.cache.pooled(r) for r in rows]
        pairs = [(self.frames[r["frame_key"]], self.prefixes[(r["frame_key"], r["prefix_id"])]) for r in rows]
        regions = [contrastive_regions(frame, prefix, self.views) for frame, prefix in pairs]
        most = max(1, max(len(g.negatives) for g in regions))
        negatives = np.zeros((len(rows), most, regions[0].positive.size), dtype=bool)
        weights = np.zeros((len(rows), most), dtype=np.float32)
        for i, g in enumerate(regions):
            negatives[i, :len(g.negatives)] = g.negatives
            weights[i, :len(g.weights)] = g.weights
        return {"h_img": torch.stack([torch.stack([s[0] for s in per]) for per in states]),
                "h_lang": torch.stack([lang for lang, _ in langs], dim=1), "lang_mask": langs[0][1],
                "pooled_img": torch.stack([p[0] for p in pooled]), "pooled_lang": torch.stack([p[1] for p in pooled]),
                "masks": torch.as_tensor(np.stack([supervision_mask(f, p, self.views) for f, p in pairs])),
                "positive": torch.as_tensor(np.stack([g.positive for g in regions])),
                "negatives": torch.as_tensor(negatives), "negative_weights": torch.as_tensor(weights),
                "labels": torch.tensor([r["label"] for r in rows])}
