"""Streaming recognition of spoken audio: pocketsphinx (its en-us acoustic model, language model and dictionary, in
its wheel) fed the audio in chunks of `chunk_s` as a microphone would deliver them, its hypothesis read after
every chunk. A streaming recogniser revises: a partial hypothesis can change an earlier word or shrink, and every
change is kept with its time (the audio time at the end of the chunk that produced it). At the end, the final
words with their times in the audio (each word's end is its arrival: a recogniser emits a word once it has heard
it), and when each final word settled: the first partial from which every later hypothesis, the final one
included, holds it at its place.

The instructions' words pocketsphinx's dictionary lacks get pronunciations from PRONUNCIATIONS (CMU phones, checked
against every LIBERO and packaged VLA-Arena instruction in tests/test_speech.py).

faster-whisper (the revision's recogniser: large-v3, a CTranslate2 model folder a user holds, or a packaged model:
speech/whisper_models.py) is not a streaming decoder: it is run online, as the revision runs it on the robot,
re-transcribing the audio heard so far after every chunk (an instruction lasts seconds, so the buffer is all of
it). A word is committed by LocalAgreement-2, Whisper-Streaming's policy (Machacek et al. 2023, arXiv 2307.14743):
once two consecutive transcripts agree on it, and on every word before it past the words already committed; the
committed words are never taken back, and each time they grow they are a partial. The whole audio's transcript is
the final hypothesis, with the model's own word timestamps (it may differ from the committed words: a revision).
Its words are compared as the instructions' are: lower case, punctuation dropped.

Both recognisers time each decode (every chunk's, then the final pass's). On the audio clock (the default, the same
bytes run to run) a partial comes at the end of the audio that made it, as if decoding took no time. On the live
clock (`Recognition.live`) it comes when a recogniser decoding in real time on this machine would have given it: a
chunk is decoded once its audio has arrived and the decoder is free, taking what it took here, so a decoder slower
than speech falls further behind with every chunk, and the final hypothesis comes after its own pass."""

from __future__ import annotations

import enum
import functools
import re
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from premover_data.language.hypotheses import spoken_words, word_key
from premover_data.speech.synthesis import SAMPLE_RATE

# The benchmarks' instruction words cmudict-en-us lacks, in its phone set ("pocelain": VLA-Arena's spelling, once)
PRONUNCIATIONS = {"ramekin": "R AE M AH K IH N", "teapots": "T IY P AA T S", "pocelain": "P AO R S AH L AH N"}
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
    final_s: float = 0.0  # when the final hypothesis came: the audio's end (on the live clock: its pass's end)
    # each decode as measured here: (the audio time it was fed up to, its seconds), every chunk's then the final
    # pass's; not part of what was recognised, so two recognitions of the same audio compare equal
    decoded: tuple[tuple[float, float], ...] = field(default=(), compare=False)
    # on the live clock: (the audio time a chunk ends, when its decode ended), chunk by chunk; empty: the audio clock
    live_at: tuple[tuple[float, float], ...] = ()

    @property
    def text(self) -> str:
        return " ".join(w.word for w in self.words)

    def heard_at(self, audio_s: float) -> float:
        """When the recogniser had decoded the audio up to `audio_s`: that time on the audio clock; on the live
        clock, the end of the decode of the first chunk reaching it (past the last, the final pass's end)."""
        if not self.live_at:
            return audio_s
        return next((ready for end, ready in self.live_at if end >= audio_s - 1e-9), self.final_s)

    def live(self) -> Recognition:
        """This recognition on the live clock (the module's docstring): each partial when its chunk's decode ended,
        the final hypothesis when its pass did, each word's settling time read again from those; the words' spans
        stay where they are in the audio."""
        ready, latest = [], 0.0
        for fed, seconds in self.decoded:
            latest = max(latest, fed) + seconds  # its audio has arrived, and the decoder is free
            ready.append(latest)
        chunks = dict(zip((fed for fed, _ in self.decoded[:-1]), ready[:-1]))
        partials = tuple((chunks[t], text) for t, text in self.partials)
        history = [*partials, (ready[-1], self.text)]
        words = tuple(replace(w, settled_s=settled(history, i, w.word)) for i, w in enumerate(self.words))
        return replace(self, partials=partials, words=words, final_s=ready[-1], live_at=tuple(chunks.items()))

    def revisions(self) -> int:
        """Partials that changed or dropped a word the partial before held (growing alone is not a revision)."""
        count, before = 0, []
        for _, text in self.partials:
            now = text.split()
            count += now[:len(before)] != before[:len(now)] or len(now) < len(before)
            before = now
        return count


