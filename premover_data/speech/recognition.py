"""Streaming recognition of spoken audio: pocketsphinx (its en-us acoustic model, language model and dictionary, in
its wheel) fed the audio in chunks of `chunk_s` as a microphone would deliver them, its hypothesis read after
every chunk. A streaming recogniser revises: a partial hypothesis can change an earlier word or shrink, and every
change is kept with its time (the audio time at the end of the chunk that produced it). At the end, the final
words with their times in the audio (each word's end is its arrival: a recogniser emits a word once it has heard
it), and when each final word settled: the first partial from which every later hypothesis, the final one
included, holds it at its place.

The instructions' words pocketsphinx's dictionary lacks get pronunciations from PRONUNCIATIONS (CMU phones, checked
against every LIBERO and packaged VLA-Arena instruction in tests/test_speech.py)."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from premover_data.speech.synthesis import SAMPLE_RATE

# The benchmarks' instruction words cmudict-en-us lacks, in its phone set
PRONUNCIATIONS = {"ramekin": "R AE M AH K IH N", "teapots": "T IY P AA T S"}
FILLERS = re.compile(r"^(<s>|</s>|<sil>|\[.*\])$")


@dataclass(frozen=True)
class Word:
    word: str
    start_s: float
    end_s: float  # its arrival
    settled_s: float  # the first partial from which it stayed in place


@dataclass(frozen=True)
class Recognition:
    partials: tuple[tuple[float, str], ...]  # (time, hypothesis) at every change, in order
    words: tuple[Word, ...]  # the final hypothesis
    frames_per_s: int

    @property
    def text(self) -> str:
        return " ".join(w.word for w in self.words)

    def revisions(self) -> int:
        """Partials that changed or dropped a word the partial before held (growing alone is not a revision)."""
        count, before = 0, []
        for _, text in self.partials:
            now = text.split()
            count += now[:len(before)] != before[:len(now)] or len(now) < len(before)
            before = now
        return count


def decoder():
    """pocketsphinx's default English decoder, its log silenced, PRONUNCIATIONS added where missing."""
    from pocketsphinx import Decoder

    d = Decoder(samprate=SAMPLE_RATE, logfn="/dev/null")
    for word, phones in PRONUNCIATIONS.items():
        if d.lookup_word(word) is None:
            d.add_word(word, phones, True)
    return d


def recognise(pcm: np.ndarray, chunk_s: float = 0.1, engine=None) -> Recognition:
    """Stream `pcm` (int16 at SAMPLE_RATE) through the recogniser in chunks of `chunk_s`."""
    d = engine or decoder()
    raw = np.ascontiguousarray(pcm, dtype=np.int16).tobytes()
    step = 2 * max(int(round(chunk_s * SAMPLE_RATE)), 1)
    partials, last = [], ""
    d.start_utt()
    for begin in range(0, len(raw), step):
        d.process_raw(raw[begin:begin + step], False, False)
        text = d.hyp().hypstr if d.hyp() is not None else ""
        if text != last:
            partials.append((min(begin + step, len(raw)) / 2 / SAMPLE_RATE, text))
            last = text
    d.end_utt()
    rate = int(d.config["frate"])
    final = [(re.sub(r"\(\d+\)$", "", s.word), s.start_frame / rate, (s.end_frame + 1) / rate)
             for s in d.seg() if not FILLERS.match(s.word)]
    end = len(pcm) / SAMPLE_RATE
    history = [*partials, (end, " ".join(w for w, _, _ in final))]
    words = tuple(Word(w, start, min(stop, end), settled(history, i, w)) for i, (w, start, stop) in enumerate(final))
    return Recognition(tuple(partials), words, rate)


def settled(history: list[tuple[float, str]], index: int, word: str) -> float:
    """The time of the first hypothesis from which every later one holds `word` at `index`."""
    at = history[-1][0]
    for time, text in reversed(history):
        said = text.split()
        if len(said) <= index or said[index] != word:
            break
        at = time
    return at


def word_error_rate(reference: str, hypothesis: str) -> float:
    """jiwer's word error rate, case and punctuation aside."""
    import jiwer

    def norm(text: str) -> str:
        return " ".join(re.sub(r"[^\w' ]", " ", text.lower()).split())

    return float(jiwer.wer(norm(reference), norm(hypothesis))) if norm(reference) else float(bool(norm(hypothesis)))
