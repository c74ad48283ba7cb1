"""Tiny demo files for tests: synthesized in a real LIBERO scene once per session, then corrupted or re-laid
into the other supported layouts with h5py alone."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np

SUITE = "libero_spatial"
TASK = "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate"
ARENA_SUITE, ARENA_LEVEL = "safety_static_obstacles", "level_1"
ARENA_TASK = "pick_the_apple_and_place_it_on_the_bowl_1"


def synth_config(**overrides):
    from premover_data.stages.demos import DemosConfig

    base = dict(suites=(SUITE,), tasks=(0,), demos_per_task=2, steps=40, seed=0)
    return DemosConfig(**{**base, **overrides})


def make_demo_dir(out: Path, **overrides) -> Path:
    """Synthesize the test task into `out`; returns the demo file."""
    from premover_data.stages.demos import synthesize_task, task_file

    synthesize_task(SUITE, 0, synth_config(**overrides), out)
    return task_file(out, SUITE, TASK)


def copy_file(src: Path, dst: Path) -> Path:
    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)
    return dst


def to_raw_layout(src: Path, dst: Path) -> Path:
    """LIBERO's raw collection layout: data attrs env/env_info/problem_info/bddl_*, per demo states, actions,
    model_file; no obs."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(src, "r") as f, h5py.File(dst, "w") as g:
        data = g.create_group("data")
        for key in ("problem_info", "bddl_file_name", "bddl_file_content"):
            data.attrs[key] = f["data"].attrs[key]
        data.attrs["env"] = f["data"].attrs["env_name"]
        data.attrs["env_info"] = json.dumps(json.loads(f["data"].attrs["env_args"])["env_kwargs"])
        for key in f["data"]:
            demo = data.create_group(key)
            demo.create_dataset("states", data=f["data"][key]["states"][()])
            demo.create_dataset("actions", data=f["data"][key]["actions"][()])
            demo.attrs["model_file"] = f["data"][key].attrs["model_file"]
    return dst


def to_noops_layout(src: Path, root: Path) -> Path:
    """VLA-Arena's regenerated no-noops layout at `<root>/<suite>/level_<n>/<task>_demo.hdf5`."""
    dst = root / ARENA_SUITE / ARENA_LEVEL / f"{ARENA_TASK}_demo.hdf5"
    dst.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(src, "r") as f, h5py.File(dst, "w") as g:
        data = g.create_group("data")
        data.attrs["camera_names"] = ["agentview", "robot0_eye_in_hand"]
        for key in f["data"]:
            s = f["data"][key]
            demo = data.create_group(key)
            n = s["states"].shape[0]
            for name in ("states", "actions", "robot_states", "rewards", "dones"):
                demo.create_dataset(name, data=s[name][()])
            demo.create_dataset("language_instruction", data=np.array([b"Pick the apple and place it on the bowl"] * n))
            obs = demo.create_group("obs")
            obs.create_dataset("agentview_rgb", data=s["obs/agentview_rgb"][()])
            obs.create_dataset("robot0_eye_in_hand_rgb", data=s["obs/eye_in_hand_rgb"][()])
            demo.attrs["actions_removed"] = 0
            demo.attrs["noops_kept_after_transitions"] = 4
    return dst


def robosuite_observation(tmp_path: Path, state: int = 2, seed: int = 3):
    """The test task in robosuite's own LIBERO environment at one of its packaged initial states, cameras at 256 px
    with instance segmentation: (robosuite's observation, its instance names, the state as a one-step `Demo` with
    the environment's own model XML, the task's BDDL spec)."""
    from premover_data.sim.libero_env import make_env
    from premover_data.sources import libero as libero_source
    from premover_data.sources.bddl import read_bddl
    from premover_data.sources.demo import Demo, Layout

    bddl_file = libero_source.bddl_path(SUITE, TASK)
    env = make_env(bddl_file, camera_size=256, segmentation="instance")
    try:
        np.random.seed(seed)
        env.reset()
        obs = env.set_init_state(libero_source.init_states(SUITE, TASK)[state])
        xml = env.env.sim.model.get_xml()
        instance_names = list(env.env.model.instances_to_ids)
        flat = env.env.sim.get_state().flatten()
    finally:
        env.close()
    demo = Demo(path=tmp_path / "x.hdf5", layout=Layout.LIBERO, benchmark="libero", suite=SUITE, task=TASK,
                demo_key="demo_0", demo_index=0, instruction="x", bddl_language=None, stored_instruction=None,
                bddl=bddl_file.read_text(), states=flat[None], actions=np.zeros((1, 7)), model_xml=xml)
    return obs, instance_names, demo, read_bddl(bddl_file)


def fast_replay_config():
    """Every 8th step, 2 fidelity frames, one demo per shard: the tests' replay."""
    from premover_data.stages.replay import ReplayConfig

    return ReplayConfig(frame_stride=8, fidelity_frames=2, demos_per_shard=1)


