"""A pi05 checkpoint, resolved once and handed to everything that uses one.

A checkpoint is a local folder or a hub id (`backbones/hub.py` finds a file in either). What the project reads from
it, read here and nowhere else: the weights LeRobot loads (`model.safetensors`), the policy's config (its width,
camera slots, chunk), LeRobot's saved processors and their statistics, openpi's `norm_stats.json` and conversion
config, the tiny backbone's marker; what follows from them: who trained it (LeRobot or openpi), the prompt format
that implies (`backbones/prompts.py` builds it), and its identity, the sha256 of every file that changes its
hidden states, its prompt or its actions. `Checkpoint` reads each lazily, once; `resolve` makes one from a path,
a hub id, or a Checkpoint. This module imports no other backbone module: they all import it."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from premover_data import paths
from premover_data.backbones.cameras import camera_slots, views_of
from premover_data.backbones.hub import checkpoint_file
from premover_data.backbones.options import PromptFormat
from premover_data.errors import ConfigError

WEIGHTS = "model.safetensors"
CONFIG = "config.json"
PREPROCESSOR = "policy_preprocessor.json"
POSTPROCESSOR = "policy_postprocessor.json"
LEROBOT_TRAINING_FILES = ("train_config.json", POSTPROCESSOR)
STATE_PROMPT_STEP = "pi05_prepare_state_tokenizer_processor_step"
NORM_STATS = "norm_stats.json"
OPENPI_CONFIG = "openpi_config.json"  # openpi's conversion's config.json, kept under this name
MARKER = paths.BACKBONE_MARKER  # a tiny random-init backbone (backbones/tiny.py): its sizes

# Beside the weights, what changes the hidden states, the prompt or the actions: the policy's config (sizes, image
# resolution, chunk), LeRobot's processors and their statistics (the prompt's state bins, the un-normalisation),
# openpi's norm_stats.json. The tokenizer is PaliGemma's whatever the checkpoint (backbones/tokenizer.py).
IDENTITY_PATTERNS = (CONFIG, "policy_*processor*.json", "policy_*processor_step_*.safetensors", NORM_STATS,
                     f"assets/**/{NORM_STATS}")


@dataclass(frozen=True)
class CheckpointFacts:
    """What a checkpoint's config.json says, read without loading its weights."""

    width: int  # the language model's hidden width d
    image_features: tuple[str, ...]  # the image slots, in the policy's order
    chunk_size: int = 50  # actions predicted per forward
    n_action_steps: int = 50  # of them, executed per chunk by LeRobot's own evaluation
    image_resolution: tuple[int, int] = (224, 224)  # what the model resizes (with padding) its images to
    depth: int = 18  # the language model's layers (Gemma 2B's 18)

    @property
    def slots(self) -> tuple[str | None, ...]:
        return camera_slots(self.image_features)

    @property
    def views(self) -> tuple[str, ...]:
        return views_of(self.slots)


