"""A scripted pick-and-place policy that grounds the visible prefix with the project's referent rules: a policy
that succeeds, so that the loop's success paths run (the tiny random-init pi05 never succeeds). It is not pi05, and
every table it makes says so (`--policy scripted`).

Grounding (language/referents.py on the task's BDDL): the target is the manipulated object once the prefix singles
it out of its look-alikes (`TaskReferents.identified` words), otherwise a seeded guess among the objects that fit
what has arrived (its look-alikes once its category is named, every movable object before); the destination
likewise, from `destination_identified`. A guess is drawn from (seed, task, episode, the candidates), so it is the
same under every protocol of an episode and changes only when the candidates do.

Control: LIBERO's OSC_POSE deltas toward a waypoint read live from the observation's object positions (LIBERO's
`<instance>_pos` observables): above the target, down to it, close, lift, over the destination, down, open. The
target is re-grounded while the arm approaches and fixed from the descent on, the destination until the arm lowers
onto it: like a policy that has moved, it cannot take back what it has grasped. Measured on LIBERO-Spatial and
LIBERO-Object (one object placed on or in another); a task whose goal is not one placement (open a drawer, two
objects) is out of its reach and fails.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from premover_data.benchmarks import HOLD_ACTION, POSITION_GAIN
from premover_data.io import config_hash
from premover_data.language.referents import lookalikes


class Actor(StrEnum):
    """Who sends the robot's commands in a rollout (`--policy`)."""

    pi05 = "pi05"  # the checkpoint's action chunks
    scripted = "scripted"  # ScriptedPolicy; pi05 and the heads still decide a gated protocol's start


ARRIVED = 0.01  # m: a waypoint is reached
PHASE_LIMIT = 60  # steps: a waypoint not reached by then is given up, and the next phase starts
GRIP_STEPS = 10  # steps the gripper is given to close or open
ABOVE, LIFT, OVER = 0.12, 0.18, 0.08  # m: the approach height over the target, the lift, the release height
GRASP_HEIGHT = 0.02  # m above the object's origin
# Where the fingers close on an object, from its origin: a bowl by its rim (the fingers close across the wall),
# anything else at its centre. Measured on LIBERO's akita black bowl and its packed goods.
RIM_GRASP = {"bowl": np.array([0.0, -0.05, 0.0])}
APPROACH, DESCEND, CLOSE, RAISE, CARRY, LOWER, RELEASE, DONE = range(8)


def grasp_offset(category: str) -> np.ndarray:
    return next((v for k, v in RIM_GRASP.items() if k in category.split("_")), np.zeros(3))


@dataclass(frozen=True)
class Grounding:
    """Which instance the first `words` words of the instruction make the target and the destination."""

    scene: dict[str, str]  # instance -> category (the BDDL's objects and fixtures)
    movable: tuple[str, ...]  # the BDDL's objects
    target: str
    destination: str | None
    named_at: int  # words naming the target's category
    identified_at: int  # words singling it out
    destination_named_at: int  # words naming the destination's category (after the placement verb)
    destination_at: int  # words identifying the destination
    key: tuple  # (seed, task, episode): the guesses' draw

    @classmethod
    def of(cls, task, key: tuple) -> "Grounding":
        from premover_data.language.referents import destination_identified

        ref, spec = task.referents  # rollout/tasks.py: the referent rules on the task's BDDL
        n = len(task.instruction.split())
        named = ref.status == "manipulated"  # else only the whole instruction tells
        found = ref.referents[spec.manipulated] if named else None

        def destination(scene):  # with no look-alikes in the scene: where its category is named
            return (destination_identified(task.instruction, spec.destination, scene, found.end)
                    if found is not None else None) or n

        return cls(spec.instances, tuple(spec.objects), spec.manipulated, spec.destination,
                   ref.emergence if named else n, ref.identified if named else n, destination({}),
                   destination(spec.instances), key)

    def guess(self, role: str, candidates: list[str]) -> str:
        candidates = sorted(candidates)
        return candidates[int(config_hash([*self.key, role, candidates])[:8], 16) % len(candidates)]

    def alike(self, instance: str) -> list[str]:
        return [instance, *lookalikes(self.scene, instance)]

    def target_for(self, words: int) -> str:
        """What the arm goes for: moving at once, it guesses among every movable object until one is named."""
        if words >= self.identified_at:
            return self.target
        return self.guess("target", self.alike(self.target) if words >= self.named_at else list(self.movable))

    def destination_for(self, words: int) -> str | None:
        """Where the arm carries it: None (it waits, the object lifted) until a destination is named."""
        if self.destination is None or words >= self.destination_at:
            return self.destination
        return self.guess("destination", self.alike(self.destination)) if words >= self.destination_named_at else None


