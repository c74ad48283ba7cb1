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
def backbone_dir(tmp_path_factory):
    """The tiny random-init pi05 checkpoint (seed 0)."""
    pytest.importorskip("lerobot")
    from premover_data.backbones.tiny import make_tiny_checkpoint

    return make_tiny_checkpoint(tmp_path_factory.mktemp("backbone"))
