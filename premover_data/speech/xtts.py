"""XTTS-v2 (coqui-tts), the revision's synthesiser, from a model folder a user holds (`--xtts-model`: coqui's
release, config.json, model.pth, vocab.json, and speakers_xtts.pth for its named voices). The voice (`--voice`) is
one of those speakers, or a reference recording to clone (a mono 16-bit WAV file, at least 3 s, read here rather
than through torchaudio's FFmpeg loader). XTTS samples its speech tokens: every utterance is drawn under the same
seed on one torch thread, so the same text, voice and speed give the same samples on any machine with the same
libraries. Its `speed` is the rate control that synthesis.py corrects toward the target rate, and resamples its
24 kHz audio to the recogniser's 16 kHz."""

from __future__ import annotations

import functools
import wave
from pathlib import Path

import numpy as np

from premover_data.errors import ConfigError

XTTS_RATE = 24_000  # the model's output
REFERENCE_RATE = 22_050  # what its conditioning encoders take
MODEL_FILES = ("config.json", "model.pth", "vocab.json")
SEED = 0


def model_files(folder: str) -> list[Path]:
    """The files of an XTTS model folder that make its speech (speakers_xtts.pth where it has one)."""
    return [Path(folder) / n for n in (*MODEL_FILES, "speakers_xtts.pth") if (Path(folder) / n).is_file()]


@functools.cache
def model(folder: str):
    """The XTTS model in `folder`, on the CPU, loaded once per process; one line when it is not one, or coqui-tts
    is not installed."""
    missing = [n for n in MODEL_FILES if not (Path(folder) / n).is_file()]
    if missing:
        raise ConfigError(f"--xtts-model {folder}: not an XTTS model folder (no {', '.join(missing)}): coqui's "
                          f"XTTS-v2 release holds them")
    try:
        from TTS.tts.configs.xtts_config import XttsConfig
        from TTS.tts.models.xtts import Xtts
    except ImportError as exc:
        raise ConfigError(f"--engine xtts: coqui-tts is not importable ({exc}; pip install 'premover-data[xtts]', "
                          f"scripts/setup.sh installs it)") from None
    config = XttsConfig()
    config.load_json(str(Path(folder) / "config.json"))
    xtts = Xtts(config)
    xtts.load_checkpoint(config, checkpoint_dir=folder, eval=True)
    return xtts


def read_wav(path: Path):
    """A mono 16-bit WAV file as a float tensor (1 x samples) at REFERENCE_RATE."""
    import torch
    import torchaudio

    try:
        with wave.open(str(path)) as w:
            rate, channels, width = w.getframerate(), w.getnchannels(), w.getsampwidth()
            pcm = np.frombuffer(w.readframes(w.getnframes()), dtype=np.int16)
    except (OSError, wave.Error, EOFError) as exc:
        raise ConfigError(f"--voice {path}: not a WAV file ({exc})") from None
    if channels != 1 or width != 2:
        raise ConfigError(f"--voice {path}: {channels} channels of {8 * width} bits, not mono 16-bit")
    audio = torch.as_tensor(pcm.astype(np.float32) / 32768.0)[None]
    return audio if rate == REFERENCE_RATE else torchaudio.functional.resample(audio, rate, REFERENCE_RATE)


def conditioning(xtts, folder: str, voice: str):
    """(GPT conditioning latents, speaker embedding) of a named speaker of the model, or of a reference WAV."""
    import torch

    speakers = xtts.speaker_manager.speakers if xtts.speaker_manager is not None else {}
    if voice in speakers:
        entry = speakers[voice]
        return entry["gpt_cond_latent"], entry["speaker_embedding"]
    if not voice.lower().endswith(".wav") or not Path(voice).is_file():
        named = ", ".join(sorted(speakers)[:5]) + (", ..." if len(speakers) > 5 else "")
        raise ConfigError(f"--voice {voice or '(none)'}: XTTS speaks as a speaker of {folder}/speakers_xtts.pth "
                          f"({named or 'none'}) or clones a reference .wav file")
    audio = read_wav(Path(voice))
    if audio.shape[-1] < 3 * REFERENCE_RATE:
        raise ConfigError(f"--voice {voice}: {audio.shape[-1] / REFERENCE_RATE:.1f} s; XTTS clones from 3 s or more")
    with torch.no_grad():
        return (xtts.get_gpt_cond_latents(audio, REFERENCE_RATE), xtts.get_speaker_embedding(audio, REFERENCE_RATE))


def speak_xtts(text: str, folder: str, voice: str, speed: float) -> np.ndarray:
    """`text` spoken by XTTS as `voice` at `speed`, as int16 PCM at XTTS_RATE."""
    import torch

    from premover_data.executors.threads import torch_threads

    xtts = model(folder)
    with torch_threads(1), torch.no_grad():
        latent, speaker = conditioning(xtts, folder, voice)
        torch.manual_seed(SEED)
        out = xtts.inference(text, "en", latent, speaker, speed=speed, enable_text_splitting=False)
    return np.round(np.clip(np.asarray(out["wav"], dtype=np.float64), -1.0, 1.0) * 32767).astype(np.int16)
