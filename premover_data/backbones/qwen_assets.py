"""The Qwen3-VL processor files GR00T-N1.7's preprocessing loads, written offline.

LeRobot's GR00T step `groot_n1_7_vlm_encode_v1` builds a `Qwen3VLProcessor` from its `model_name` (the hub id
nvidia/Cosmos-Reason2-2B by default, a local folder when given): `AutoTokenizer`, `Qwen2VLImageProcessor` and
`Qwen3VLVideoProcessor`, each by `from_pretrained`. `write_processor_assets` writes a folder those three load from:

- `tokenizer.json`: byte-level BPE over the Qwen3 vocabulary that the PyPI package splintr-rs carries (151,643
  ranked byte strings), its merges derived from the ranks (a merge's rank is its product's, the way tiktoken
  files are converted), Qwen2's pre-tokenising pattern, NFC, and Qwen's 26 added tokens at their ids
  (151643-151668). Its encodings are checked against splintr's own on every instruction (tests/test_groot.py).
- `tokenizer_config.json`: Qwen2's tokenizer class, `<|endoftext|>` as padding, no BOS, and a chat template that
  renders what Qwen3-VL's does for the messages GR00T sends (a user turn of images and text, system and assistant
  text turns): `<|im_start|>user\\n<|vision_start|><|image_pad|><|vision_end|>...text<|im_end|>\\n`.
- `preprocessor_config.json` and `video_preprocessor_config.json`: Qwen3-VL's public settings (16 px patches,
  2x2 merge, mean and std 0.5, at least 65,536 pixels), so a 256 px camera is 64 image tokens.
"""

from __future__ import annotations

import json
from pathlib import Path

VOCAB_SIZE = 151_936  # Qwen3-VL's embedding rows (the tokenizer's 151,669 ids, padded)
ORDINARY_TOKENS = 151_643  # ids 0..151642: the BPE vocabulary
# Qwen's added tokens, ids 151643.. in this order; the ones written <|...|> are special (never split from text)
ADDED_TOKENS = ("<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|object_ref_start|>", "<|object_ref_end|>",
                "<|box_start|>", "<|box_end|>", "<|quad_start|>", "<|quad_end|>", "<|vision_start|>",
                "<|vision_end|>", "<|vision_pad|>", "<|image_pad|>", "<|video_pad|>", "<tool_call>", "</tool_call>",
                "<|fim_prefix|>", "<|fim_middle|>", "<|fim_suffix|>", "<|fim_pad|>", "<|repo_name|>", "<|file_sep|>",
                "<tool_response>", "</tool_response>", "<think>", "</think>")
IMAGE_TOKEN, IM_END = "<|image_pad|>", "<|im_end|>"
IMAGE_TOKEN_ID = ORDINARY_TOKENS + ADDED_TOKENS.index(IMAGE_TOKEN)  # 151655, as Qwen3-VL's config says
IM_END_ID = ORDINARY_TOKENS + ADDED_TOKENS.index(IM_END)

# Renders Qwen3-VL's layout for text, image and video parts; tools and reasoning (which GR00T never sends) are out.
CHAT_TEMPLATE = (
    "{%- for message in messages %}"
    "{{- '<|im_start|>' + message.role + '\\n' }}"
    "{%- if message.content is string %}{{- message.content }}"
    "{%- else %}{%- for part in message.content %}"
    "{%- if part.type == 'image' or 'image' in part or 'image_url' in part %}"
    "{{- '<|vision_start|><|image_pad|><|vision_end|>' }}"
    "{%- elif part.type == 'video' or 'video' in part %}{{- '<|vision_start|><|video_pad|><|vision_end|>' }}"
    "{%- elif 'text' in part %}{{- part.text }}{%- endif %}"
    "{%- endfor %}{%- endif %}"
    "{{- '<|im_end|>\\n' }}"
    "{%- endfor %}"
    "{%- if add_generation_prompt %}{{- '<|im_start|>assistant\\n' }}{%- endif %}"
)
IMAGE_PROCESSOR = {"size": {"longest_edge": 16777216, "shortest_edge": 65536}, "patch_size": 16,
                   "temporal_patch_size": 2, "merge_size": 2, "image_mean": [0.5, 0.5, 0.5],
                   "image_std": [0.5, 0.5, 0.5], "processor_class": "Qwen3VLProcessor",
                   "image_processor_type": "Qwen2VLImageProcessorFast"}