def make_tiny_whisper(out: Path, words: list[str]) -> Path:
    """A faster-whisper model of Whisper's exact design (CTranslate2's conversion of transformers' Whisper) at a
    tiny size with random weights, made here: what the real loading and decoding code runs on, offline (no model
    is downloaded). Its tokenizer is byte-level BPE with `words` as whole-word tokens and Whisper's special tokens;
    the byte tokens' embeddings are zero and the words' scaled up, so that it confidently says words (which, at
    random, is all it can do). Returns the CTranslate2 folder."""
    import ctranslate2
    import torch
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers
    from transformers import (WhisperConfig, WhisperFeatureExtractor, WhisperForConditionalGeneration,
                              WhisperTokenizerFast)

    hf = out / "transformers"
    hf.mkdir(parents=True, exist_ok=True)
    vocab = {c: i for i, c in enumerate(sorted(pre_tokenizers.ByteLevel.alphabet()))}
    for word in words:
        vocab["\u0120" + word] = len(vocab)  # "Ġword": the word after a space
    specials = ["<|endoftext|>", "<|startoftranscript|>", "<|en|>", "<|translate|>", "<|transcribe|>",
                "<|startoflm|>", "<|startofprev|>", "<|nospeech|>", "<|notimestamps|>",
                *(f"<|{i * 0.02:.2f}|>" for i in range(1501))]
    tokenizer = Tokenizer(models.BPE(vocab=vocab, merges=[]))
    tokenizer.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tokenizer.decoder = decoders.ByteLevel()
    tokenizer.add_special_tokens(specials)
    tokenizer.save(str(hf / "tokenizer.json"))
    (hf / "vocab.json").write_text(json.dumps(vocab))
    (hf / "merges.txt").write_text("#version: 0.2\n")
    WhisperTokenizerFast(tokenizer_file=str(hf / "tokenizer.json"), vocab_file=str(hf / "vocab.json"),
                         merges_file=str(hf / "merges.txt")).save_pretrained(hf)
    ids = {s: tokenizer.token_to_id(s) for s in specials[:9]}
    config = WhisperConfig(vocab_size=tokenizer.get_vocab_size(), num_mel_bins=80, encoder_layers=1,
                           decoder_layers=1, encoder_attention_heads=2, decoder_attention_heads=2, d_model=64,
                           encoder_ffn_dim=128, decoder_ffn_dim=128, max_source_positions=1500,
                           max_target_positions=448, decoder_start_token_id=ids["<|startoftranscript|>"],
                           eos_token_id=ids["<|endoftext|>"], pad_token_id=ids["<|endoftext|>"],
                           bos_token_id=ids["<|endoftext|>"], suppress_tokens=[], begin_suppress_tokens=[])
    torch.manual_seed(0)
    model = WhisperForConditionalGeneration(config)
    with torch.no_grad():
        model.model.decoder.embed_tokens.weight[:256] = 0
        model.model.decoder.embed_tokens.weight[256:256 + len(words)] *= 30
    generation = model.generation_config
    generation.lang_to_id = {"<|en|>": ids["<|en|>"]}
    generation.task_to_id = {"transcribe": ids["<|transcribe|>"], "translate": ids["<|translate|>"]}
    generation.no_timestamps_token_id, generation.is_multilingual = ids["<|notimestamps|>"], True
    generation.alignment_heads = [[0, 0], [0, 1]]
    model.save_pretrained(hf)
    WhisperFeatureExtractor(feature_size=80).save_pretrained(hf)
    ctranslate2.converters.TransformersConverter(
        str(hf), copy_files=["tokenizer.json", "preprocessor_config.json"]).convert(str(out / "ct2"), force=True)
    return out / "ct2"


def make_tiny_xtts(out: Path, speaker: str = "tiny") -> Path:
    """An XTTS-v2 model folder of coqui's release layout (config.json, model.pth, vocab.json, speakers_xtts.pth) at
    a tiny size with random weights, made here: what speech/xtts.py's real loading and inference run on, offline.
    A one-layer GPT of 64 channels, a character vocabulary, its speech-token budget cut to 200; the HiFi-GAN decoder
    and speaker encoder at their own sizes; one speaker, `speaker`, conditioned on seeded noise. Returns the
    folder."""
    import torch
    from tokenizers import Tokenizer, models, pre_tokenizers
    from TTS.tts.configs.xtts_config import XttsConfig
    from TTS.tts.layers.xtts.tokenizer import VoiceBpeTokenizer
    from TTS.tts.models.xtts import Xtts, XttsArgs

    out.mkdir(parents=True, exist_ok=True)
    vocab = {"[STOP]": 0, "[UNK]": 1, "[SPACE]": 2, "[START]": 3, "[en]": 4}
    for c in "abcdefghijklmnopqrstuvwxyz'":
        vocab[c] = len(vocab)
    tokenizer = Tokenizer(models.WordLevel(vocab=vocab, unk_token="[UNK]"))
    tokenizer.pre_tokenizer = pre_tokenizers.Split("", "isolated")
    tokenizer.save(str(out / "vocab.json"))
    args = XttsArgs(gpt_layers=1, gpt_n_model_channels=64, gpt_n_heads=2, tokenizer_file=str(out / "vocab.json"),
                    gpt_number_text_tokens=len(vocab), gpt_start_text_token=3, gpt_stop_text_token=0,
                    gpt_max_audio_tokens=200, decoder_input_dim=64)
    config = XttsConfig(model_args=args)
    torch.manual_seed(0)
    model = Xtts(config)
    model.tokenizer = VoiceBpeTokenizer(str(out / "vocab.json"))
    model.init_models()
    model.eval()
    torch.save({"model": model.state_dict()}, out / "model.pth")
    config.save_json(str(out / "config.json"))
    reference = torch.randn(1, 3 * 22050, generator=torch.Generator().manual_seed(1)) * 0.1
    with torch.no_grad():
        torch.save({speaker: {"gpt_cond_latent": model.get_gpt_cond_latents(reference, 22050),
                              "speaker_embedding": model.get_speaker_embedding(reference, 22050)}},
                   out / "speakers_xtts.pth")
    return out
