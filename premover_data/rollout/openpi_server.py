"""A policy server that speaks openpi's websocket protocol, so that openpi's own clients (examples/libero/main.py,
VLA-Arena's `models/openpi/evaluator.py`) can drive the rollout's policy exactly as they drive openpi's server.

The protocol is openpi_client's (`websocket_client_policy.WebsocketClientPolicy`): on connecting, the server sends
its metadata; then each request is an observation packed with openpi_client's `msgpack_numpy` and each reply the
action dict, `{"actions": (chunk, 7)}`; a reply that is a string is an error, which the client raises. The
observation is openpi's LIBERO one: `observation/image` and `observation/wrist_image` (uint8, already resized by
the client with openpi_client's `image_tools.resize_with_pad`), `observation/state` (8-d), `prompt`.

Each request is one forward of the rollout's own policy path (rollout/episode.py: `policy_batch`,
`policy_forward`; backbones/actions.py), on the whole prompt, with the noise of `episode_noise(seed, task,
episode)`: the forwards the rollout's `full` protocol runs for that episode with the prompt visible from the first
step (`--steps-per-token 0`). `alpha` < 1 serves Premover's injection too.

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

    from premover_data.rollout.episode import policy_batch, policy_forward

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


def serve(heads_file: Path, checkpoint: str, seed: int, task: str, episode: int, alpha: float = 1.0,
          max_requests: int = 1 << 30, timeout: float = 600.0, device: str = "cpu", norm_stats: str | None = None,
          port: int = 0, ready=print) -> int:
    """Serve one client on 127.0.0.1:`port` (0: a free one); `ready` is called with the port once it listens.
    Returns the requests answered."""
    from websockets.sync.server import serve as websocket_serve

    from premover_data.rollout.episode import episode_noise
    from premover_data.rollout.policy import load_premover

    premover, postprocess = load_premover(heads_file, checkpoint, device, norm_stats)
    premover.alpha = float(alpha)
    premover.reset()
    served: list = []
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
    parser.add_argument("heads", type=Path)
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--task", required=True, help="the task's name, as the rollout's episode noise keys it")
    parser.add_argument("--episode", type=int, required=True)
    parser.add_argument("--alpha", type=float, default=1.0)
    parser.add_argument("--max-requests", type=int, default=1 << 30)
    parser.add_argument("--timeout", type=float, default=600.0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--norm-stats", default=None)
    parser.add_argument("--port", type=int, default=0)
    args = parser.parse_args(argv)

    def ready(port: int) -> None:
        print(f"listening 127.0.0.1:{port}", flush=True)

    served = serve(args.heads, args.checkpoint, args.seed, args.task, args.episode, args.alpha, args.max_requests,
                   args.timeout, args.device, args.norm_stats, args.port, ready)
    print(f"served {served} requests", file=sys.stderr, flush=True)


if __name__ == "__main__":
    main()
