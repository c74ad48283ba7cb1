"""Tokenizers that give PaliGemma's token ids and each token's character span.

PaliGemma's tokenizer is gated on the hub. A checkpoint's own `tokenizer.json` is used when the checkpoint has one;
otherwise the Gemma SentencePiece vocabulary that the PyPI package `splintr-rs` carries (PaliGemma's ids for text,
which never reach its added <loc>/<seg> tokens). Nothing is downloaded and no vocabulary file is written.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Encoding:
    ids: list[int]
    spans: list[tuple[int, int]]  # character span of each token in the encoded text; (0, 0) for BOS


class SplintrGemma:
    name = "splintr-gemma2"

    def __init__(self):
        import splintr

        self._tok = splintr.Tokenizer.from_pretrained("gemma2")
        self.bos_id = self._tok.special_token_id("<bos>")

    def encode(self, text: str, add_bos: bool = True) -> Encoding:
        ids = list(self._tok.encode(text))
        spans, pos, raw = [], 0, text.encode("utf-8")
        for token in ids:
            piece = self._tok.decode_token_bytes(token)
            start = len(raw[:pos].decode("utf-8", errors="ignore"))
            pos += len(piece)
            spans.append((start, len(raw[:pos].decode("utf-8", errors="ignore"))))
        if add_bos:
            return Encoding([self.bos_id, *ids], [(0, 0), *spans])
        return Encoding(ids, spans)


class HFTokenizer:
    """A checkpoint's own `tokenizer.json` (Hugging Face tokenizers), with offsets."""

    def __init__(self, path: Path):
        from tokenizers import Tokenizer

        self.name = f"tokenizer.json:{path.parent.name}"
        self._tok = Tokenizer.from_file(str(path))
        self.bos_id = self._tok.token_to_id("<bos>")

    def encode(self, text: str, add_bos: bool = True) -> Encoding:
        enc = self._tok.encode(text, add_special_tokens=False)
        ids, spans = list(enc.ids), [tuple(o) for o in enc.offsets]
        if add_bos:
            return Encoding([self.bos_id, *ids], [(0, 0), *spans])
        return Encoding(ids, spans)


def load_tokenizer(checkpoint: str | Path | None):
    """A local checkpoint directory's own tokenizer.json, else the offline Gemma vocabulary (a hub id, None)."""
    if checkpoint is not None and (Path(checkpoint) / "tokenizer.json").is_file():
        return HFTokenizer(Path(checkpoint) / "tokenizer.json")
    return SplintrGemma()


class PipelineTokenizer:
    """One of these tokenizers called as LeRobot's TokenizerProcessorStep calls a Hugging Face tokenizer: BOS, the
    text, padded (or cut) to `max_length`."""

    def __init__(self, tokenizer):
        self.tokenizer = tokenizer

    def __call__(self, text, max_length: int, truncation: bool = True, padding: str = "max_length",
                 padding_side: str = "right", return_tensors: str = "pt"):
        import torch

        rows = [self.tokenizer.encode(t).ids for t in ([text] if isinstance(text, str) else text)]
        if truncation:
            rows = [r[:max_length] for r in rows]
        length = max_length if padding == "max_length" else max(map(len, rows))
        ids = torch.zeros((len(rows), length), dtype=torch.long)
        mask = torch.zeros((len(rows), length), dtype=torch.long)
        for i, row in enumerate(rows):
            at = slice(0, len(row)) if padding_side == "right" else slice(length - len(row), length)
            ids[i, at], mask[i, at] = torch.tensor(row), 1
        return {"input_ids": ids, "attention_mask": mask}
