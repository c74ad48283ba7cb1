"""The revision's measured clock (arXiv 2605.12160, Appendix D; `--clock host`): the instruction arrives on elapsed
host time (`time.perf_counter`) instead of simulated steps.

- The clock starts at the first control tick after the policy-noise and environment resets, before the settle
  steps; a unit (word or token) is visible at a tick's prefix check once its arrival time has elapsed.
- Calibration (`calibrate`): the mean host time per control step over full-prompt episodes on the validation
  initial states 10 and 11 of the comparison's tasks, the first episode excluded (warm-up), is the idle control
  period P of every method: holding and settle ticks last at least P (`PacedClock.tock`), acting ticks take their
  measured time. The step budget: the typing window at P plus the suite's acting budget.
- A warm-up episode on state 10 precedes a worker's first timed episode of a task; model loading, scene
  construction, calibration and warm-up are outside the timer.
- Wall: the episode's measured time (from before the resets to the end of the loop) minus the measured reset and
  settling computation, so the held and acting ticks' durations (`waiting_s` + `acting_s`).

The simulated clock (rollout/clock.py, the default) stays the reproducible one: measured time is not a function of
the inputs, so a host-clock rollout's episodes can differ run to run (the prefix a tick reads depends on how long the
ticks before took), and its record says so.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from premover_data.rollout.clock import Clock

CALIBRATION_STATES = (10, 11)  # the validation initial states the revision calibrates on
WARM_UP_STATE = 10
ENV_STEPS = 100_000  # a measured clock's robosuite horizon: its step budget is known only after the calibration
SIMULATED_WALL = "steps / 13 Hz: simulated time at the control rate, from the first revealed unit, holds included"
MEASURED_WALL = ("measured host time (time.perf_counter) from before the resets to the end of the loop, minus the "
                 "reset and the settle steps: the revision's Wall")


@dataclass
class PacedClock(Clock):
    """A simulated clock's arrival times (`base`: rollout/clock.py's StreamingClock or delivery.py's WordClock)
    read against elapsed host time, its held ticks paced to `period_s`, every tick's start recorded."""

    base: object
    period_s: float
    settle_steps: int
    measured = True
    before_reset: float = 0.0
    started: float | None = None
    ticks_s: list[float] = field(default_factory=list)  # each tick's start, s after the clock started (settle first)
    held: list[bool] = field(default_factory=list)  # per tick: it sent no policy action (settle ticks: True)
    ended: float | None = None

    @property
    def units(self) -> int:
        return self.base.units

    @property
    def complete_at(self) -> int:
        """The step by which the whole prompt has arrived when every tick lasts the period (held ticks last at least
        that): the typing window in steps, the settle ticks (on the clock already) subtracted."""
        last = float(self.base.arrival_s[-1]) if self.base.units else 0.0
        return max(math.ceil(last / self.period_s) - self.settle_steps, 0) if self.period_s > 0 else 0

    def begin(self) -> None:
        self.before_reset = time.perf_counter()

    def tick(self) -> None:
        now = time.perf_counter()
        if self.started is None:  # the first control tick after the resets
            self.started = now
        self.ticks_s.append(now - self.started)

    def tock(self, held: bool) -> None:
        """The tick ends: a held one (a settle step, a hold) sleeps until it has lasted the period."""
        self.held.append(held)
        if held:
            until = self.started + self.ticks_s[-1] + self.period_s
            while (left := until - time.perf_counter()) > 0:
                time.sleep(left)

    def end(self) -> None:
        self.ended = time.perf_counter()

    def visible(self, step: int) -> int:
        """Units arrived by the prefix check at the start of `step` (its tick must have started)."""
        return self.base.visible_at(self.ticks_s[self.settle_steps + step])

    def measures(self) -> dict:
        """The episode's measured times (seconds): `durations` of every step's tick (settle ticks aside), and the
        revision's Wall with its parts."""
        if self.started is None or self.ended is None:
            return {}
        ends = [*self.ticks_s[1:], self.ended - self.started]
        durations = [b - a for a, b in zip(self.ticks_s, ends)]
        settle, steps = durations[:self.settle_steps], durations[self.settle_steps:]
        held = self.held[self.settle_steps:] + [True] * (len(steps) - len(self.held[self.settle_steps:]))
        reset_s, episode_s = self.started - self.before_reset, self.ended - self.before_reset
        return {"period_s": self.period_s, "reset_s": reset_s, "settle_s": sum(settle), "episode_s": episode_s,
                "wall_s": episode_s - reset_s - sum(settle),
                "waiting_s": sum(d for d, h in zip(steps, held) if h),
                "acting_s": sum(d for d, h in zip(steps, held) if not h),
                "check_s": self.ticks_s[self.settle_steps:], "durations": steps}


def calibrate(measured: list[dict], episodes: list[tuple[int, int]]) -> dict:
    """The idle control period from calibration episodes' `PacedClock.measures` (in the order they ran, `episodes`
    their (task, initial state)): the mean host time per step over every step of all but the first (warm-up)."""
    kept = [m for m in measured[1:] if m.get("durations")]
    steps = [d for m in kept for d in m["durations"]]
    if not steps:
        raise ValueError("the clock's calibration needs a second episode with steps to measure")
    return {"period_s": sum(steps) / len(steps), "steps": len(steps),
            "episodes": [{"task_index": t, "state": s, "steps": len(m.get("durations", [])),
                          "mean_step_s": (sum(m["durations"]) / len(m["durations"])) if m.get("durations") else None}
                         for (t, s), m in zip(episodes, measured)],
            "excluded": "the first episode (warm-up)",
            "rule": "mean host time per step over the calibration episodes but the first: the idle control period of "
                    "every method (holding and settle ticks last at least this long)"}
