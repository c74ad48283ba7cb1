import os
import shutil

import pytest

from premover_data.executors.local import worker_env  # stdlib only: starts no thread
from premover_data.executors.threads import usable_cores

os.environ.setdefault("MUJOCO_GL", "egl")
# pytest-xdist's workers (-n): each its share of the cores for Mesa's rasterizer and torch, as the local executor
# gives its workers, before anything starts their threads; unshared, two workers' spinning OpenMP and llvmpipe
# threads made the rendering tests several times slower
os.environ.update(worker_env(int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))))

from tests.factories import fast_replay_config, make_demo_dir  # noqa: E402

# With --fail-on-skip (CI), a skip fails the run unless it is a `sample_data` test skipped for this reason: a
# missing install step (ray, openpi-client, .venv-arena, ...) must fail CI, not pass as a skip. Only the team's
# sample recordings may be absent from a clone, and with --require-sample-data (CI's run in the checkout) not even
# they. An expected failure (xfail) is a failure CI does not accept either: there is none to allow.
ALLOWED_SKIPS = {"sample_data": "the team's sample recordings"}  # marker -> the words its skip reason holds


def pytest_addoption(parser):
    parser.addoption("--fail-on-skip", action="store_true",
                     help="a skip fails the run, except a sample_data test's for the sample recordings' absence; an "
                          "xfail fails it too (CI)")
    parser.addoption("--require-sample-data", action="store_true",
                     help="with --fail-on-skip: the sample recordings' absence fails the run too")


def pytest_configure(config):
    # on the controller only: pytest-xdist's workers send it their reports, their modules' skips included
    if config.getoption("--fail-on-skip") and not hasattr(config, "workerinput"):
        allowed = {} if config.getoption("--require-sample-data") else ALLOWED_SKIPS
        config.pluginmanager.register(SkipGuard(allowed), "skip-guard")


def pytest_collection_modifyitems(items):
    """The longest first: a long test left for the end keeps one worker busy while the others idle. The `slow`
    tests before the rest, the longer of them first by their `slow(seconds=...)` (a rough cost on 2 cores, 60
    unless given; it orders, nothing else). xdist hands out its groups first, the largest first, then these in
    this order, two to a worker at a time (the second tier took 1670 s in collection order; a model of that
    hand-out with its measured durations gives 1653 s so and 1531 s in this order)."""
    def cost(item) -> float:
        return max((mark.kwargs.get("seconds", 60) for mark in item.iter_markers("slow")), default=0)

    items.sort(key=lambda item: -cost(item))


def pytest_xdist_auto_num_workers(config):
    """`-n auto`: a worker per core, at most 4 (each builds the session's fixtures and holds a LIBERO scene, a
    tiny pi05 and its renderers: about 3 GB). Tests whose fixtures are costly or that share the machine's Ray
    processes run on one worker together: their `xdist_group`."""
    return max(1, min(usable_cores(), 4))


class SkipGuard:
    """Collects the skips (and xfails) that are not allowed; the session fails if there is one."""

    def __init__(self, allowed: dict[str, str]):
        self.allowed, self.unexpected = allowed, []

    def note(self, report):
        if not report.skipped:
            return
        if hasattr(report, "wasxfail"):
            self.unexpected.append(f"{report.nodeid}: an expected failure (xfail): {report.wasxfail}")
            return
        reason = report.longrepr[-1] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        marks = getattr(report, "keywords", {})  # a test's markers; a module's collection report has none
        if not any(mark in marks and words in reason for mark, words in self.allowed.items()):
            self.unexpected.append(f"{report.nodeid}: {reason}")

    def pytest_runtest_logreport(self, report):  # a test's skip
        self.note(report)

    def pytest_collectreport(self, report):  # a module's: importorskip at its top
        self.note(report)

    def pytest_sessionfinish(self, session):
        if self.unexpected:
            print(f"\n--fail-on-skip: {len(self.unexpected)} skipped for a reason tests/conftest.py does not allow "
                  f"(ALLOWED_SKIPS, --require-sample-data):", *self.unexpected, sep="\n  ")
            session.exitstatus = 1


def built_once(tmp_path_factory, name: str, build):
    """`build(folder)`'s result, built once per test session whatever the number of xdist workers: the first worker
    to ask builds it in the session's common temporary folder under a file lock, the others wait for it and read
    its result (pickled) and folder. So every worker reads the same files (the same paths in their records)."""
    import pickle

    from filelock import FileLock

    root = tmp_path_factory.getbasetemp()
    root = root.parent if "PYTEST_XDIST_WORKER" in os.environ else root  # the session's, shared by its workers
    result = root / f"{name}.pickle"
    with FileLock(str(root / f"{name}.lock")):
        if not result.is_file():
            folder = root / name
            shutil.rmtree(folder, ignore_errors=True)  # a build that failed in another worker
            folder.mkdir()
            result.write_bytes(pickle.dumps(build(folder)))
    return pickle.loads(result.read_bytes())


