"""The two calls a rollout makes of a LIBERO-style environment (LIBERO's, or VLA-Arena's in its own process) that
differ from the environment's own: a step that renders no camera unless asked, and a reset that starts every episode
as the first after the environment was built. Both leave every trajectory as it was.

Cameras on demand. robosuite (1.4.0 for LIBERO, 1.5.1 for VLA-Arena: the same `Observable.update`) samples each
camera inside `env.step`, at a substep its sampling clock picks, so a picture rendered afterwards from the final state
would not be the picture the step returns. Instead the camera's sensor is swapped, for the steps nobody reads, for
one that returns a blank of its shape: the sampling clock, every other observable (the proprio state the policy
reads), physics, control and the success check run exactly as before, and a step that does render runs the real
sensor at the very substep it always did. Its observation is then the same bytes as with every step rendered.

The first reset, every time. LIBERO's and VLA-Arena's BDDL environments append their articulated fixtures' property
samplers (a cabinet's drawers, a stove's knob) to a list at every model load and draw from all of them at every
reset, so the k-th reset draws k more numbers before the placements and, from the same seed, puts the fixtures
elsewhere (libero_spatial task 4's cabinet moves by 1.6 cm from one reset to the next). Cutting the list back to its
length after construction makes every reset draw as the first one does, so an episode is the same whichever ran
before it in that environment. (openpi's client, lerobot-eval and VLA-Arena's evaluator reuse one environment per
task, so their episode k also depends on k.)

Imports only numpy: VLA-Arena's simulator process (`sim/arena_server.py`, another venv) imports it from beside
itself.
"""

from __future__ import annotations

import contextlib

import numpy as np


@contextlib.contextmanager
def cameras_off(robosuite_env):
    """Inside, every image observable (pictures, depth, segmentation) of `robosuite_env` samples a blank instead of
    rendering; yields their names. The real sensors are back on exit, whatever happens."""
    swapped = {}
    for name, observable in robosuite_env._observables.items():
        if observable.modality == "image":
            swapped[name] = observable._sensor
            # not set_sensor(): it calls the sensor once to check it, which would render
            observable._sensor = blank_sensor(observable)
    try:
        yield tuple(swapped)
    finally:
        for name, sensor in swapped.items():
            robosuite_env._observables[name]._sensor = sensor


def blank_sensor(observable):
    """A sensor that returns zeros of the observable's shape, of its modality (robosuite reads the modality off
    the sensor)."""
    blank = np.zeros(observable._data_shape, dtype=np.uint8)

    def sensor(_cache):
        return blank

    sensor.__modality__ = observable.modality
    return sensor


def step(env, action, render: bool = True):
    """`env.step(action)` of a LIBERO-style environment (its robosuite environment at `env.env`). With `render`
    False nothing is rendered and the observation has no picture: a key read by mistake is a KeyError, never a
    blank."""
    if render:
        return env.step(action)
    with cameras_off(env.env) as blanked:
        obs, reward, done, info = env.step(action)
    return {k: v for k, v in obs.items() if k not in blanked and k != "image-state"}, reward, done, info


def construction_samplers(env) -> int:
    """How many property samplers a LIBERO-style environment holds once built: what its first reset starts from."""
    return len(env.env.object_property_initializers)


def first_reset(env, samplers: int):
    """`env.reset()` drawing as the first reset after construction does (`samplers`: construction_samplers)."""
    del env.env.object_property_initializers[samplers:]
    return env.reset()
