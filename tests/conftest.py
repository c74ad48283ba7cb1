import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from tests.factories import fast_replay_config, make_demo_dir  # noqa: E402


@pytest.fixture(scope="session")
def demo_file(tmp_path_factory):
    """A synthesized LIBERO demo file (2 demos, 40 steps) in a real LIBERO scene. Read-only: copy to modify."""
    return make_demo_dir(tmp_path_factory.mktemp("demos"))


@pytest.fixture(scope="session")
def replayed(demo_file, tmp_path_factory):
    """(ReplayResult, frames folder) of `demo_file` replayed with the fast test config. Read-only."""
    from premover_data import api

    out = tmp_path_factory.mktemp("frames")
    return api.replay(out, fast_replay_config(), files=[demo_file]), out


@pytest.fixture(scope="session")
def backbone_dir(demo_file, tmp_path_factory):
    """The tiny random-init pi05 checkpoint (seed 0), with openpi's action statistics of the test demos, as the
    embedded default's backbone carries its demos'."""
    pytest.importorskip("lerobot")
    from premover_data import api

    return api.make_backbone(tmp_path_factory.mktemp("backbone"), demos=demo_file.parent)


@pytest.fixture(scope="session")
def prefixes_dir(replayed, tmp_path_factory):
    from premover_data import api
    from premover_data.stages.prefixes import PrefixesConfig

    out = tmp_path_factory.mktemp("prefixes")
    api.prefixes(replayed[1], out, PrefixesConfig())
    return out


@pytest.fixture(scope="session")
def cached(replayed, prefixes_dir, backbone_dir, tmp_path_factory):
    """(CacheResult, cache folder, CacheConfig) of the test frames and prefixes on the tiny backbone."""
    from premover_data import api
    from premover_data.stages.cache import CacheConfig

    out = tmp_path_factory.mktemp("hidden")
    config = CacheConfig(checkpoint=str(backbone_dir), batch_size=8)
    return api.cache_hidden(replayed[1], prefixes_dir, out, config), out, config


@pytest.fixture(scope="session")
def heads_file(cached, replayed, tmp_path_factory):
    """Heads trained one epoch on the test cache (the rollout tests' heads). Read-only."""
    from premover_data.stages.heads import TrainConfig, train

    out = tmp_path_factory.mktemp("rollout_heads")
    train(cached[1], replayed[1], out, TrainConfig(epochs=1, lr=1e-3, batch_size=16, eval_split="train",
                                                   device="cpu"))
    return out / "heads.safetensors"
