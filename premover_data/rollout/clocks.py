"""Which clock a rollout keeps (`--clock`): a registered kind per name, each carrying what differs between them:
the columns its episodes add, what it measures before the episodes (the host clock's calibration), what
meta/info.json records of it, what runs before a timed episode and what an episode's row adds.

- `simulated` (the default): steps at the control rate (rollout/clock.py): deterministic, the same bytes anywhere.
- `host`: measured host time, the revision's (rollout/hostclock.py): calibrated, paced, not byte-reproducible.

A new kind is a subclass here with its `name` (and a member of ClockKind, the option's choices)."""

from __future__ import annotations

import json
from enum import StrEnum
from typing import ClassVar

from premover_data.rollout.hostclock import CALIBRATION_STATES, MEASURED_WALL, WARM_UP_STATE, calibrate
from premover_data.schema import MEASURED, SEEDED, Columns


class ClockKind(StrEnum):
    """`--clock`'s names: each one a RunClock below."""

    simulated = "simulated"
    host = "host"


class RunClock:
    """The clock a run keeps. `measured`: its episodes' times are measured, not a function of the inputs."""

    name: ClassVar[ClockKind]
    measured: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        CLOCKS[cls.name] = cls

    @staticmethod
    def of(kind: ClockKind) -> "RunClock":
        return CLOCKS[ClockKind(kind)]()

    def columns(self, seeded: bool) -> tuple[Columns, ...]:
        """What the run's episodes add to schema.ROLLOUT_EPISODES (`seeded`: under --seeds)."""
        return (SEEDED,) if seeded else ()

    def timing(self, stage, works: list[dict], inputs: dict) -> dict:
        """What the clock measures before the episodes, each job's work carries (`period_s`); nothing here."""
        return {}

    def facts(self, delivery, timing: dict) -> dict:
        """What the rollout's meta/info.json records of the delivery on this clock."""
        return {"delivery": delivery.recorded()} if delivery.recorded() else {}

    def before(self, worker, work: dict) -> None:
        """What runs, untimed, before a job's episode."""

    def row(self, work: dict, record, seed: int) -> dict:
        """What an episode's row adds (`record`: its EpisodeRecord; `seed`: --seed)."""
        return {}


CLOCKS: dict[ClockKind, type[RunClock]] = {}


class Simulated(RunClock):
    """Steps at the control rate: the instruction arrives on simulated time (rollout/clock.py, rollout/delivery.py)."""

    name = ClockKind.simulated


class Host(RunClock):
    """Measured host time (rollout/hostclock.py): calibration episodes on initial states 10 and 11 set the idle
    control period (OUT/clock.json), every job's `period_s`; a warm-up episode precedes a worker's first timed one
    of a task; the measured times are columns."""

    name = ClockKind.host
    measured = True

    def columns(self, seeded: bool) -> tuple[Columns, ...]:
        return (MEASURED,)  # the seed among them: --seed's where there are no --seeds

    def timing(self, stage, works: list[dict], inputs: dict) -> dict:
        """The idle control period: OUT/clock.json where a run with these parameters and inputs made it (a resumed
        run keeps its jobs), else from calibration episodes on states 10 and 11 of every task."""
        from tqdm import tqdm

        from premover_data.io import config_hash, write_json_atomic
        from premover_data.parameters import recorded

        path, key = stage.out / "clock.json", config_hash({"config": recorded(stage.config), "inputs": inputs})
        if path.is_file() and json.loads(path.read_text()).get("key") == key:
            return json.loads(path.read_text())
        first = {w["task_index"]: w for w in reversed(works)}  # each task's first job
        episodes = [(t, s) for t in sorted(first) for s in CALIBRATION_STATES]
        with stage.worker() as worker:
            measured = [worker.unpaced_episode(first[t], s)
                        for t, s in tqdm(episodes, desc="rollout: calibrating the clock", disable=not stage.bar)]
        timing = {"key": key, **calibrate(measured, episodes)}
        write_json_atomic(path, timing)
        return timing

    def facts(self, delivery, timing: dict) -> dict:
        return {"delivery": {**delivery.describe(), "clock": "measured host time (rollout/hostclock.py)"},
                "clock": {**timing, "wall": MEASURED_WALL, "reproducible": False}}

    def before(self, worker, work: dict) -> None:
        if work["task_index"] not in worker.warmed:  # untimed: before the first timed one
            worker.unpaced_episode(work, WARM_UP_STATE)
            worker.warmed.add(work["task_index"])

    def row(self, work: dict, record, seed: int) -> dict:
        m = record.measured
        return {"seed": work.get("seed", seed), "period_s": work["period_s"], "measured_wall_s": m.get("wall_s"),
                "check_s": m.get("check_s", []),
                **{k: m.get(k) for k in ("episode_s", "reset_s", "settle_s", "waiting_s", "acting_s")}}