class Recogniser(enum.StrEnum):
    pocketsphinx = "pocketsphinx"  # offline, in its wheel: the default
    faster_whisper = "faster-whisper"  # a user's CTranslate2 model (`--whisper-model`): the revision's large-v3


class Clock(enum.StrEnum):
    audio = "audio"  # a partial at the end of the audio that made it: the same bytes run to run
    live = "live"  # when this machine, decoding in real time, would have given it (measured: Recognition.live)


class LanguageModel(enum.StrEnum):
    default = "default"  # pocketsphinx's own en-us model: any English
    instructions = "instructions"  # the benchmarks' instructions' trigrams (speech/language_model.py)


@functools.cache
def instructions_model() -> tuple[str, str]:
    """The instructions' language model as ARPA text and the dictionary of its words (cmudict's lines for them,
    PRONUNCIATIONS for the rest): built once per process, as every fresh decoder reads the same."""
    import pocketsphinx

    from premover_data.speech.language_model import arpa, benchmark_instructions

    sentences = benchmark_instructions()
    vocabulary = {w for s in sentences for w in s.split()}
    full = Path(pocketsphinx.get_model_path()) / "en-us" / "cmudict-en-us.dict"
    lines = [line for line in full.read_text().splitlines()  # the model's words alone: quicker to load
             if re.sub(r"\(\d+\)$", "", line.split(" ", 1)[0]) in vocabulary]
    lines += [f"{w} {p}" for w, p in PRONUNCIATIONS.items() if w in vocabulary]
    return arpa(sentences), "\n".join(lines) + "\n"


def decoder(language_model: LanguageModel = LanguageModel.default):
    """pocketsphinx's English decoder with `language_model`, its log silenced, PRONUNCIATIONS added where
    missing. A fresh one per utterance: its live cepstral mean adapts to what it has heard, so reusing one would
    make an instruction's recognition depend on the ones before it."""
    import os
    import tempfile

    from pocketsphinx import Decoder

    options = {"samprate": SAMPLE_RATE, "logfn": os.devnull}
    with tempfile.TemporaryDirectory() as folder:  # the decoder reads its files in when it is made
        if language_model is LanguageModel.instructions:
            options["lm"], options["dict"] = str(Path(folder) / "lm.arpa"), str(Path(folder) / "words.dict")
            model, words = instructions_model()
            Path(options["lm"]).write_text(model)
            Path(options["dict"]).write_text(words)
        d = Decoder(**options)
    for word, phones in PRONUNCIATIONS.items():
        if d.lookup_word(word) is None:
            d.add_word(word, phones, True)
    return d


def audio_of(pcm) -> np.ndarray:
    """`pcm` as the recognisers take it, mono 16-bit samples at SAMPLE_RATE; one line when it is not, or empty."""
    from premover_data.errors import ConfigError

    pcm = np.asarray(pcm)
    if pcm.ndim != 1 or pcm.dtype != np.int16:
        raise ConfigError(f"audio to recognise: {pcm.dtype} samples of shape {pcm.shape}, not mono 16-bit PCM "
                          f"(int16) at {SAMPLE_RATE} Hz")
    if not len(pcm):
        raise ConfigError("audio to recognise: no samples")
    return pcm