@dataclass(frozen=True)
class Checkpoint:
    """One checkpoint, its files and facts each read on first use (`str()` and `os.fspath()` give `source`, so a
    Checkpoint goes wherever LeRobot takes a path or an id)."""

    source: str  # as given: a local folder or a hub id; what outputs and messages name
    found: dict = field(default_factory=dict, compare=False, repr=False)  # file name -> its path, or None

    def __str__(self) -> str:
        return self.source

    def __fspath__(self) -> str:
        return self.source

    @property
    def path(self) -> Path:
        return Path(self.source)

    @property
    def local(self) -> bool:
        return self.path.is_dir()

    def file(self, name: str) -> Path | None:
        """`name` in the checkpoint (the hub snapshot's for a hub id); None when it has none."""
        if name not in self.found:
            self.found[name] = checkpoint_file(self.source, name)
        return self.found[name]

    @cached_property
    def weights(self) -> Path:
        """The weight file LeRobot's `from_pretrained` loads."""
        path = self.file(WEIGHTS)
        if path is None:
            raise ConfigError(f"{self.source}: no {WEIGHTS} (LeRobot would return a random-init policy)")
        return path

    @cached_property
    def tiny(self) -> dict | None:
        """The tiny backbone's marker (its sizes), None for a real checkpoint."""
        marker = self.path / MARKER
        return json.loads(marker.read_text()) if marker.is_file() else None

    @cached_property
    def facts(self) -> CheckpointFacts:
        """Width and image slots from config.json; a tiny checkpoint's width from its marker."""
        from lerobot.policies.pi05.modeling_pi05 import get_gemma_config

        config_file = self.file(CONFIG) or self.path / CONFIG
        try:
            config = json.loads(config_file.read_text())
            images = tuple(k for k, f in config["input_features"].items() if f.get("type") == "VISUAL")
            gemma = get_gemma_config(config["paligemma_variant"]) if self.tiny is None else None
            width = self.tiny["sizes"]["width"] if gemma is None else gemma.width
            depth = self.tiny["sizes"].get("depth", 18) if gemma is None else gemma.depth
        except (OSError, json.JSONDecodeError, KeyError, AttributeError) as exc:
            raise ConfigError(f"{config_file}: not a pi05 checkpoint config ({exc.__class__.__name__}: {exc})") \
                from None
        return CheckpointFacts(int(width), images, int(config.get("chunk_size", 50)),
                               int(config.get("n_action_steps", 50)),
                               tuple(int(n) for n in config.get("image_resolution", (224, 224))), int(depth))

    @cached_property
    def prompt_format(self) -> PromptFormat:
        """The prompt it was trained with (backbones/prompts.py says how each is read); refuses to guess."""
        path = self.file(PREPROCESSOR)
        if path is None:
            lerobot = [name for name in LEROBOT_TRAINING_FILES if (self.path / name).is_file()]
            if lerobot:
                raise ConfigError(f"{self.source}: has LeRobot's {', '.join(lerobot)} but no {PREPROCESSOR}, which "
                                  f"its prompt is built with: copy the checkpoint with its processor files, or force "
                                  f"--prompt-format")
            return self._openpi_format()
        try:
            steps = [s.get("registry_name") for s in json.loads(path.read_text())["steps"]]
        except (OSError, json.JSONDecodeError, KeyError, TypeError, AttributeError) as exc:
            raise ConfigError(f"{path}: not a LeRobot processor config ({exc.__class__.__name__}: {exc})") from None
        if STATE_PROMPT_STEP not in steps:
            raise ConfigError(f"{path}: a LeRobot preprocessor without pi05's state-prompt step ({STATE_PROMPT_STEP}; "
                              f"steps: {', '.join(map(str, steps))}): its prompt cannot be told; force --prompt-format")
        return PromptFormat.lerobot

    def _openpi_format(self) -> PromptFormat:
        """openpi's format for a converted checkpoint: its openpi config's `discrete_state_input` when it has one."""
        config = self.path / OPENPI_CONFIG
        if not config.is_file():
            return PromptFormat.openpi
        try:
            discrete = json.loads(config.read_text()).get("discrete_state_input")
        except (OSError, json.JSONDecodeError, AttributeError) as exc:
            raise ConfigError(f"{config}: not openpi's config ({exc.__class__.__name__}: {exc})") from None
        if discrete not in (None, True, False):
            raise ConfigError(f"{config}: discrete_state_input must be true or false, not {discrete!r}")
        return PromptFormat.openpi_state if discrete else PromptFormat.openpi

    @property
    def trained_by(self) -> str:
        """openpi or lerobot: whose pipeline trained it (its prompt, image resize, action steps)."""
        return self.prompt_format.trained_by

    @cached_property
    def openpi_horizon(self) -> int | None:
        """The action horizon openpi trained it with (`action_horizon` in openpi_config.json), when recorded."""
        config = self.path / OPENPI_CONFIG
        if not config.is_file():
            return None
        try:
            horizon = json.loads(config.read_text()).get("action_horizon")
        except (OSError, json.JSONDecodeError, AttributeError):
            return None
        return None if horizon is None else int(horizon)

    @cached_property
    def norm_stats(self) -> Path | None:
        """openpi's statistics beside a local checkpoint: `norm_stats.json`, or the one
        `assets/<asset_id>/norm_stats.json` openpi's conversion copies (asset ids have a slash)."""
        if not self.local:
            return None
        if (self.path / NORM_STATS).is_file():
            return self.path / NORM_STATS
        found = sorted(self.path.glob(f"assets/**/{NORM_STATS}"))
        if len(found) > 1:
            raise ConfigError(f"{self.source}: several {NORM_STATS} "
                              f"({', '.join(str(p.relative_to(self.path)) for p in found)}): name the training run's "
                              f"with --norm-stats")
        return found[0] if found else None

    @property
    def has_postprocessor(self) -> bool:
        """LeRobot's saved postprocessor is what un-normalises its actions (a hub id: assumed, as LeRobot's)."""
        return not self.local or (self.path / POSTPROCESSOR).is_file()

    def identity_files(self) -> dict[str, Path]:
        """The files its identity covers, by their path in the checkpoint: the weight file actually loaded and,
        for a local folder, every file matching IDENTITY_PATTERNS (a hub id: its config.json)."""
        files = {WEIGHTS: self.weights}
        if self.local:
            for pattern in IDENTITY_PATTERNS:
                files |= {p.relative_to(self.path).as_posix(): p for p in self.path.glob(pattern) if p.is_file()}
        elif (config := self.file(CONFIG)) is not None:
            files[CONFIG] = config
        return dict(sorted(files.items()))

    def identity(self, precision: str) -> str:
        """What the backbone is, never just a name: the sha256 of every identity file and the precision it runs
        in."""
        import hashlib

        from premover_data.io import canonical_json, sha256_file

        record = {"files": {name: sha256_file(path) for name, path in self.identity_files().items()},
                  "precision": precision}
        return hashlib.sha256(canonical_json(record).encode()).hexdigest()


