"""`cache-hidden`: the frozen backbone's layer-k hidden states of every (frame, prefix) pair, sharded.

One cache shard per prefixes shard (itself one per frames shard), so a shard's frames and prefixes are read
together. Per group of frames: each frame's SigLIP embeddings once, then one language-model forward per batch of
its (frame, prefix) pairs, padded to the batch's longest prompt. Stored per shard as safetensors (memory-mappable:
`safe_open(...).get_slice` reads one pair without loading the shard):

- `image`: (pairs, image tokens, d), the image-patch hidden states of each pair (they depend on the prefix text);
- `lang`: (sum of prefix token counts, d), the hidden states of each prefix's own tokens, packed;

and a Parquet index (`HIDDEN_INDEX`) pointing each (frame_key, prefix_id) at its rows.

Recipe v2 (recipes.py; the revision mixes every layer): one forward through every layer per batch, `image.k` and
`lang.k` for each layer k of `--layers` (all by default), and for every layer the readiness head's pooled inputs
(`pooled_image`, `pooled_lang`: the mean image patch and the mean prompt token, padding excluded); the index's
`layer` is -1 and meta/info.json lists the layers. The Scale tables give what this costs at full size.
"""

from __future__ import annotations

import shutil
from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from premover_data import __version__, parameters, paths
from premover_data.artifacts.frames import decode_image
from premover_data.backbones.checkpoint import Checkpoint, resolve
from premover_data.backbones.options import DEFAULT_LAYER, Attention, PromptFormat
from premover_data.errors import ArtifactError, ConfigError, PremoverError
from premover_data.executors.devices import pick_device
from premover_data.executors.threads import DEFAULT_THREADS, torch_threads
from premover_data.io import atomic_path, canonical_json, sha256_file
from premover_data.manifest import parse_splits, select
from premover_data.parameters import param, recorded
from premover_data.recipes import Recipe, check_recipe
from premover_data.schema import (BYTES_PER_ELEMENT, HIDDEN_INDEX, PATCHES, TENSOR_IMAGE, TENSOR_LANG,
                                  TENSOR_POOLED_IMAGE, TENSOR_POOLED_LANG, VIEWS, layer_key)
from premover_data.stages.base import Job, Plan, Report, Run, ShardResult, Stage
from premover_data.transforms.steps import Chain, ModelInput

DTYPES = ("auto", "bfloat16", "float32")


@dataclass(frozen=True)
class CacheConfig:
    checkpoint: str = param("data/backbone", "pi05 checkpoint: a local directory or a hub id.")
    layer: int = param(DEFAULT_LAYER, "Language-model layer k: the output of language_model.layers[k].")
    prompt_format: PromptFormat = param(PromptFormat.auto, "auto (the checkpoint's own: lerobot when it carries "
                                        "LeRobot's saved pi05 preprocessor; refused when it looks LeRobot-trained "
                                        "without it; else openpi, or openpi_state where its openpi_config.json says "
                                        "discrete_state_input), openpi (text only, as openpi's pi05_libero), "
                                        "openpi_state (openpi's pi05 default: text and the 256-bin state normalised "
                                        "with its norm_stats.json) or lerobot (text and the 256-bin state, built by "
                                        "the checkpoint's own LeRobot preprocessor). A forced format that disagrees "
                                        "with the checkpoint is warned about.")
    batch_size: int = param(16, "(frame, prefix) pairs per forward.", min=1)
    device: str = parameters.device()
    dtype: str = param("auto", "auto (LeRobot's bfloat16 policy on GPU: vision tower, projector and norms stay "
                               "float32; float32 on CPU), bfloat16, float32.")
    attention: Attention = param(Attention.eager, "eager (as LeRobot's pi05 runs the prefix at inference) or sdpa "
                                                  "(faster; equal to float tolerance).")
    splits: tuple[str, ...] = parameters.splits()
    threads: int = parameters.threads(DEFAULT_THREADS)
    recipe: Recipe = parameters.recipe()
    layers: tuple[int, ...] = param((), "Recipe v2: the layers whose patch and prefix-token states are stored, e.g. "
                                        "0-17 (empty: every layer); the pooled readiness inputs are stored for every "
                                        "layer. --layer is v1's.", added=True)

    def __post_init__(self):
        parameters.check(self)
        if self.layers and not self.recipe.mixes_layers:
            raise ConfigError("--layers is recipe v2's (every layer mixed): v1 caches --layer")
        parse_splits(self.splits)
        if self.dtype not in DTYPES:
            raise ConfigError(f"dtype must be one of {', '.join(DTYPES)}, not {self.dtype!r}")


def resolve_device(config: CacheConfig) -> tuple[str, str]:
    """(device, LeRobot precision)."""
    from premover_data.backbones.pi05 import default_precision

    device = pick_device(config.device)
    return device, default_precision(device) if config.dtype == "auto" else config.dtype


