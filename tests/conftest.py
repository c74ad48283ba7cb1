import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from tests.factories import make_demo_dir  # noqa: E402


@pytest.fixture(scope="session")
def demo_file(tmp_path_factory):
    """A synthesized LIBERO demo file (2 demos, 40 steps) in a real LIBERO scene. Read-only: copy to modify."""
    return make_demo_dir(tmp_path_factory.mktemp("demos"))
