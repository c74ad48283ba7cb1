"""The measured clock (`--clock host`, rollout/hostclock.py): words visible by elapsed host time, held and settle
ticks paced to the calibrated period, the revision's Wall from the measured times, the calibration's mean. Every
timing assertion is a bound the pacing guarantees or an identity between recorded times: none asserts a speed."""

import json
import time
from fractions import Fraction

import pyarrow.dataset as ds
import pytest

from premover_data.rollout.delivery import Delivery, WordClock
from premover_data.rollout.hostclock import MEASURED_WALL, PacedClock, calibrate

BOWL = "pick up the black bowl between the plate and the ramekin and place it on the plate"
SLACK = 1e-9  # perf_counter differences are exact to far below this


def run_ticks(clock: PacedClock, held: list[bool], work_s: float = 0.0) -> None:
    """Ticks as run_episode makes them: the settle ticks (held), then the steps; each step works `work_s`."""
    clock.begin()
    for h in [True] * clock.settle_steps + held:
        clock.tick()
        time.sleep(work_s)
        clock.tock(held=h)
    clock.end()


def test_held_and_settle_ticks_last_at_least_the_period_and_words_are_those_arrived_by_each_check():
    words = Delivery.parse("typing:600").arrivals(BOWL)  # a word every 0.1 s
    clock = PacedClock(WordClock(words), period_s=0.02, settle_steps=3)
    held = [True] * 8 + [False] * 4 + [True] * 3
    run_ticks(clock, held)
    m = clock.measures()
    durations = m["durations"]
    assert len(m["check_s"]) == len(durations) == len(held)
    assert all(d >= 0.02 - SLACK for d, h in zip(durations, held) if h)
    assert m["settle_s"] >= 3 * 0.02 - SLACK
    assert clock.ticks_s[0] == 0.0 and m["check_s"] == sorted(m["check_s"]) == clock.ticks_s[3:]
    for step, checked in enumerate(m["check_s"]):  # word i (0-based) arrives at i / 10 s
        assert clock.visible(step) == sum(i / 10 <= checked for i in range(len(words)))
    assert m["wall_s"] == pytest.approx(m["episode_s"] - m["reset_s"] - m["settle_s"], abs=1e-12)
    assert m["waiting_s"] + m["acting_s"] == pytest.approx(m["wall_s"], abs=1e-12)
    assert m["waiting_s"] >= 11 * 0.02 - SLACK


def test_the_typing_window_in_steps_of_the_period_leaves_out_the_settle_ticks():
    """The last of 17 words at typing:50 arrives at 19.2 s: 192 ticks of 0.1 s, 10 of them settle ticks."""
    words = Delivery.parse("typing:50").arrivals(BOWL)
    assert words[-1] == Fraction(96, 5)
    assert PacedClock(WordClock(words), 0.1, 10).complete_at == 182
    assert PacedClock(WordClock(words), 0.1, 10).horizon(220) == 402
    assert PacedClock(WordClock(words), 0.0, 10).complete_at == 0  # the unpaced calibration clock


def test_the_calibration_is_the_mean_step_time_of_every_episode_but_the_first():
    measured = [{"durations": [9.0, 9.0]}, {"durations": [0.1, 0.3]}, {"durations": [0.2, 0.2, 0.2, 0.6]}]
    out = calibrate(measured, [(0, 10), (0, 11), (1, 10)])
    assert out["period_s"] == pytest.approx((0.1 + 0.3 + 0.2 * 3 + 0.6) / 6) and out["steps"] == 6
    assert [e["mean_step_s"] for e in out["episodes"]] == [9.0, pytest.approx(0.2), pytest.approx(0.3)]
    with pytest.raises(ValueError, match="second episode"):
        calibrate(measured[:1], [(0, 10)])


@pytest.mark.slow(seconds=30)
def test_a_host_timed_scripted_episode_starts_at_the_check_that_sees_the_last_word(heads_file, backbone_dir):
    """Full on typing:200 (a word every 0.3 s; the last of LIBERO-Object task 0's 11 at 3 s from the first settle
    tick), paced at 50 ms: it acts from the first step whose check comes at or after 3 s, every step before it held
    at least 50 ms, and it succeeds (the scripted policy, as on the simulated clock)."""
    from premover_data.rollout.tasks import suite_tasks
    from tests.test_scripted import episode

    record, _, _ = episode(heads_file, backbone_dir, "libero_object", "full", delivery="typing:200", budget=280,
                           period_s=0.05)
    m = record.measured
    last = float(Delivery.parse("typing:200").arrivals(suite_tasks("libero_object")[0].instruction)[-1])
    assert last == pytest.approx(3.0) and record.error is None and record.success
    assert record.horizon == 60 - 10 + 280  # the typing window at the period, less the settle ticks, + the budget
    assert record.commit_step == next(i for i, t in enumerate(m["check_s"]) if t >= last)
    assert record.held_steps == record.commit_step
    assert all(d >= 0.05 - SLACK for d in m["durations"][:record.commit_step])
    assert m["settle_s"] >= 10 * 0.05 - SLACK
    assert m["waiting_s"] + m["acting_s"] == pytest.approx(m["wall_s"], abs=1e-9)


@pytest.mark.slow(seconds=55)
def test_the_stage_calibrates_once_times_every_episode_and_labels_its_wall(heads_file, backbone_dir, tmp_path):
    from premover_data import api
    from premover_data.stages.rollout import RolloutConfig

    config = RolloutConfig(checkpoint=str(backbone_dir), suite="libero_object", tasks=(0,), episodes=(15,),
                           protocols=("full", "noun"), policy="scripted", delivery="typing:100", clock="host",
                           max_steps=20, device="cpu")  # short episodes: the success is the episode test's
    api.rollout(heads_file, tmp_path, config)
    timing = json.loads((tmp_path / "clock.json").read_text())
    assert [(e["task_index"], e["state"]) for e in timing["episodes"]] == [(0, 10), (0, 11)]
    assert timing["period_s"] == pytest.approx(timing["episodes"][1]["mean_step_s"])  # the first excluded
    rows = ds.dataset(tmp_path / "data", format="parquet").to_table().to_pylist()
    assert [r["protocol"] for r in rows] == ["full", "noun"] and not any(r["error"] for r in rows)
    for r in rows:
        assert r["period_s"] == timing["period_s"] and r["seed"] == config.seed
        assert r["measured_wall_s"] == pytest.approx(r["waiting_s"] + r["acting_s"], abs=1e-9)
        assert len(r["check_s"]) == r["steps"]
    full, noun = rows  # typing:100: a word every 0.6 s; the soup named at word 5 (2.4 s), the last at 6 s
    for row, arrived in ((full, 6.0), (noun, 2.4)):  # each starts at its first check after the word it waits for
        assert row["commit_step"] == next(i for i, t in enumerate(row["check_s"]) if t >= arrived)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["wall_clock"] == MEASURED_WALL and metrics["period_s"] == [timing["period_s"]]
    assert metrics["protocols"]["full"]["wall_clock_all_s"] == pytest.approx(full["measured_wall_s"])
    assert f"Wall-clock: {MEASURED_WALL}" in (tmp_path / "table.md").read_text()
    info = json.loads((tmp_path / "meta" / "info.json").read_text())["details"]
    assert info["clock"]["reproducible"] is False and info["delivery"]["clock"].startswith("measured host time")
    api.rollout(heads_file, tmp_path, config)  # resumed: the same calibration, every episode kept
    assert json.loads((tmp_path / "clock.json").read_text()) == timing
    assert ds.dataset(tmp_path / "data", format="parquet").to_table().to_pylist() == rows
