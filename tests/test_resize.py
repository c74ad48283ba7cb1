"""The stored 224 px image against each prompt format's own resize: openpi's client (openpi_client.image_tools) and
LeRobot's pi05 (resize_with_pad_torch)."""

import numpy as np
import pytest

from premover_data.transforms.resize import Resize, resize


@pytest.fixture(scope="module")
def rendered():
    """A 256 px image with edges and fine texture, where antialiasing matters."""
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (256, 256, 3), dtype=np.uint8)
    img[64:192, 64:192] = 255
    img[::2, :, 0] = 0
    return img


def test_openpi_resize_equals_openpis_client(rendered):
    image_tools = pytest.importorskip("openpi_client.image_tools", reason="openpi-client: scripts/setup.sh installs "
                                                                          "it")
    ours = resize(rendered, 224, Resize.openpi)
    assert np.array_equal(ours, image_tools.resize_with_pad(rendered[None], 224, 224)[0])


def test_lerobot_resize_is_within_one_level_of_lerobots_torch_path(rendered):
    torch = pytest.importorskip("torch")
    pytest.importorskip("lerobot")
    from lerobot.policies.common.vla_utils import resize_with_pad_torch

    reference = resize_with_pad_torch(torch.as_tensor(rendered[None]).float() / 255, 224, 224)[0].numpy() * 255
    ours = resize(rendered, 224, Resize.lerobot).astype(np.float64)
    assert np.abs(ours - reference).max() <= 1.0
    openpi = resize(rendered, 224, Resize.openpi).astype(np.float64)
    assert np.abs(openpi - reference).mean() > 5 * np.abs(ours - reference).mean()  # the methods differ


def test_resize_refuses_a_non_square_image():
    with pytest.raises(ValueError, match="square image, not 200x100"):
        resize(np.zeros((100, 200, 3), np.uint8), 224, Resize.openpi)