class Encoder:
    """A worker's backbone, loaded on the first job that is not skipped, freed when the worker closes."""

    def __init__(self, config: CacheConfig, checkpoint: Checkpoint | None = None):
        self.config = config
        self.checkpoint = checkpoint or resolve(config.checkpoint)
        self.loaded = None
        self.threads = torch_threads(config.threads)

    def get(self):
        """The Pi05Prefix of the configured checkpoint, layer and (resolved) prompt format."""
        if self.loaded is None:
            from premover_data.backbones.pi05 import open_prefix

            config = self.config
            self.loaded = open_prefix(self.checkpoint, config.layer, config.prompt_format, *resolve_device(config),
                                      attention=config.attention)
        return self.loaded

    def __enter__(self) -> "Encoder":
        self.threads.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.loaded = None
        import torch

        if torch.cuda.is_available():
            torch.cuda.empty_cache()
        self.threads.__exit__(None, None, None)


def encode_pairs(encoder, frames: list[dict], pairs: list[dict], batch_size: int, layers=None):
    """Yield (pair, image hidden (image tokens, d), prefix-token hidden (L, d), token span) for every pair, frames in
    groups whose pairs fill about one batch, SigLIP once per frame. The image tokens are those of the views the
    checkpoint takes, in VIEWS order. With `layers` (recipe v2) the forward runs through every layer and the two
    hidden states are dicts by layer, followed by the pooled inputs of every layer, each (depth, d)."""
    import torch

    from premover_data.backbones.pi05 import pooled_inputs

    by_frame = defaultdict(list)
    for pair in pairs:
        by_frame[pair["frame_key"]].append(pair)
    per_frame = max(1, batch_size // max(1, max(map(len, by_frame.values()), default=1)))
    for start in range(0, len(frames), per_frame):
        group = frames[start:start + per_frame]
        views = {view: np.stack([decode_image(f[f"{view}_image"]) for f in group]) for view in encoder.views}
        embs, masks = encoder.embed_images(views)
        stored = encoder.view_tokens(embs.shape[1] // len(encoder.slots))
        batch = [(i, p) for i, f in enumerate(group) for p in by_frame[f["frame_key"]]]
        for b in range(0, len(batch), batch_size):
            chunk = batch[b:b + batch_size]
            rows = torch.tensor([i for i, _ in chunk], device=embs.device)
            states = [np.asarray(group[i]["state"], dtype=np.float32) for i, _ in chunk]
            tokens = encoder.tokenize([p["prefix"] for _, p in chunk], states)
            n_img = embs.shape[1]
            if layers is None:
                hidden = encoder.hidden(embs[rows], masks[rows], tokens)
                for j, (_, pair) in enumerate(chunk):
                    a, e = tokens.spans[j]
                    yield pair, hidden[j, stored], hidden[j, n_img + a:n_img + e], (a, e)
                continue
            every = encoder.hidden_layers(embs[rows], masks[rows], tokens, range(encoder.depth))
            for j, (_, pair) in enumerate(chunk):
                a, e = tokens.spans[j]
                yield (pair, {k: every[k][j, stored] for k in layers},
                       {k: every[k][j, n_img + a:n_img + e] for k in layers}, (a, e),
                       *pooled_inputs(every, j, stored, n_img, tokens.mask[j]))


def stored_tensors(images: list, langs: list, width: int, layer: int | None = None) -> dict:
    """A shard's image states stacked (pairs, image tokens, d) and prefix-token states packed (tokens, d), on the CPU;
    keyed by layer (`image.k`) where `layer` is given."""
    import torch

    image = torch.stack(images).contiguous() if images else torch.zeros((0, 0, width))
    lang = torch.cat(langs).contiguous() if langs else torch.zeros((0, width))
    if layer is None:
        return {TENSOR_IMAGE: image, TENSOR_LANG: lang}
    return {layer_key(TENSOR_IMAGE, layer): image, layer_key(TENSOR_LANG, layer): lang}


class CacheStage(Stage[CacheConfig]):
    """Frames and prefixes in, hidden-state shards out: one per prefixes shard (itself one per frames shard)."""

    name = "cache-hidden"
    schema = HIDDEN_INDEX
    templates = {"tensors": paths.TENSORS, "index": paths.INDEX}
    unit = "pair"

    def __init__(self, config: CacheConfig, out: Path, frames_dir: Path, prefixes_dir: Path):
        from premover_data.backbones.prompts import resolve_prompt_format

        self.checkpoint = resolve(config.checkpoint)  # resolved once: plan() and every worker's backbone use it
        # the resolved format is what the config, the fingerprints and the index record
        super().__init__(replace(config, prompt_format=resolve_prompt_format(config.prompt_format,
                                                                              self.checkpoint)), out)
        self.frames_dir, self.prefixes_dir = Path(frames_dir), Path(prefixes_dir)
        self.device, self.precision = resolve_device(config)
        self.num_gpus = 1.0 if self.device.startswith("cuda") else 0.0

    def input_folders(self) -> list[Path]:
        return [self.frames_dir, self.prefixes_dir]

    def plan(self) -> Plan:
        """One job per (frames, prefixes) shard pair; refuses to start, with the numbers, when the projected
        size exceeds the free disk space."""
        from premover_data.artifacts.frames import Frames
        from premover_data.artifacts.prefixes import Prefixes
        from premover_data.backbones.tokenizer import load_tokenizer

        frames, prefixes = Frames(self.frames_dir).nonempty("cache-hidden"), Prefixes(self.prefixes_dir)
        check_recipe(self.config.recipe, "cache-hidden", frames, prefixes)
        if len(frames.files) != len(prefixes.files):
            raise ArtifactError(f"{self.prefixes_dir}: {len(prefixes.files)} prefixes shards for {len(frames.files)} "
                                f"frames shards in {self.frames_dir}: re-run prefixes on these frames")
        backbone = self.checkpoint.identity(self.precision)
        jobs = [self.job(i, {str(f): sha256_file(f), str(p): sha256_file(p)}, {"backbone": backbone, **work},
                         size=rows) for i, (f, p, (rows, work)) in
                enumerate(zip(frames.files, prefixes.files, self.selected(prefixes)))]
        facts = self.checkpoint.facts
        tokenizer = load_tokenizer(self.checkpoint)
        texts = set(prefixes.table(columns=["prefix"])["prefix"].to_pylist())
        mean_tokens = sum(len(tokenizer.encode(t, add_bos=False).ids) for t in texts) / max(len(texts), 1)
        itemsize = BYTES_PER_ELEMENT[self.precision]
        image_tokens = PATCHES * len(facts.views)
        pairs = sum(j.size for j in jobs)
        layers = self.stored_layers()
        per_pair = (image_tokens + mean_tokens) * (len(layers) if layers else 1) + (2 * facts.depth if layers else 0)
        projected = int(pairs * per_pair * facts.width * itemsize)
        existing = next(p for p in (self.out.absolute(), *self.out.absolute().parents) if p.exists())
        free = shutil.disk_usage(existing).free  # nothing is made before the plan stands
        if projected > free:
            raise PremoverError(f"{self.out}: the cache needs {projected / 2**30:.2f} GiB but only "
                                f"{free / 2**30:.2f} GiB is free; free space, or cache fewer frames "
                                f"(replay --frame-stride)")
        resized = frames.info.details.get("resize", {}).get("method")
        mismatch = (f"warning: the frames were resized as {resized}, the checkpoint's prompt format is "
                    f"{self.config.prompt_format}: replay with --resize {self.config.prompt_format.trained_by}",
                    ) if resized and resized != self.config.prompt_format.trained_by else ()
        size = (f"{pairs} (frame, prefix) pairs x ({image_tokens} + ~{mean_tokens:.1f}) tokens"
                + (f" x {len(layers)} layers + 2 pooled x {facts.depth} layers" if layers else "") +
                f" x {facts.width} x {itemsize} B = {projected / 2**30:.2f} GiB projected, {free / 2**30:.1f} GiB free")
        return Plan(jobs, notes=(*mismatch, size),
                    facts={"backbone": backbone, "precision": self.precision,
                           "prompt_format": str(self.config.prompt_format),
                           "frames_resize": resized, "tokenizer": tokenizer.name, "width": facts.width,
                           "views": list(facts.views), "image_features": list(facts.image_features),
                           "image_tokens": image_tokens, "projected_bytes": projected,
                           "transforms": {"image": Chain((ModelInput(facts.image_resolution),)).describe()},
                           **({"layers": list(layers), "depth": facts.depth} if layers else {})})

    def stored_layers(self) -> tuple[int, ...]:
        """Recipe v2's stored layers (every one unless --layers names some); () under v1, which stores --layer."""
        if not self.config.recipe.mixes_layers:
            return ()
        depth = self.checkpoint.facts.depth
        outside = [k for k in self.config.layers if not 0 <= k < depth]
        if outside:
            raise ConfigError(f"--layers {','.join(map(str, outside))}: the backbone has layers 0..{depth - 1}")
        return tuple(sorted(set(self.config.layers))) or tuple(range(depth))

    def selected(self, prefixes) -> list[tuple[int, dict]]:
        """Per prefixes shard, (pairs cached, job work): with --splits, the episodes kept (`select`'s rule)."""
        import pyarrow.parquet as pq

        splits = parse_splits(self.config.splits)
        if not splits:
            return [(rows, {}) for rows in prefixes.rows_per_shard()]
        shards = [pq.read_table(f, columns=["episode", "suite", "task", "split"]).to_pylist() for f in prefixes.files]
        episodes = {(r["episode"], f"{r['suite']}/{r['task']}", r["split"]) for rows in shards for r in rows}
        kept = {e for e, _, _ in select(sorted(episodes), splits,
                                        lambda e: (e[1], e[2], int(e[0].rsplit("_", 1)[1])))}
        return [(sum(r["episode"] in kept for r in rows), {"episodes": sorted({r["episode"] for r in rows} & kept)})
                for rows in shards]

    def worker(self) -> Encoder:
        return Encoder(self.config, self.checkpoint)

    def run_one(self, job: Job, encoder: Encoder) -> ShardResult:
        import pyarrow.parquet as pq
        import torch
        from safetensors.torch import save_file

        prefix = encoder.get()
        (frames_file, _), (prefixes_file, _) = job.inputs.items()
        frames = pq.read_table(frames_file, columns=["frame_key", "split", "state",
                                                     *[f"{v}_image" for v in VIEWS]]).to_pylist()
        pairs = pq.read_table(prefixes_file, columns=["frame_key", "prefix_id", "prefix", "label"]).to_pylist()
        if "episodes" in job.work:  # --splits
            kept = set(job.work["episodes"])
            frames = [f for f in frames if f["frame_key"].rsplit("/", 1)[0] in kept]
            pairs = [p for p in pairs if p["frame_key"].rsplit("/", 1)[0] in kept]
        split_of = {f["frame_key"]: f["split"] for f in frames}
        backbone = job.work["backbone"]
        layers = self.stored_layers() or None
        images, langs, pooled, index, offset = [], [], [], [], 0
        for pair, h_img, h_lang, (a, e), *pools in encode_pairs(prefix, frames, pairs, self.config.batch_size, layers):
            index.append({"frame_key": pair["frame_key"], "prefix_id": pair["prefix_id"],
                          "split": split_of[pair["frame_key"]], "label": pair["label"], "shard": job.shard,
                          "row": len(images), "lang_offset": offset, "lang_len": e - a, "token_start": a,
                          "token_end": e, "layer": -1 if layers else self.config.layer, "backbone": backbone,
                          "prompt_format": str(self.config.prompt_format)})
            images.append(h_img.cpu() if layers is None else {k: h.cpu() for k, h in h_img.items()})
            langs.append(h_lang.cpu() if layers is None else {k: h.cpu() for k, h in h_lang.items()})
            pooled.append([p.cpu() for p in pools])
            offset += e - a
        if layers is None:
            tensors = stored_tensors(images, langs, prefix.width)
        else:
            tensors = {}
            for k in layers:
                tensors.update(stored_tensors([h[k] for h in images], [h[k] for h in langs], prefix.width, k))
            for i, key in enumerate((TENSOR_POOLED_IMAGE, TENSOR_POOLED_LANG)):
                tensors[key] = (torch.stack([p[i] for p in pooled]).contiguous() if pooled
                                else torch.zeros((0, prefix.depth, prefix.width)))
        tensors_file, index_file = paths.tensors_path(self.out, job.shard), paths.index_path(self.out, job.shard)
        provenance = canonical_json({"config": recorded(self.config), "backbone": backbone, "inputs": job.inputs,
                                     "fingerprint": job.fingerprint, "version": __version__})
        with atomic_path(tensors_file) as tmp:
            # one metadata key: safetensors writes its metadata map in a per-process random order
            save_file(tensors, str(tmp), metadata={"premover": provenance})
        with atomic_path(index_file) as tmp:
            pq.write_table(HIDDEN_INDEX.table(index, self.provenance(job)), tmp, compression="zstd")
        return self.result(job, len(index), [tensors_file, index_file], lang_tokens=offset,
                           bytes=tensors_file.stat().st_size, width=prefix.width,
                           dtype=str(next(iter(tensors.values())).dtype))

    def finish(self, results: list[ShardResult], run: Run) -> Report:
        pairs = sum(r.rows for r in results)
        total = sum(r.stats["bytes"] for r in results)
        dtypes = sorted({r.stats["dtype"] for r in results})
        return self.conclude(
            results, run,
            headline=f"{pairs} pairs in {len(results)} shards ({sum(r.skipped for r in results)} already done), "
                     f"{run.rate:.2f} samples/s; index: {self.out / 'index'}",
            info={**run.plan.facts, "dtype": dtypes[0] if len(dtypes) == 1 else dtypes},
            report={"pairs": pairs, "bytes": total, "bytes_per_sample": round(total / max(pairs, 1)),
                    "projected_bytes": run.plan.facts["projected_bytes"]})