@pytest.fixture(scope="session")
def demo_file(tmp_path_factory):
    """A synthesized LIBERO demo file (2 demos, 40 steps) in a real LIBERO scene. Read-only: copy to modify."""
    return built_once(tmp_path_factory, "demos", make_demo_dir)


@pytest.fixture(scope="session")
def replayed(demo_file, tmp_path_factory):
    """(ReplayResult, frames folder) of `demo_file` replayed with the fast test config. Read-only."""
    from premover_data import api

    return built_once(tmp_path_factory, "frames",
                      lambda out: (api.replay(out, fast_replay_config(), files=[demo_file]), out))


@pytest.fixture(scope="session")
def v2_replayed(demo_file, tmp_path_factory):
    """The test demos with demo_0's gripper made to close first at step 9, replayed under v2 (every 8th step):
    (frames folder, demo_1's own grasp step). Read-only."""
    import h5py

    from premover_data import api
    from premover_data.recipes import Recipe, grasp_step
    from premover_data.stages.replay import ReplayConfig
    from tests.factories import copy_file

    def build(out):
        changed = copy_file(demo_file, out / "demos" / demo_file.name)
        with h5py.File(changed, "a") as f:
            actions = f["data/demo_0/actions"][()]
            actions[:, -1] = -1.0
            actions[9:, -1] = 1.0
            f["data/demo_0/actions"][...] = actions
            own = grasp_step(f["data/demo_1/actions"][()])
        api.replay(out / "v2", ReplayConfig(**{**vars(fast_replay_config()), "recipe": Recipe.v2}), files=[changed])
        return out / "v2", own

    return built_once(tmp_path_factory, "v2_frames", build)


@pytest.fixture(scope="session")
def v2_cached(v2_replayed, backbone_dir, tmp_path_factory):
    """(v2 prefixes folder, v2 cache folder of layers 3 and 12) of the v2 test frames on the tiny backbone."""
    from premover_data import api
    from premover_data.recipes import Recipe
    from premover_data.stages.cache_hidden import CacheConfig
    from premover_data.stages.prefixes import PrefixesConfig

    def build(out):
        api.prefixes(v2_replayed[0], out / "prefixes", PrefixesConfig(recipe=Recipe.v2))
        api.cache_hidden(v2_replayed[0], out / "prefixes", out / "hidden",
                         CacheConfig(checkpoint=str(backbone_dir), batch_size=8, recipe=Recipe.v2, layers=(3, 12)))
        return out / "prefixes", out / "hidden"

    return built_once(tmp_path_factory, "v2_hidden", build)


@pytest.fixture(scope="session")
def backbone_dir(demo_file, tmp_path_factory):
    """The tiny random-init pi05 checkpoint (seed 0), with openpi's action statistics of the test demos, as the
    embedded default's backbone carries its demos'."""
    pytest.importorskip("lerobot")
    from premover_data import api

    return built_once(tmp_path_factory, "backbone", lambda out: api.make_backbone(out, demos=demo_file.parent))


@pytest.fixture(scope="session")
def groot_dir(demo_file, tmp_path_factory):
    """The tiny random-init GR00T-N1.7 checkpoint (seed 0), its statistics.json from the test demos."""
    pytest.importorskip("diffusers")
    from premover_data import api

    return built_once(tmp_path_factory, "groot", lambda out: api.make_backbone(out, demos=demo_file.parent,
                                                                               backbone="groot"))


@pytest.fixture(scope="session")
def prefixes_dir(replayed, tmp_path_factory):
    from premover_data import api
    from premover_data.stages.prefixes import PrefixesConfig

    def build(out):
        api.prefixes(replayed[1], out, PrefixesConfig())
        return out

    return built_once(tmp_path_factory, "prefixes", build)


@pytest.fixture(scope="session")
def cached(replayed, prefixes_dir, backbone_dir, tmp_path_factory):
    """(CacheResult, cache folder, CacheConfig) of the test frames and prefixes on the tiny backbone."""
    from premover_data import api
    from premover_data.stages.cache_hidden import CacheConfig

    config = CacheConfig(checkpoint=str(backbone_dir), batch_size=8)
    return built_once(tmp_path_factory, "hidden",
                      lambda out: (api.cache_hidden(replayed[1], prefixes_dir, out, config), out, config))


@pytest.fixture(scope="session")
def heads_file(cached, replayed, tmp_path_factory):
    """Heads trained one epoch on the test cache (the rollout tests' heads). Read-only."""
    from premover_data.stages.train_heads import TrainConfig, train

    def build(out):
        train(cached[1], replayed[1], out, TrainConfig(epochs=1, lr=1e-3, batch_size=16, eval_split="train",
                                                       device="cpu"))
        return out / "heads.safetensors"

    return built_once(tmp_path_factory, "rollout_heads", build)
