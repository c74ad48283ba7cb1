"""A pool of Ray actors: each enters the stage's worker state once (a loaded backbone, a policy and its simulators,
GL renderers) and takes jobs one at a time until the plan is done.

Where: `RayOptions.address` (`auto` or HOST:PORT) joins a running cluster (`ray start --head` on one node, `ray
start --address HEAD:PORT` on the others); without one, `$RAY_ADDRESS`, else a local Ray bound to 127.0.0.1. Every
node runs the same repository and environment, and sees the stage's folders at the same path (a shared
filesystem): an actor works in the driver's working folder.

The fault model (tests/test_ray_cluster.py has a test of each):
- an actor's process dies (killed, a native crash, out of memory) or its node goes: the job it held goes back to
  the queue and runs on the next free actor; Ray restarts the lost actor (`RESTARTS` times) where the cluster has
  room, and it takes jobs again once it has entered its worker state. A job lost `JOB_ATTEMPTS` times stops the run.
- a job that raises (bad input that is not a reported problem, a bug), or a worker state that raises while an
  actor enters it (a checkpoint that does not load), stops the run with that error itself, as on the local executor.
- the driver dies: Ray ends its actors. A rerun resumes from the completion markers: a finished shard is skipped,
  an unfinished one was never visible (atomic writes) and runs again; the temporary files it left are removed.
- no node can hold one actor (--ray-cpus or --ray-gpus above every node's): one line before any actor starts;
  no actor placed later (every node gone): the run stops after `PLACEMENT_TIMEOUT_S` seconds without one, in one
  line naming what the cluster has.
- an address where no cluster answers (nothing listens, or something that is not Ray): one line within
  `CONNECT_TIMEOUT_S`, not Ray's minutes of retries.
"""

from __future__ import annotations

import os
import re
import sys
import time
from collections import Counter, deque
from typing import Any, Callable, Iterator

from premover_data import numerics
from premover_data.errors import ClusterError, first_line
from premover_data.executors.local import THREAD_VARIABLES

RESTARTS = 3  # per actor
JOB_ATTEMPTS = 3  # per job, counting only attempts lost with their actor
PLACEMENT_TIMEOUT_S = 600.0
CONNECT_TIMEOUT_S = 5.0
RESTART_POLL_S = 0.5
LOOPBACK = "127.0.0.1"


class StageActor:
    """One worker: the stage's worker state, entered in `__init__` (so a restarted actor re-enters it). An error
    while entering it is kept and raised by `node`, the driver's first call: an actor whose constructor raised
    would be lost to Ray with the error folded into its death notice."""

    def __init__(self, fn: Callable, stage, cwd: str, env: dict[str, str]):
        os.chdir(cwd)
        os.environ.update(env)
        self._fn, self._stage, self._failed = fn, stage, None
        try:
            self._worker = stage.worker()
            self._state = self._worker.__enter__()
        except Exception as exc:  # noqa: BLE001 - raised again by node(), to the driver
            self._failed = exc

    def node(self) -> str:
        import ray

        if self._failed is not None:
            raise self._failed
        return ray.get_runtime_context().get_node_id()

    def run(self, job) -> Any:
        return self._fn(self._stage, self._state, job)

    def close(self) -> None:
        if self._failed is None:
            self._worker.__exit__(None, None, None)


def keep_loopback() -> None:
    """Let 127.0.0.1 be a node's address. Ray (2.61) replaces a loopback address with the machine's network
    address wherever it takes one (`ray start --node-ip-address`, `ray.init`'s address and node address), so a
    cluster asked to stay on this machine would listen on the network."""
    from ray._private import services

    if getattr(services.resolve_ip_for_localhost, "keeps_loopback", False):
        return
    resolve = services.resolve_ip_for_localhost

    def resolve_but_loopback(host: str) -> str:
        return host if host == LOOPBACK else resolve(host)

    resolve_but_loopback.keeps_loopback = True
    services.resolve_ip_for_localhost = resolve_but_loopback


def is_loopback(address: str | None) -> bool:
    return address is None or address.rsplit(":", 1)[0] in (LOOPBACK, "localhost")


