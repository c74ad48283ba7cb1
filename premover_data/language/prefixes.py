"""Streaming prefixes: word-level cumulative truncations of an instruction, four per frame, with readiness labels.

The rule, for an instruction of n words whose primary referent emerges at word e (the prefix of e words is the
first that names it; e = n when no referent is found):

- a frame gets min(4, n) prefixes of distinct word counts, always including the full instruction (n words);
- when e > 1 it includes one prefix before the referent emerges: 1 + (h + r) mod (e - 1) words;
- the rest walk the counts 1..n-1 cyclically from 1 + (h + 2r) mod (n - 1), skipping counts already taken;
  so every episode with at least (n - 1) / 2 frames, and so its task, shows every word count from 1 to n;
- h is a hash of (seed, episode) and r the frame's rank within its episode: the set is a deterministic function
  of (episode, frame, instruction, seed);
- label y = 1 iff the prefix has at least e words; the focus loss applies iff y = 1 (before that only the
  readiness loss is used, as the paper does before the referent emerges).

Where e lies is the readiness rule (`Readiness`): `named`, the paper's literal rule, is the word where the primary
target's referent emerges; `identified` (the default) is the word where the target is singled out of its
look-alikes (language/referents.py), the same word when the scene holds none. Under `identified` the frame's
prefixes also include the e-word prefix itself (when e < n), so the turn is seen from both sides; `named` keeps the
rule above exactly, and so the labels it always gave.

Recipe v2 (recipes.py, the revision's A.1) samples otherwise: `v2_frames` (at most 16 frames a demonstration) and
`v2_word_counts` (at most 8 prefixes a frame, always the complete one, the last not-ready and the first ready).
"""

from __future__ import annotations

import hashlib
from enum import StrEnum

import numpy as np

from premover_data.paper import V2_FRAMES_PER_DEMO, V2_PREFIXES_PER_FRAME

PREFIXES_PER_FRAME = 4


class Readiness(StrEnum):
    identified = "identified"  # ready once the prefix singles the target out of its look-alikes
    named = "named"  # ready once the prefix names the target's category (the paper's literal rule)


def episode_offset(seed: int, episode: str) -> int:
    return int.from_bytes(hashlib.sha256(f"{seed}:{episode}".encode()).digest()[:8], "big")


def prefix_word_counts(num_words: int, emergence: int, episode: str, rank: int, seed: int = 0,
                       include_turn: bool = False) -> list[int]:
    """The word counts of a frame's prefixes, ascending; `emergence` is where the label turns (e), and
    `include_turn` adds the e-word prefix itself."""
    if num_words < 1:
        raise ValueError("empty instruction")
    if not 1 <= emergence <= num_words:
        raise ValueError(f"emergence {emergence} outside 1..{num_words}")
    h = episode_offset(seed, episode)
    counts = [num_words]
    if emergence > 1:
        counts.append(1 + (h + rank) % (emergence - 1))
    if include_turn and emergence not in counts and len(counts) < min(PREFIXES_PER_FRAME, num_words):
        counts.append(emergence)
    return walk(counts, num_words, h, rank, PREFIXES_PER_FRAME)


def walk(counts: list[int], num_words: int, h: int, rank: int, limit: int) -> list[int]:
    """`counts` filled to min(limit, n) distinct counts by walking 1..n-1 cyclically from 1 + (h + 2r) mod (n - 1),
    ascending."""
    step = 0
    while len(counts) < min(limit, num_words):
        candidate = 1 + (h + 2 * rank + step) % (num_words - 1)
        step += 1
        if candidate not in counts:
            counts.append(candidate)
    return sorted(counts)


def v2_word_counts(num_words: int, turn: int, episode: str, rank: int, seed: int = 0) -> list[int]:
    """Recipe v2's word counts of a frame's prefixes (A.1), ascending: min(8, n) distinct counts, always the
    complete instruction, the last not-ready prefix (turn - 1 words, when turn > 1) and the first ready one (turn
    words); the rest walk 1..n-1 cyclically from 1 + (h + 2r) mod (n - 1) as v1's do."""
    if not 1 <= turn <= num_words:
        raise ValueError(f"turn {turn} outside 1..{num_words}")
    counts = list(dict.fromkeys([num_words, *([turn - 1] if turn > 1 else []), turn]))
    return walk(counts, num_words, episode_offset(seed, episode), rank, V2_PREFIXES_PER_FRAME)


def v2_frames(frame_indices: list[int]) -> list[int]:
    """Recipe v2's frames of a demonstration: at most 16, spread evenly over the replayed ones (A.1)."""
    ordered = sorted(frame_indices)
    if len(ordered) <= V2_FRAMES_PER_DEMO:
        return ordered
    return [ordered[i] for i in np.linspace(0, len(ordered) - 1, V2_FRAMES_PER_DEMO).round().astype(int)]


def prefix_text(instruction: str, count: int) -> str:
    return " ".join(instruction.split()[:count])


def is_ready(count: int, emergence: int) -> bool:
    """The readiness label y: the prefix has reached the word where the label turns."""
    return count >= emergence
