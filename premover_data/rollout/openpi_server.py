"""A policy server that speaks openpi's websocket protocol, so that openpi's own clients (examples/libero/main.py,
VLA-Arena's `models/openpi/evaluator.py`) can drive the rollout's policy exactly as they drive openpi's server.

The protocol is openpi_client's (`websocket_client_policy.WebsocketClientPolicy`): on connecting, the server sends
its metadata; then each request is an observation packed with openpi_client's `msgpack_numpy` and each reply the
action dict, `{"actions": (chunk, 7)}`; a reply that is a string is an error, which the client raises. The
observation is openpi's LIBERO one: `observation/image` and `observation/wrist_image` (uint8, already resized by
the client with openpi_client's `image_tools.resize_with_pad`), `observation/state` (8-d), `prompt`.

Each request is one forward of the rollout's own policy path (rollout/observation.py's `policy_batch`,
rollout/policy.py's `policy_forward`; backbones/actions.py), on the whole prompt, with the noise of
`episode_noise(seed, task, episode)`: the forwards the rollout's `full` protocol runs for that episode with the
prompt visible from the first step (`--steps-per-token 0`). `alpha` < 1 serves Premover's injection too.

With `--actions FILE.npy` it serves a recorded episode instead, (T, 7) robot commands as the simulator took them:
request i gets rows 5 i on (`REPLAN_STEPS` of them then the next request's, as openpi's client executes 5 of each
chunk), padded with LIBERO's dummy action past the end. A demonstration's own actions from its own initial state:
what lets an episode that succeeds (the scripted policy's, rollout/scripted.py, which needs the objects' positions
that these clients never send) be replayed through the clients' own loops and their success checks.

Bounded: it binds 127.0.0.1 only, serves one connection, answers at most `max_requests` requests (the next gets an
error string, which ends the client's episode), and shuts down after `timeout` seconds whatever happens.
"""

from __future__ import annotations

import argparse
import sys
import threading
from pathlib import Path

import numpy as np

OPENPI_VIEWS = {"observation/image": "agentview", "observation/wrist_image": "eye_in_hand"}


def make_handler(premover, postprocess, generator, max_requests: int, served: list):
    from openpi_client import msgpack_numpy

    from premover_data.rollout.observation import policy_batch
    from premover_data.rollout.policy import policy_forward

    packer = msgpack_numpy.Packer()
    slots = list(zip(premover.prefix.config.image_features, premover.prefix.slots))

    def handler(connection) -> None:
        connection.send(packer.pack({"server": "premover-data", "alpha": premover.alpha}))
        for message in connection:
            if len(served) >= max_requests:
                connection.send(f"premover-data: the request limit ({max_requests}) is reached")
                continue
            obs = msgpack_numpy.unpackb(message)
            images = {view: np.asarray(obs[key]) for key, view in OPENPI_VIEWS.items()}
            state = np.asarray(obs["observation/state"], dtype=np.float32)
            out, _ = policy_forward(premover, policy_batch(images, state, slots), str(obs["prompt"]), state,
                                    generator)
            actions = postprocess(out.actions)[0]
            served.append(actions)
            connection.send(packer.pack({"actions": actions}))

    return handler


def recorded_handler(actions: np.ndarray, max_requests: int, served: list):
    """Serve `actions` (T, 7) in order, a chunk of openpi's replan interval a request."""
    from openpi_client import msgpack_numpy

    from premover_data.rollout.episode import HOLD_ACTION, REPLAN_STEPS

    packer = msgpack_numpy.Packer()

    def handler(connection) -> None:
        connection.send(packer.pack({"server": "premover-data", "recorded": len(actions)}))
        for _message in connection:
            if len(served) >= max_requests:
                connection.send(f"premover-data: the request limit ({max_requests}) is reached")
                continue
            start = REPLAN_STEPS * len(served)
            chunk = np.asarray(actions[start:start + REPLAN_STEPS], dtype=np.float64).reshape(-1, 7)
            chunk = np.vstack([chunk, np.tile(HOLD_ACTION, (REPLAN_STEPS - len(chunk), 1))])
            served.append(chunk)
            connection.send(packer.pack({"actions": chunk}))

    return handler


def serve(heads_file: Path | None, checkpoint: str | None, seed: int, task: str | None, episode: int | None,
          alpha: float = 1.0, max_requests: int = 1 << 30, timeout: float = 600.0, device: str = "cpu",
          norm_stats: str | None = None, port: int = 0, ready=print, actions: np.ndarray | None = None) -> int:
    """Serve one client on 127.0.0.1:`port` (0: a free one); `ready` is called with the port once it listens.
    The policy with its heads, or the recorded `actions`. Returns the requests answered."""
    from websockets.sync.server import serve as websocket_serve

    served: list = []
    if actions is not None:
        handler = recorded_handler(actions, max_requests, served)
    else:
        from premover_data.rollout.episode import episode_noise
        from premover_data.rollout.policy import load_premover

        premover, postprocess = load_premover(heads_file, checkpoint, device, norm_stats)
        premover.alpha = float(alpha)
        premover.reset()
        handler = make_handler(premover, postprocess, episode_noise(seed, task, episode), max_requests, served)
    with websocket_serve(lambda c: (handler(c), server.shutdown()), "127.0.0.1", port, compression=None,
                         max_size=None) as server:
        timer = threading.Timer(timeout, server.shutdown)
        timer.daemon = True
        timer.start()
        ready(server.socket.getsockname()[1])
        server.serve_forever()
        timer.cancel()
    return len(served)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("heads", type=Path, nargs="?")
    parser.add_argument("--checkpoint")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--task", help="the task's name, as the rollout's episode noise keys it")
    parser.add_argument("--episode", type=int)
    parser.add_argument("--actions", type=Path, help="serve this recorded episode's actions (.npy, T x 7) instead")
    parser.add_argument("--alpha", type=float, default=1.0)
    parser.add_argument("--max-requests", type=int, default=1 << 30)
    parser.add_argument("--timeout", type=float, default=600.0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--norm-stats", default=None)
    parser.add_argument("--port", type=int, default=0)
    args = parser.parse_args(argv)
    if args.actions is None and None in (args.heads, args.checkpoint, args.task, args.episode):
        parser.error("the policy needs HEADS, --checkpoint, --task and --episode (or serve --actions FILE)")

    def ready(port: int) -> None:
        print(f"listening 127.0.0.1:{port}", flush=True)

    served = serve(args.heads, args.checkpoint, args.seed, args.task, args.episode, args.alpha, args.max_requests,
                   args.timeout, args.device, args.norm_stats, args.port, ready,
                   None if args.actions is None else np.load(args.actions))
    print(f"served {served} requests", file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
