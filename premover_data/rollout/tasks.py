"""The tasks a rollout can run, from either benchmark: their BDDL, prompt, initial state per episode and step
limit, and the simulator each runs in.

- LIBERO (robosuite 1.4.0, in this process): episode i starts from the task's i-th packaged initial state (50 per
  task), with the environment seeded 7, as openpi's client seeds it, right before the episode's reset: each reset
  samples the fixtures' poses, which no initial state holds, so seeding per episode keeps every episode the one
  openpi's client runs first after seeding, whichever others run. The acting budgets are openpi's
  (examples/libero/main.py: each suite's longest training demo plus a margin).
- VLA-Arena (robosuite 1.5.1, in its own process and venv: `sim/remote.py`): its tasks ship one initial state
  each and its own evaluation (models/openpi/evaluator.py) runs every trial from it, the trials differing by the
  random draws of the environment's reset (fixture poses, moving distractors). Episode i therefore starts from
  that state with the environment seeded 7 + i, so each episode is the same whichever others run. Acting budgets
  are that evaluator's: 300, and 600 for long_horizon above level 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property
from pathlib import Path

from premover_data.errors import ConfigError

LIBERO_MAX_STEPS = {"libero_spatial": 220, "libero_object": 280, "libero_goal": 300, "libero_10": 520,
                    "libero_90": 400}
VLA_ARENA_MAX_STEPS = 300
VLA_ARENA_LONG_HORIZON_MAX_STEPS = 600
ENV_SEED = 7  # openpi's and VLA-Arena's evaluations seed 7
VLA_ARENA_EPISODES = 50  # episode indices, as for LIBERO's 50 demos per task (the paper: 10-14 and 15-49)


class Simulator(StrEnum):
    auto = "auto"  # the benchmark's own
    libero = "libero"
    vla_arena = "vla_arena"  # also runs LIBERO's tasks: VLA-Arena's problem classes include LIBERO's


@dataclass(frozen=True)
class RolloutTask:
    benchmark: str
    suite: str
    index: int
    name: str
    bddl: Path
    instruction: str
    max_steps: int  # the acting budget after the typing window (openpi's max_steps)

    @cached_property
    def states(self) -> list:
        """The task's packaged initial states, read once."""
        from premover_data.sources import libero, vla_arena

        if self.benchmark == "libero":
            return list(libero.init_states(self.suite, self.name))
        return vla_arena.init_states(self.bddl)

    def start(self, episode: int):
        """(initial state, environment seed) of an episode; an index beyond the task's states is one line."""
        if self.benchmark == "libero":
            if not 0 <= episode < len(self.states):
                raise ConfigError(f"--episodes {episode}: task {self.index} of {self.suite} has initial states "
                                  f"0-{len(self.states) - 1}")
            return self.states[episode], ENV_SEED
        if not 0 <= episode < VLA_ARENA_EPISODES:
            raise ConfigError(f"--episodes {episode}: VLA-Arena episodes are 0-{VLA_ARENA_EPISODES - 1} (one "
                              f"initial state per task, the seed 7 + episode)")
        return self.states[0], ENV_SEED + episode

    def simulator(self, asked: Simulator) -> Simulator:
        if asked == Simulator.auto:
            return Simulator(self.benchmark)
        if asked == Simulator.libero and self.benchmark == "vla_arena":
            raise ConfigError(f"{self.suite}: VLA-Arena's tasks need VLA-Arena's simulator (robosuite 1.5.1 and its "
                              f"objects): --simulator vla_arena")
        return asked


def suite_tasks(suite: str) -> list[RolloutTask]:
    """A suite's tasks in the benchmark's order: a LIBERO suite, or a VLA-Arena `<suite>/level_<n>`."""
    from premover_data.sources import libero, vla_arena
    from premover_data.sources.bddl import instruction_from_task_name, parse_bddl, policy_instruction

    if suite in LIBERO_MAX_STEPS:
        return [RolloutTask("libero", suite, i, name, libero.bddl_path(suite, name), instruction_from_task_name(name),
                            LIBERO_MAX_STEPS[suite]) for i, name in enumerate(libero.suite_tasks(suite))]
    try:
        files = vla_arena.suite_bddl_files(suite)
    except KeyError as exc:
        raise ConfigError(str(exc).strip("'\"")) from None
    canonical = vla_arena.canonical_suite(f"{files[0].parent.parent.name}/{files[0].parent.name}")
    level = int(files[0].parent.name.removeprefix("level_"))
    limit = (VLA_ARENA_LONG_HORIZON_MAX_STEPS if canonical.startswith("long_horizon") and level >= 1
             else VLA_ARENA_MAX_STEPS)
    return [RolloutTask("vla_arena", canonical, i, f.stem, f,
                        policy_instruction("vla_arena", f.stem, parse_bddl(f.read_text(encoding="utf-8")).language),
                        limit) for i, f in enumerate(files)]