GROOT_MODEL_TYPE = "Gr00tN1d7"  # a GR00T-N1.7 checkpoint's config.json (backbones/groot.py reads those)


def resolve(checkpoint: str | Path | Checkpoint) -> Checkpoint:
    """A Checkpoint for a local folder or a hub id (itself when it is one); a local GR00T-N1.7 folder is refused in
    one line: what takes a Checkpoint runs pi05."""
    if isinstance(checkpoint, Checkpoint):
        return checkpoint
    config = Path(checkpoint) / CONFIG
    try:
        model_type = json.loads(config.read_text()).get("model_type") if config.is_file() else None
    except (OSError, json.JSONDecodeError, AttributeError):
        model_type = None  # facts says what is wrong with it, when asked
    if model_type == GROOT_MODEL_TYPE:
        raise ConfigError(f"{checkpoint}: a GR00T-N1.7 checkpoint; this command runs pi05 only so far (GR00T is a "
                          f"backbone to load and read layers from: backbones/groot.py)")
    return Checkpoint(str(checkpoint))


# The questions asked of a checkpoint by name, as functions of a path, an id or a Checkpoint.
def weights_file(checkpoint) -> Path:
    return resolve(checkpoint).weights


def identity_files(checkpoint) -> dict[str, Path]:
    return resolve(checkpoint).identity_files()


def backbone_identity(checkpoint, precision: str) -> str:
    return resolve(checkpoint).identity(precision)


def checkpoint_facts(checkpoint) -> CheckpointFacts:
    return resolve(checkpoint).facts


def detect_prompt_format(checkpoint) -> PromptFormat:
    return resolve(checkpoint).prompt_format


def find_norm_stats(checkpoint) -> Path | None:
    return resolve(checkpoint).norm_stats
