import json
import os

import pyarrow.dataset as ds
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from premover_data import api, paths
from premover_data.io import sha256_file
from premover_data.language.prefixes import PREFIXES_PER_FRAME, is_ready, prefix_word_counts
from premover_data.schema import PREFIXES
from premover_data.stages.prefixes import PrefixesConfig

lengths = st.integers(min_value=1, max_value=30)


@settings(max_examples=300, deadline=None)
@given(n=lengths, data=st.data(), episode=st.text(max_size=20), rank=st.integers(0, 500), seed=st.integers(0, 9))
def test_a_frames_prefixes(n, data, episode, rank, seed):
    e = data.draw(st.integers(1, n))
    turn = data.draw(st.booleans())
    counts = prefix_word_counts(n, e, episode, rank, seed, include_turn=turn)
    assert counts == sorted(set(counts)), "distinct, ascending"
    assert len(counts) == min(PREFIXES_PER_FRAME, n)
    assert counts[-1] == n, "the full instruction is always there"
    assert all(1 <= c <= n for c in counts)
    if e > 1:
        assert any(c < e for c in counts), "a prefix before the label turns"
    if turn and min(PREFIXES_PER_FRAME, n) > 2:
        assert e in counts, "the prefix where the label turns (identified rule)"


@settings(max_examples=200, deadline=None)
@given(n=st.integers(2, 30), data=st.data(), episode=st.text(max_size=20), seed=st.integers(0, 9))
def test_an_episode_covers_every_word_count(n, data, episode, seed):
    e = data.draw(st.integers(1, n))
    frames = -(-(n - 1) // 2)  # ceil((n - 1) / 2)
    seen = set()
    for rank in range(frames):
        seen.update(prefix_word_counts(n, e, episode, rank, seed))
    assert seen == set(range(1, n + 1))


def test_a_frames_prefixes_are_the_same_in_any_process():
    """The rule is a function of its arguments alone (episode key, frame rank, seed, ...): interpreters with other
    hash seeds, as every worker process and every run has, give the same word counts."""
    import random
    import subprocess
    import sys

    rng = random.Random(0)
    cases = []
    for _ in range(300):
        n = rng.randint(1, 30)
        cases.append((n, rng.randint(1, n), f"libero_spatial/task_{rng.randint(0, 9)}/demo_{rng.randint(0, 49)}",
                      rng.randint(0, 500), rng.randint(0, 9), rng.random() < 0.5))
    here = [prefix_word_counts(n, e, ep, rank, seed, include_turn=turn) for n, e, ep, rank, seed, turn in cases]
    code = ("import json, sys; from premover_data.language.prefixes import prefix_word_counts as f; "
            "print(json.dumps([f(n, e, ep, r, s, include_turn=t) for n, e, ep, r, s, t in json.load(sys.stdin)]))")
    for hash_seed in ("0", "12345"):
        done = subprocess.run([sys.executable, "-c", code], input=json.dumps(cases), capture_output=True, text=True,
                              check=True, env={**os.environ, "PYTHONHASHSEED": hash_seed})
        assert json.loads(done.stdout) == here


def test_labels():
    assert [is_ready(c, 5) for c in (1, 4, 5, 9)] == [False, False, True, True]


def test_prefixes_stage_keyed_to_frames(replayed, tmp_path):
    _, frames_dir = replayed
    result = api.prefixes(frames_dir, tmp_path, PrefixesConfig())
    table = ds.dataset(tmp_path / "data", format="parquet").to_table()
    PREFIXES.validate(table.schema)
    frames = ds.dataset(frames_dir / "data", format="parquet").to_table(columns=["frame_key"])
    keys = table["frame_key"].to_pylist()
    assert sorted(set(keys)) == sorted(frames["frame_key"].to_pylist())
    assert all(keys.count(k) == 4 for k in set(keys))
    rows = table.to_pylist()
    instruction = "pick up the black bowl between the plate and the ramekin and place it on the plate"
    for row in rows:
        assert row["instruction"] == instruction and row["instruction_source"] == "policy"
        assert row["prefix"] == " ".join(instruction.split()[:row["prefix_words"]])
        assert row["emergence"] == 5 and (row["referent_start"], row["referent_end"]) == (3, 5)
        # two black bowls in the scene: ready once "between the plate and the ramekin" singles this one out
        assert row["identified"] == 11 and row["lookalikes"] == ["akita_black_bowl_2"]
        assert row["label"] == (row["prefix_words"] >= 11) == row["focus_applies"] and row["readiness"] == "identified"
        assert row["primary"] == "akita_black_bowl_1" and row["referent_status"] == "manipulated"
    by_frame = {}
    for row in rows:
        by_frame.setdefault(row["frame_key"], []).append(row)
    for group in by_frame.values():
        assert [r["prefix_id"] for r in group] == [0, 1, 2, 3]
        assert group[-1]["prefix_words"] == 17 and not group[0]["label"]
        assert 11 in [r["prefix_words"] for r in group]  # the turn itself, seen in every frame
    report = json.loads((tmp_path / paths.REPORT).read_text())
    task = report["tasks"][f"libero_spatial/{rows[0]['task']}"]
    assert (task["referent"], task["emergence"], task["identified"], task["identified_by"], task["lookalikes"]) == (
        "black bowl", 5, 11, "between the plate and the ramekin", ["akita_black_bowl_2"])
    balance = result.details["label_balance_positive_fraction"]
    assert report["label_balance_positive_fraction"] == balance and 0 < balance["libero_spatial"] < 1
    assert result.headline.startswith(f"{len(rows)} prefixes for {len(set(keys))} frames")
    assert (tmp_path / "meta" / "emergence.png").stat().st_size > 1000
    # resumable and deterministic: a second run skips everything; a fresh run gives the same bytes
    again = api.prefixes(frames_dir, tmp_path, PrefixesConfig())
    assert again.skipped == 2
    fresh = tmp_path.with_name(f"{tmp_path.name}-fresh")  # beside it: never inside another output
    api.prefixes(frames_dir, fresh, PrefixesConfig())
    assert sha256_file(paths.shard_path(fresh, 0)) == sha256_file(paths.shard_path(tmp_path, 0))


def test_the_named_rule_gives_the_papers_labels_and_prefixes_as_before(replayed, tmp_path):
    """`--readiness named`: the label turns where the category is named, and each frame's prefixes are exactly
    the rule's without the identified turn (language/prefixes.py), the labels every earlier version gave."""
    _, frames_dir = replayed
    api.prefixes(frames_dir, tmp_path, PrefixesConfig(readiness="named"))
    rows = ds.dataset(tmp_path / "data", format="parquet").to_table().to_pylist()
    by_frame = {}
    for row in rows:
        by_frame.setdefault((row["episode"], row["frame_index"]), []).append(row)
    for (episode, frame), group in by_frame.items():
        rank = sorted(f for e, f in by_frame if e == episode).index(frame)
        assert [r["prefix_words"] for r in group] == prefix_word_counts(17, 5, episode, rank, 0)
        assert [r["label"] for r in group] == [r["prefix_words"] >= 5 for r in group]
        assert {r["readiness"] for r in group} == {"named"} and {r["identified"] for r in group} == {11}
    info = json.loads((tmp_path / paths.INFO).read_text())
    assert info["config"]["readiness"] == "named"


@pytest.mark.parametrize("source", ["policy", "bddl", "stored"])
def test_instruction_source_parameter(replayed, demo_file, tmp_path, source):
    """Every prefix of every frame cuts the chosen instruction, read here from the demo file itself: `policy` the
    one LIBERO derives from the file's task name, `bddl` the BDDL's `(:language ...)` (lower-cased, as LIBERO's
    BDDL parser reads it), `stored` the file's own per-demo instruction, which a LIBERO file has none of: the
    policy's, recorded as such."""
    import re

    import h5py

    _, frames_dir = replayed
    with h5py.File(demo_file, "r") as f:
        bddl = f["data"].attrs["bddl_file_content"]
        assert not any("language_instruction" in f["data"][demo] for demo in f["data"])
    language = re.search(r"\(:language\s+([^)]*)\)", bddl).group(1).strip().lower()
    from_name = demo_file.name.removesuffix("_demo.hdf5").replace("_", " ")
    expected = {"policy": (from_name, "policy"), "bddl": (language, "bddl"), "stored": (from_name, "policy")}[source]
    api.prefixes(frames_dir, tmp_path, PrefixesConfig(instruction=source))
    rows = ds.dataset(tmp_path / "data", format="parquet").to_table().to_pylist()
    frames = ds.dataset(frames_dir / "data", format="parquet").count_rows()
    assert len(rows) == 4 * frames
    words = expected[0].split()
    for row in rows:
        assert (row["instruction"], row["instruction_source"]) == expected
        assert row["num_words"] == len(words) and row["prefix"] == " ".join(words[:row["prefix_words"]])
        assert row["emergence"] == 5  # "pick up the black bowl" / "pick the akita black bowl": word 5 either way
