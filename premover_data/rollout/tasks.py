"""The tasks a rollout can run, from any benchmark of the registry (`premover_data/benchmarks.py` holds each one's
suites, initial states, episode seeds and acting budgets): their BDDL, prompt, initial state per episode and step
limit, and the simulator each runs in."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property

from premover_data.benchmarks import BENCHMARKS, SIMULATORS, TaskSpec, benchmark_of_suite
from premover_data.errors import ConfigError


class Simulator(StrEnum):
    auto = "auto"  # the benchmark's own
    libero = "libero"
    vla_arena = "vla_arena"  # also runs LIBERO's tasks: VLA-Arena's problem classes include LIBERO's


@dataclass(frozen=True)
class RolloutTask(TaskSpec):
    """A benchmark's task record (benchmarks.py's TaskSpec: its fields), with what a rollout asks of it: its initial
    states, an episode's start, its referents, its hearing and the simulator it runs in."""

    @cached_property
    def states(self) -> list:
        """The task's packaged initial states, read once."""
        return BENCHMARKS[self.benchmark].init_states(self)

    def start(self, episode: int):
        """(initial state, environment seed) of an episode; an index beyond the task's states is one line."""
        return BENCHMARKS[self.benchmark].start(self.states, episode, f"task {self.index} of {self.suite}")

    @cached_property
    def referents(self):
        """The referent rules' reading of the instruction on the task's BDDL (language/referents.py), and the BDDL."""
        from premover_data.language.referents import task_referents
        from premover_data.sources.bddl import read_bddl

        spec = read_bddl(self.bddl)
        return task_referents(self.instruction, list(spec.targets), spec.manipulated, self.name, spec.instances), spec

    @property
    def named_at(self) -> int:
        """Words of the shortest prefix of the instruction that names the manipulated object (the referent rules'
        emergence, language/referents.py): where the noun-triggered protocol starts."""
        return self.referents[0].emergence

    @cached_property
    def hearing(self):
        """The instruction's words and its referring words: what a prefix or a recogniser's hypothesis conveys of it
        (language/hypotheses.py)."""
        from premover_data.backbones.prompts import clean
        from premover_data.language.hypotheses import Hearing
        from premover_data.language.referents import referring_words

        referents, spec = self.referents
        return Hearing.of(clean(self.instruction), referring_words(referents, spec.destination, spec.instances))

    def simulator(self, asked: Simulator) -> Simulator:
        if asked == Simulator.auto:
            return Simulator(BENCHMARKS[self.benchmark].simulator)
        if self.benchmark not in SIMULATORS[asked].runs:
            raise ConfigError(BENCHMARKS[self.benchmark].refuse_simulator(self.suite, asked))
        return asked


SEED_STRIDE = 1000  # an evaluation seed's simulator seeds lie this far from the last's (past any episode's offset)


def evaluation_env_seed(env_seed: int, seed: int) -> int:
    """The simulator seed of an episode under evaluation seed `seed` (`--seeds`): the benchmark's own (`start`) at
    seed 0, SEED_STRIDE further per seed."""
    return env_seed + SEED_STRIDE * seed


def suite_tasks(suite: str) -> list[RolloutTask]:
    """A suite's tasks in the benchmark's order: a LIBERO suite, or a VLA-Arena `<suite>/level_<n>`."""
    return [RolloutTask(**vars(spec)) for spec in benchmark_of_suite(suite).tasks(suite)]