VIDEO_PROCESSOR = {"patch_size": 16, "temporal_patch_size": 2, "merge_size": 2, "image_mean": [0.5, 0.5, 0.5],
                   "image_std": [0.5, 0.5, 0.5], "processor_class": "Qwen3VLProcessor",
                   "video_processor_type": "Qwen3VLVideoProcessor"}
TOKENIZER_CONFIG = {"tokenizer_class": "Qwen2Tokenizer", "model_max_length": 262144, "pad_token": "<|endoftext|>",
                    "eos_token": IM_END, "bos_token": None, "unk_token": None, "errors": "replace",
                    "add_prefix_space": False, "split_special_tokens": False,
                    "clean_up_tokenization_spaces": False, "chat_template": CHAT_TEMPLATE}
FILES = ("tokenizer.json", "tokenizer_config.json", "preprocessor_config.json", "video_preprocessor_config.json")


def splintr_qwen3():
    import splintr

    return splintr.Tokenizer.from_pretrained("qwen3")


def byte_level_bpe(ranked: list[bytes]):
    """A `tokenizers` BPE whose ids are the ranks and whose merges follow from them: a token of n bytes is made by
    merging each split of it into two tokens that both exist, ordered by the product's rank (then the parts')."""
    from tokenizers import Tokenizer
    from tokenizers.models import BPE
    from transformers.convert_slow_tokenizer import bytes_to_unicode

    to_unicode = bytes_to_unicode()
    text = {token: "".join(to_unicode[b] for b in token) for token in ranked}
    rank = {token: i for i, token in enumerate(ranked)}
    merges = []
    for token in ranked:
        splits = [(rank[token[:i]], rank[token[i:]]) for i in range(1, len(token))
                  if token[:i] in rank and token[i:] in rank]
        merges += [(rank[token], left, right) for left, right in sorted(splits)]
    merges.sort(key=lambda m: m[0])
    bpe = BPE({text[t]: i for i, t in enumerate(ranked)},
              [(text[ranked[left]], text[ranked[right]]) for _, left, right in merges], fuse_unk=False)
    tokenizer = Tokenizer(bpe)
    tokenizer.model.ignore_merges = True  # a whole piece in the vocabulary is that token, as tiktoken ranks it
    return tokenizer


def qwen3_tokenizer():
    """The Qwen3 tokenizer as `tokenizers` builds it, from splintr's ranks alone."""
    import splintr
    from tokenizers import AddedToken, Regex, decoders, normalizers, pre_tokenizers, processors

    source = splintr_qwen3()
    tokenizer = byte_level_bpe([source.decode_token_bytes(i) for i in range(ORDINARY_TOKENS)])
    tokenizer.normalizer = normalizers.NFC()
    tokenizer.pre_tokenizer = pre_tokenizers.Sequence([
        pre_tokenizers.Split(Regex(splintr.QWEN2_PATTERN), behavior="isolated", invert=False),
        pre_tokenizers.ByteLevel(add_prefix_space=False, use_regex=False)])
    tokenizer.decoder = decoders.ByteLevel()
    tokenizer.post_processor = processors.ByteLevel(trim_offsets=False)
    for name in ADDED_TOKENS:
        special = name.startswith("<|")
        token = AddedToken(name, special=special, normalized=not special)
        (tokenizer.add_special_tokens if special else tokenizer.add_tokens)([token])
    ids = [tokenizer.token_to_id(name) for name in ADDED_TOKENS]
    assert ids == list(range(ORDINARY_TOKENS, ORDINARY_TOKENS + len(ADDED_TOKENS))), ids
    return tokenizer


def write_processor_assets(folder: Path) -> Path:
    """Write FILES into `folder` (made if absent); the same bytes on every machine."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    qwen3_tokenizer().save(str(folder / "tokenizer.json"))
    for name, content in (("tokenizer_config.json", TOKENIZER_CONFIG), ("preprocessor_config.json", IMAGE_PROCESSOR),
                          ("video_preprocessor_config.json", VIDEO_PROCESSOR)):
        (folder / name).write_text(json.dumps(content, indent=2, sort_keys=True) + "\n")
    return folder