def recognise(pcm: np.ndarray, chunk_s: float = 0.1, language_model: LanguageModel = LanguageModel.default
              ) -> Recognition:
    """Stream `pcm` (int16 at SAMPLE_RATE) through a fresh recogniser in chunks of `chunk_s`."""
    pcm = audio_of(pcm)
    d = decoder(language_model)
    raw = np.ascontiguousarray(pcm, dtype=np.int16).tobytes()
    step = 2 * max(int(round(chunk_s * SAMPLE_RATE)), 1)
    partials, decoded, last = [], [], ""
    d.start_utt()
    for begin in range(0, len(raw), step):
        fed, started = min(begin + step, len(raw)) / 2 / SAMPLE_RATE, time.perf_counter()
        d.process_raw(raw[begin:begin + step], False, False)
        hypothesis = d.hyp()
        decoded.append((fed, time.perf_counter() - started))
        text = hypothesis.hypstr if hypothesis is not None else ""
        if text != last:
            partials.append((fed, text))
            last = text
    started = time.perf_counter()
    d.end_utt()
    rate = float(d.config["frate"])
    final = [(re.sub(r"\(\d+\)$", "", s.word), s.start_frame / rate, (s.end_frame + 1) / rate)
             for s in d.seg() if not FILLERS.match(s.word)]
    decoded.append((len(pcm) / SAMPLE_RATE, time.perf_counter() - started))
    return finished(pcm, partials, final, decoded)


def finished(pcm: np.ndarray, partials: list[tuple[float, str]], final: list[tuple[str, float, float]],
             decoded: list[tuple[float, float]]) -> Recognition:
    """The recognition of `pcm` on the audio clock from its partials, its final words (word, start, end) and its
    decodes' times: the ends kept inside the audio, each word's settling time from the partials."""
    end = len(pcm) / SAMPLE_RATE
    history = [*partials, (end, " ".join(w for w, _, _ in final))]
    words = tuple(Word(w, start, min(stop, end), settled(history, i, w)) for i, (w, start, stop) in enumerate(final))
    return Recognition(tuple(partials), words, end, tuple(decoded))


@functools.cache
def whisper(model: str):
    """A faster-whisper model (a user's CTranslate2 folder: model.bin, config.json, tokenizer.json; or a packaged
    model's name), on the CPU, loaded once per process; one line when it is neither, or faster-whisper is not
    installed."""
    from premover_data.errors import ConfigError
    from premover_data.speech.whisper_models import model_folder

    folder = model_folder(model)
    try:
        from faster_whisper import WhisperModel
    except ImportError:
        raise ConfigError("--recogniser faster-whisper: faster-whisper is not installed (pip install "
                          "'premover-data[whisper]'; scripts/setup.sh installs it)") from None
    return WhisperModel(str(folder), device="cpu", compute_type="float32", cpu_threads=1)


def transcribe(model, audio: np.ndarray, words: bool = False):
    """faster-whisper's English transcript of float audio, greedy and deterministic (no sampling fallback, no VAD,
    nothing carried between calls): its words, lower case without punctuation, with (start, end) where asked (the
    word alignment does not change what is decoded)."""
    segments, _ = model.transcribe(audio, language="en", task="transcribe", beam_size=1, temperature=0.0,
                                   condition_on_previous_text=False, vad_filter=False, word_timestamps=words,
                                   without_timestamps=True)
    out = []
    for segment in segments:
        if words:
            out += [(key, float(w.start), float(w.end)) for w in segment.words or () if (key := word_key(w.word))]
        else:
            out += [(key, 0.0, 0.0) for w in segment.text.split() if (key := word_key(w))]
    return out


AGREEMENT = 2  # LocalAgreement-n's n: the consecutive transcripts that must agree on a word to commit it


def committed(transcripts: list[list[str]], before: list[str], n: int = AGREEMENT) -> list[str]:
    """LocalAgreement-n: `before` (the words committed so far) and then the words past it on which the last `n`
    transcripts all agree, each at its place, up to the first they do not."""
    if len(transcripts) < n:
        return before
    tails = [t[len(before):] for t in transcripts[-n:]]
    agreed = []
    for words in zip(*tails):
        if len(set(words)) > 1:
            break
        agreed.append(words[0])
    return before + agreed