def resolve(address: str) -> str:
    """HOST:PORT of a cluster address; `auto`: the cluster Ray last started on this machine (its address file, else
    its one running GCS process)."""
    if address != "auto":
        return address
    from ray._private.services import canonicalize_bootstrap_address_or_die

    keep_loopback()  # a cluster on 127.0.0.1 is found at 127.0.0.1, not at the machine's network address
    try:
        return canonicalize_bootstrap_address_or_die("auto")
    except ConnectionError as exc:
        raise ClusterError(f"--ray-address auto: no Ray cluster runs on this machine: {first_line(exc)}") from None


def check_reachable(address: str) -> None:
    """One line, within `CONNECT_TIMEOUT_S`, when no Ray cluster answers at HOST:PORT: nothing listens there, or
    something that is not Ray's GCS (a dashboard's port, any HTTP server, a proxy); Ray itself would retry for
    minutes, warning every few seconds. The probe is the GCS's own CheckAlive call over gRPC, with a deadline; a
    cluster that asks for its authentication token has answered as Ray."""
    import grpc
    from ray.core.generated import gcs_service_pb2, gcs_service_pb2_grpc

    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ClusterError(f"--ray-address {address}: not auto or HOST:PORT")
    channel = grpc.insecure_channel(address)
    try:
        stub = gcs_service_pb2_grpc.NodeInfoGcsServiceStub(channel)
        stub.CheckAlive(gcs_service_pb2.CheckAliveRequest(), timeout=CONNECT_TIMEOUT_S)
    except grpc.RpcError as exc:
        if exc.code() != grpc.StatusCode.UNAUTHENTICATED:
            raise ClusterError(f"--ray-address {address}: no Ray cluster answers there ({_unanswered(exc)}): "
                               f"start one (`ray start --head`) or correct the address") from None
    finally:
        channel.close()


def _unanswered(exc) -> str:
    """What a failed probe met, in a few words: nothing listening, silence, or something other than Ray."""
    import grpc

    details = " ".join((exc.details() or "").split())
    if "Connection refused" in details:
        return "Connection refused: nothing listens there"
    if exc.code() == grpc.StatusCode.DEADLINE_EXCEEDED:
        return f"no answer within {CONNECT_TIMEOUT_S:g} s"
    said = re.sub(r"^.*last error: [A-Z_]+: (ipv4|ipv6|unix):\S+: ", "", details)
    return f"something answers, but not as Ray: {exc.code().name}: {said[:120]}"


def connect(address: str | None) -> Any:
    """`ray`, initialised: the cluster at `address` (or $RAY_ADDRESS), else a new local Ray on 127.0.0.1 (never a
    cluster that happens to run on the machine: Ray's own default would join it)."""
    import ray

    if ray.is_initialized():
        return ray
    address = address or os.environ.get("RAY_ADDRESS") or None
    if address is not None:
        address = resolve(address)
        check_reachable(address)
    # every actor's process, on any node, starts with the driver's numeric floor (numerics.py) and GL platform
    env_vars = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), **numerics.environment()}
    kwargs: dict[str, Any] = {"log_to_driver": False, "include_dashboard": False,
                              "runtime_env": {"env_vars": env_vars}}
    if is_loopback(address):
        keep_loopback()
        kwargs["_node_ip_address"] = LOOPBACK
    try:
        ray.init(address=address or "local", **kwargs)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise ClusterError(f"--ray-address {address}: cannot join the Ray cluster: {first_line(exc)}") from None
    return ray