@dataclass
class ScriptedPolicy:
    """One episode's scripted pick and place: `act(obs, words)` is the next 7-d robot command, `words` the
    instruction's words the visible prefix conveys (language/hypotheses.py: a typed prefix's whole words; what a
    recogniser's hypothesis heard right)."""

    grounding: Grounding
    phase: int = APPROACH
    steps_in_phase: int = 0
    target: str | None = None
    destination: str | None = None
    hold: np.ndarray | None = None
    trace: list = field(default_factory=list)  # (step's phase, target, destination), for the tests

    def goal(self, obs: dict) -> tuple[np.ndarray | None, float]:
        """The waypoint of the phase (None: hold where it is) and the gripper command (-1 open, 1 closed)."""
        eef = np.asarray(obs["robot0_eef_pos"])
        offset = grasp_offset(self.grounding.scene.get(self.target, ""))
        if self.phase in (APPROACH, DESCEND):
            if f"{self.target}_pos" not in obs:  # a fixture (a drawer to open): no pose observed, out of reach
                return None, -1.0
            return np.asarray(obs[f"{self.target}_pos"]) + offset + [0, 0, ABOVE if self.phase == APPROACH
                                                                      else GRASP_HEIGHT], -1.0
        if self.phase == CLOSE:
            return self.hold, 1.0
        if self.phase == RAISE:
            return self.hold + [0, 0, LIFT], 1.0
        place = obs.get(f"{self.destination}_pos")
        if self.phase in (CARRY, LOWER) and place is not None:
            height = self.hold[2] + LIFT if self.phase == CARRY else place[2] + GRASP_HEIGHT + OVER
            return np.array([place[0], place[1], height]) + offset, 1.0
        return (eef, -1.0) if self.phase == RELEASE else (None, -1.0)

    def act(self, obs: dict, words: int) -> list[float]:
        if self.phase == APPROACH:
            self.target = self.grounding.target_for(words)
        if self.phase <= CARRY:
            self.destination = self.grounding.destination_for(words)
        self.trace.append((self.phase, self.target, self.destination))
        eef = np.asarray(obs["robot0_eef_pos"])
        if self.phase == CARRY and self.destination is None:  # nowhere to go yet: wait, the object lifted
            return command(self.hold + [0, 0, LIFT], eef, 1.0)
        goal, grip = self.goal(obs)
        if goal is None:
            self.phase = DONE
            return list(HOLD_ACTION)
        self.steps_in_phase += 1
        if (self.steps_in_phase >= GRIP_STEPS if self.phase in (CLOSE, RELEASE)
                else np.linalg.norm(goal - eef) < ARRIVED or self.steps_in_phase >= PHASE_LIMIT):
            if self.phase == DESCEND:
                self.hold = eef.copy()
            self.phase, self.steps_in_phase = self.phase + 1, 0
        return command(goal, eef, grip)


def command(goal: np.ndarray, eef: np.ndarray, grip: float) -> list[float]:
    """The OSC_POSE delta toward `goal` (position only, orientation kept) and the gripper command."""
    action = np.zeros(7)
    action[:3] = np.clip(POSITION_GAIN * (goal - eef), -1.0, 1.0)
    action[6] = grip
    return action.tolist()