def recognise_whisper(pcm: np.ndarray, model: str, chunk_s: float = 0.5) -> Recognition:
    """Online faster-whisper over `pcm` (int16 at SAMPLE_RATE): the audio heard so far re-transcribed after every
    `chunk_s`, its words committed by LocalAgreement-2 (a partial each time they grow); the whole audio's
    transcript, word-timed, is the final hypothesis."""
    pcm = audio_of(pcm)
    recogniser = whisper(model)
    audio = np.asarray(pcm, dtype=np.float32) / 32768.0
    step = max(int(round(chunk_s * SAMPLE_RATE)), 1)
    partials, decoded, transcripts, words = [], [], [], []
    for end in range(step, len(audio) + step, step):
        heard, started = min(end, len(audio)), time.perf_counter()
        transcripts.append([w for w, _, _ in transcribe(recogniser, audio[:heard])])
        grown = committed(transcripts, words)
        decoded.append((heard / SAMPLE_RATE, time.perf_counter() - started))
        if len(grown) > len(words):
            words = grown
            partials.append((heard / SAMPLE_RATE, " ".join(words)))
    started = time.perf_counter()
    final = transcribe(recogniser, audio, words=True)
    decoded.append((len(audio) / SAMPLE_RATE, time.perf_counter() - started))
    return finished(pcm, partials, final, decoded)


def settled(history: list[tuple[float, str]], index: int, word: str) -> float:
    """The time of the first hypothesis from which every later one holds `word` at `index`."""
    at = history[-1][0]
    for time, text in reversed(history):
        said = text.split()
        if len(said) <= index or said[index] != word:
            break
        at = time
    return at


def said_times(pcm: np.ndarray, words: list[str]) -> list[float] | None:
    """When each of `words` had been said in `pcm`: its end, by pocketsphinx's forced alignment of the audio to the
    words (its English acoustic model told what was said, so apart from any recogniser's guesses); None where the
    aligner cannot place every word."""
    d = decoder()
    said = [word_key(w) for w in words]
    d.set_align_text(" ".join(said))
    d.start_utt()
    d.process_raw(np.ascontiguousarray(audio_of(pcm)).tobytes(), False, True)
    d.end_utt()
    rate = float(d.config["frate"])
    placed = [(re.sub(r"\(\d+\)$", "", s.word), (s.end_frame + 1) / rate) for s in d.seg() or ()
              if not FILLERS.match(s.word)]
    if [w for w, _ in placed] != said:
        return None
    return [min(end, len(pcm) / SAMPLE_RATE) for _, end in placed]


def stream_error_rate(reference: list[str], said_s: list[float], partials) -> float:
    """The live stream's word error rate as a gate sees it: the mean, over its partials (time, text), of each one's
    against the words said by its time (`said_s`: each word's end); no partial: 1."""
    import bisect

    if not partials:
        return 1.0
    return float(np.mean([word_error_rate(" ".join(reference[:bisect.bisect_right(said_s, t + 1e-9)]), text)
                          for t, text in partials]))


def word_error_rate(reference: str, hypothesis: str) -> float:
    """jiwer's word error rate over the texts' `spoken_words` (case and punctuation aside, as hypotheses and
    schedules compare them)."""
    import jiwer

    said, heard = " ".join(spoken_words(reference)), " ".join(spoken_words(hypothesis))
    return float(jiwer.wer(said, heard)) if said else float(bool(heard))


def arrivals(reference: list[str], recognition: Recognition, end_s: float) -> list[float]:
    """Each reference word's arrival, from the final hypothesis aligned to it by jiwer (its word-level edit
    alignment): a word recognised, rightly or not, arrives at its recognised word's end (on the live clock, once
    the decoder had reached it); a word the recogniser dropped at the next recognised one's (`end_s` after the last:
    the final hypothesis's time); then made non-decreasing, since a word can only be shown after the ones before
    it."""
    import jiwer

    times: list[float | None] = [None] * len(reference)
    said = [w.word for w in recognition.words]
    if reference and said:
        ref = [word_key(w) or "_" for w in reference]
        for chunk in jiwer.process_words(" ".join(ref), " ".join(said)).alignments[0]:
            if chunk.type in ("equal", "substitute"):
                for k in range(chunk.ref_end_idx - chunk.ref_start_idx):
                    heard = recognition.words[chunk.hyp_start_idx + k]
                    times[chunk.ref_start_idx + k] = recognition.heard_at(heard.end_s)
    following = end_s
    for i in reversed(range(len(times))):
        times[i] = following = following if times[i] is None else times[i]
    out, latest = [], 0.0
    for t in times:
        latest = max(latest, t)
        out.append(latest)
    return out
