"""Spoken instructions (premover_data/speech): flite's audio at the target rate over active speech, pocketsphinx's
streaming hypotheses (their times, their revisions), every benchmark word pronounceable, the word error rate against
a direct computation. Real engines (Debian's flite and espeak-ng, pocketsphinx's wheel): scripts/setup.sh installs
them, so nothing here skips."""

import numpy as np
import pytest

from premover_data.speech.recognition import PRONUNCIATIONS, decoder, recognise, word_error_rate
from premover_data.speech.synthesis import RATE_TOLERANCE, SAMPLE_RATE, Engine, active_span, synthesise

BOWL = "pick up the black bowl between the plate and the ramekin and place it on the plate"


@pytest.fixture(scope="module")
def spoken():
    return synthesise(BOWL, Engine.flite, "slt", 150)


def test_flites_audio_is_at_the_target_rate_over_its_active_speech(spoken):
    """17 words at 150 WPM: 6.8 s of active speech (within the tolerance), inside the audio; what the trimming
    leaves out is silence: no sample there reaches a tenth of the loudest."""
    start, end = spoken.active_s
    assert abs(spoken.wpm - 150) <= RATE_TOLERANCE * 150
    assert spoken.wpm == pytest.approx(60 * 17 / (end - start))
    assert 0 <= start < end <= spoken.duration_s and (end - start) == pytest.approx(60 * 17 / 150, rel=0.05)
    pcm = np.abs(spoken.pcm.astype(np.int32))
    outside = np.concatenate([pcm[:int(start * SAMPLE_RATE)], pcm[int(end * SAMPLE_RATE):]])
    assert outside.max(initial=0) < 0.1 * pcm.max()
    faster = synthesise(BOWL, Engine.flite, "slt", 200)
    assert abs(faster.wpm - 200) <= RATE_TOLERANCE * 200 and faster.duration_s < spoken.duration_s


def test_espeak_ngs_audio_is_resampled_to_the_recognisers_rate():
    speech = synthesise(BOWL, Engine.espeak_ng, "en-us", 150)
    assert speech.pcm.dtype == np.int16 and abs(speech.wpm - 150) <= RATE_TOLERANCE * 150
    start, end = active_span(speech.pcm)
    assert (start, end) == speech.active_s and end <= speech.duration_s


def test_the_streams_hypotheses_are_timed_inside_the_audio_and_revise_earlier_words(spoken):
    """Partials at increasing times, each the end of a 0.1 s chunk; final words in order inside the audio, each
    settled no earlier than it was heard... no later than the end; and the stream revises: some partial changes a
    word an earlier partial held at the same place, which the prefix a gate sees would have to undo."""
    r = recognise(spoken.pcm, chunk_s=0.1)
    times = [t for t, _ in r.partials]
    assert times == sorted(set(times)) and 0 < times[0] and times[-1] <= spoken.duration_s
    assert all(round(t * 10, 6) == round(t * 10) or t == spoken.duration_s for t in times)  # chunk ends
    assert r.words and all(0 <= w.start_s < w.end_s <= spoken.duration_s for w in r.words)
    assert [w.end_s for w in r.words] == sorted(w.end_s for w in r.words)
    assert all(w.settled_s <= spoken.duration_s and w.settled_s in {*times, spoken.duration_s} for w in r.words)
    changed = [(a, b) for (_, a), (_, b) in zip(r.partials, r.partials[1:])
               if any(x != y for x, y in zip(a.split(), b.split()))]
    assert changed and r.revisions() >= len(changed)
    assert recognise(spoken.pcm, chunk_s=0.1) == r  # the same audio, the same stream


def test_every_benchmark_instruction_word_is_in_the_recognisers_dictionary():
    """LIBERO's 130 instructions and VLA-Arena's 55 packaged level-1 ones: cmudict lacks only PRONUNCIATIONS' words,
    which the decoder adds."""
    from pocketsphinx import Decoder

    from premover_data.rollout.delivery import comparable, instruction_words
    from premover_data.rollout.tasks import suite_tasks
    from premover_data.sources.vla_arena import default_tasks_root, task_bddl_files

    arena = sorted({f"{f.parent.parent.name}/{f.parent.name}" for f in task_bddl_files(default_tasks_root())
                    if f.parent.name == "level_1"})
    tasks = [t for s in ("libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90", *arena)
             for t in suite_tasks(s)]
    vocabulary = {comparable(w) for t in tasks for w in instruction_words(t.instruction)}
    assert len(tasks) == 185
    plain = Decoder(samprate=SAMPLE_RATE, logfn="/dev/null")
    assert {w for w in vocabulary if plain.lookup_word(w) is None} == set(PRONUNCIATIONS)
    ours = decoder()
    assert all(ours.lookup_word(w) is not None for w in vocabulary)


def levenshtein(a: list[str], b: list[str]) -> int:
    row = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        row, prev = [i], row
        for j, y in enumerate(b, 1):
            row.append(min(prev[j] + 1, row[j - 1] + 1, prev[j - 1] + (x != y)))
    return row[-1]


@pytest.mark.parametrize("hypothesis", ["pick up the black male between the plane in there and in and place it on the "
                                        "plate", "pick up the bowl", "", BOWL.upper() + ".", "place it on the plate "
                                        "pick up the black bowl"])
def test_the_word_error_rate_is_the_word_edit_distance_over_the_reference(hypothesis):
    said = hypothesis.lower().replace(".", "").split()
    assert word_error_rate(BOWL, hypothesis) == pytest.approx(levenshtein(BOWL.split(), said) / len(BOWL.split()))
