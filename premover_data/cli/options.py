"""Options shared by every command, defined once; defaults come from the stages' config dataclasses."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from premover_data.errors import ConfigError
from premover_data.executors import Executor

Out = Annotated[Path, typer.Option("--out", help="Folder the stage writes its outputs under.")]
Workers = Annotated[int, typer.Option("--workers", min=1, help="Local worker processes (one GL context each).")]
Seed = Annotated[int, typer.Option("--seed", help="Seed: same inputs, parameters and seed give the same bytes.")]
Threads = Annotated[int, typer.Option("--threads", min=1, help="torch's CPU threads per worker (a local process, a "
                                                           "Ray actor, this process): fixed and recorded, because a "
                                                           "CPU forward's rounding depends on it; the same value "
                                                           "gives the same bytes whichever executor, worker count "
                                                           "or machine. On a CPU scale with --workers.")]
Device = Annotated[str, typer.Option("--device", help="auto (cuda when available), cpu, cuda, cuda:1, ...")]
Splits = Annotated[str, typer.Option("--splits", help="The splits to process, each whole or as NAME:N (the first N demos "
                                                      "of each task), e.g. train,calibration,evaluation:3 (the real "
                                                      "pipelines: evaluation episodes are rollout initial states, "
                                                      "a few suffice offline). Empty: all.")]
ExecutorOption = Annotated[Executor, typer.Option("--executor", help="local (processes) or ray (a pool of Ray actors, "
                                                                     "each entering the stage's worker state once: "
                                                                     "see --ray-address).")]
RayAddress = Annotated[Optional[str], typer.Option("--ray-address", help="With --executor ray: auto or HOST:PORT joins "
                                                                       "a running cluster (every node with this "
                                                                       "repository, its .venv and the data folders "
                                                                       "at the same paths); default $RAY_ADDRESS, "
                                                                       "else a local Ray on 127.0.0.1.")]
RayActors = Annotated[int, typer.Option("--ray-actors", min=0, help="With --executor ray: actors (workers); 0: as "
                                                                   "many as the cluster's CPUs, or GPUs for a GPU "
                                                                   "stage, hold.")]
RayCpus = Annotated[float, typer.Option("--ray-cpus", min=0.0, help="With --executor ray: CPUs per actor.")]
RayGpus = Annotated[Optional[float], typer.Option("--ray-gpus", min=0.0, help="With --executor ray: GPUs per actor, "
                                                                             "a fraction to share one (0.5: two "
                                                                             "per GPU); default 1 for a stage on "
                                                                             "cuda, else 0.")]


def int_list(text: str) -> tuple[int, ...]:
    """'0,2,5-7' -> (0, 2, 5, 6, 7)."""
    out: list[int] = []
    try:
        for part in filter(None, (p.strip() for p in text.split(","))):
            if "-" in part:
                a, b = part.split("-", 1)
                out.extend(range(int(a), int(b) + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise ConfigError(f"{text!r} is not a list of integers and ranges such as 0,2,5-7") from None
    return tuple(out)


def str_list(text: str) -> tuple[str, ...]:
    return tuple(filter(None, (p.strip() for p in text.split(","))))


def float_list(text: str) -> tuple[float, ...]:
    """'0,0.1,0.2' -> (0.0, 0.1, 0.2)."""
    try:
        return tuple(float(p) for p in str_list(text))
    except ValueError:
        raise ConfigError(f"{text!r} is not a list of numbers such as 0,0.1,0.2") from None