def actors_that_fit(resources: dict[str, float], cpus: float, gpus: float) -> int:
    """How many actors of `cpus` CPUs and `gpus` GPUs one node's resources hold."""
    fits = [int(resources.get("CPU", 0) // cpus)] if cpus > 0 else []
    if gpus > 0:
        fits.append(int(resources.get("GPU", 0) // gpus))
    return min(fits) if fits else 1


def cluster_fit(nodes: list[dict], cpus: float, gpus: float) -> int:
    """How many actors the cluster's alive nodes hold, node by node (an actor never spans two)."""
    return sum(actors_that_fit(n.get("Resources", {}), cpus, gpus) for n in nodes if n.get("Alive"))


def raised(exc) -> BaseException:
    """The error a job or a worker state raised inside an actor, as it was raised (Ray wraps it)."""
    return exc.cause if isinstance(getattr(exc, "cause", None), BaseException) else exc


def run_ray(fn: Callable, stage, jobs: list, options, facts: dict) -> Iterator[Any]:
    if not jobs:
        return
    ray = connect(options.address)
    from ray.exceptions import ActorUnavailableError, GetTimeoutError, RayActorError, RayTaskError

    gpus = stage.num_gpus if options.gpus is None else options.gpus
    fit = cluster_fit(ray.nodes(), options.cpus, gpus)
    if fit < 1:
        raise ClusterError(f"no node of the Ray cluster ({_describe(ray.cluster_resources())} in all) holds an actor "
                           f"of {options.cpus:g} CPUs and {gpus:g} GPUs: lower --ray-cpus/--ray-gpus or add nodes")
    count = min(options.actors or fit, len(jobs))
    threads = str(max(1, int(options.cpus)))  # Mesa's rasterizer and OpenMP's pool; torch runs the stage's own
    env = {name: os.environ.get(name, threads) for name in THREAD_VARIABLES}
    actor_class = ray.remote(num_cpus=options.cpus, num_gpus=gpus, max_restarts=RESTARTS,
                             max_task_retries=0)(StageActor)
    actors = [actor_class.remote(fn, stage, os.getcwd(), env) for _ in range(count)]
    facts.update(executor="ray", actors=count, cpus_per_actor=options.cpus, gpus_per_actor=gpus)
    per_node: Counter[str] = Counter()
    queue, lost = deque(range(len(jobs))), Counter()
    running: dict[Any, tuple[Any, int, str]] = {}  # a job's result ref -> its actor, job index, node
    waiting = {actor.node.remote(): actor for actor in actors}  # ready once the actor has entered its state
    idle: list[tuple[Any, str]] = []
    remaining, finished, last_loss = len(jobs), False, ""

    def dispatch() -> None:
        while idle and queue:
            actor, node = idle.pop()
            index = queue.popleft()
            running[actor.run.remote(jobs[index])] = (actor, index, node)

    try:
        last_progress = time.monotonic()
        while remaining:
            if not running and not waiting:
                raise ClusterError(f"{stage.name}: every Ray actor was lost ({RESTARTS} restarts each), {remaining} "
                                   f"jobs not run; last: {last_loss}")
            ready, _ = ray.wait([*running, *waiting], num_returns=1, timeout=10.0)
            if not ready:
                if not running and time.monotonic() - last_progress > PLACEMENT_TIMEOUT_S:
                    raise ClusterError(f"no Ray actor could be placed for {PLACEMENT_TIMEOUT_S:.0f} s; the cluster "
                                       f"has {_describe(ray.cluster_resources())}")
                continue
            ref = ready[0]
            last_progress = time.monotonic()
            if ref in waiting:
                actor = waiting.pop(ref)
                try:
                    idle.append((actor, ray.get(ref)))
                except RayTaskError as exc:  # its worker state raised: the stage's own error
                    raise raised(exc) from None
                except ActorUnavailableError:  # Ray is restarting it: ask again until it is back (or dead)
                    time.sleep(RESTART_POLL_S)
                    waiting[actor.node.remote()] = actor
                    continue
                except RayActorError as exc:  # lost for good: its restarts used up
                    last_loss = first_line(exc)
                    continue
                dispatch()
                continue
            actor, index, node = running.pop(ref)
            try:
                result = ray.get(ref)
            except RayTaskError as exc:  # the job raised: the run stops with its error, as on the local executor
                raise raised(exc) from None
            except RayActorError as exc:
                lost[index] += 1
                last_loss = first_line(exc)
                if lost[index] >= JOB_ATTEMPTS:
                    raise ClusterError(f"{stage.name}: job {index} was lost with its Ray actor {lost[index]} "
                                       f"times; last: {last_loss}") from None
                print(f"{stage.name}: a Ray actor was lost (node {node[:8]}); its job runs again",
                      file=sys.stderr)
                queue.appendleft(index)
                waiting[actor.node.remote()] = actor  # answers once Ray has restarted it
                dispatch()
                continue
            remaining -= 1
            per_node[node] += 1
            idle.append((actor, node))
            dispatch()
            yield result
        finished = True
    finally:
        if finished:
            closing = [actor.close.remote() for actor, _ in idle]
            try:
                ray.get(closing, timeout=120)
            except (GetTimeoutError, RayActorError):
                pass
        for actor in actors:
            ray.kill(actor)
        facts.update(jobs_per_node=dict(sorted(per_node.items())), nodes=len(per_node), lost_jobs=sum(lost.values()))


def _describe(resources: dict[str, float]) -> str:
    return ", ".join(f"{resources.get(k, 0):g} {k}s" for k in ("CPU", "GPU"))
