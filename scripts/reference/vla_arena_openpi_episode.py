"""One episode of VLA-Arena's own openpi evaluator (vla_arena/models/openpi/evaluator.py in the vla-arena 1.0.0
wheel: openpi's examples/libero/main.py loop, with openpi_client's image tools and websocket client), run as it is,
in VLA-Arena's venv (.venv-arena), against a policy server on 127.0.0.1 (premover_data/rollout/openpi_server.py).

The evaluator's `run_episode` runs unchanged; around it this driver does what its `eval_vla_arena` and `run_task`
do for one trial (the environment built with `get_vla_arena_env`'s arguments, numpy seeded with its `seed`, the
task's initial state), and records what the loop sends to the simulator: every action, and the robot's eef position
and the `done` flag after each.

The seed is set after the environment is built, as openpi's own client does (examples/libero/main.py:
`_get_libero_env` builds, then `env.seed(seed)`; VLA-Arena's `seed()` fails under robosuite 1.5.1, so numpy's, which
is what LIBERO's does). It matters: every `reset` rebuilds the scene and samples the fixtures' poses (a cabinet, a
stove: bodies without joints, so the initial state does not hold them) from numpy's generator, and building the
environment draws from it too. `eval_vla_arena` seeds once before building anything, for a whole suite's run; the
rollout seeds each episode's simulator right before its reset, so that no episode depends on the ones before it.
This trial is the first episode after building and seeding, which both conventions agree on.

Two stand-ins, for what this trial does not use:
- VLA-Arena's benchmark module imports torch, only to `torch.load` init-state files; the simulator venv has no
  torch, and the initial state comes from the caller (an .npy file), so a stand-in module takes the import;
- the BDDL file is any the simulator builds (a LIBERO task, say), not only one of VLA-Arena's task map.

    .venv-arena/bin/python scripts/reference/vla_arena_openpi_episode.py --port P --bddl FILE --init STATE.npy \\
        --prompt "pick up ..." --out episode.json [--suite libero_spatial]

Writes {"success", "actions", "eef_pos", "done", "wait_steps", "replan_steps"} as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import types


class Recorded:
    """The simulator, with every step's action and outcome written down."""

    def __init__(self, env):
        self.env, self.actions, self.eef_pos, self.done = env, [], [], []

    def step(self, action, **how):  # how: our loop's render flag (sim/rollout_calls.py); the evaluator passes none
        obs, reward, done, info = self.env.step(action, **how)
        self.actions.append([float(a) for a in action])
        self.eef_pos.append([float(x) for x in obs["robot0_eef_pos"]])
        self.done.append(bool(done))
        return obs, reward, done, info

    def __getattr__(self, name):
        return getattr(self.env, name)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--bddl", required=True)
    parser.add_argument("--init", required=True, help="the initial state, an .npy file")
    parser.add_argument("--prompt", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--suite", default="libero_spatial", help="the evaluator's task_suite_name")
    args = parser.parse_args(argv)

    sys.modules.setdefault("torch", types.ModuleType("torch"))  # see the module's docstring
    import numpy as np
    from openpi_client import websocket_client_policy
    from vla_arena.models.openpi import evaluator
    from vla_arena.vla_arena.envs import OffScreenRenderEnv

    cfg = evaluator.GenerateConfig(host="127.0.0.1", port=args.port, task_suite_name=args.suite,
                                   save_video_mode="none")
    env = OffScreenRenderEnv(bddl_file_name=args.bddl, camera_heights=evaluator.VLA_ARENA_ENV_RESOLUTION,
                             camera_widths=evaluator.VLA_ARENA_ENV_RESOLUTION, camera_offset=cfg.camera_offset,
                             color_randomize=cfg.randomize_color, add_noise=cfg.add_noise,
                             light_adjustment=cfg.adjust_light)
    np.random.seed(cfg.seed)  # after building the env, as openpi's _get_libero_env seeds it: see the docstring
    recorded = Recorded(env)
    client = websocket_client_policy.WebsocketClientPolicy(cfg.host, cfg.port)
    success, _, _ = evaluator.run_episode(cfg, recorded, args.prompt, np.load(args.init), None, client)
    env.close()
    with open(args.out, "w") as f:
        json.dump({"success": bool(success), "actions": recorded.actions, "eef_pos": recorded.eef_pos,
                   "done": recorded.done, "wait_steps": cfg.num_steps_wait, "replan_steps": cfg.replan_steps}, f)


if __name__ == "__main__":
    main()
