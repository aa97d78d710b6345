"""The Pi3 backend end to end with a tiny random network: a valid scene from real images."""

from __future__ import annotations

import numpy as np
import pytest

from think3d.recon import ReconstructionSettings, SceneCache, reconstruct
from think3d.recon.pi3 import Pi3Reconstructor


@pytest.fixture
def house(shared_copy) -> list:
    folder = shared_copy("house")
    return sorted(folder.glob("image_*.png"))[:3]


def test_reconstructs_real_images_into_a_valid_scene(pinhole_pi3, house, tmp_path):
    backend = Pi3Reconstructor(network=pinhole_pi3, weights_id="tiny", device="cpu")
    stages: list[str] = []
    result = reconstruct(
        house,
        backend,
        cache=SceneCache(tmp_path),
        settings=ReconstructionSettings(conf_threshold=0.0, max_points=5000),
        progress=stages.append,
    )
    scene = result.scene
    assert stages == ["load", "preprocess", "forward", "filter"]
    assert scene.num_cameras == 3 and 0 < scene.num_points <= 5000
    np.testing.assert_allclose(scene.camera(1).c2w, np.eye(4), atol=1e-5)
    for camera in scene.cameras:  # stated at the original 672x378 size
        assert (camera.width, camera.height) == (672, 378)
        assert camera.K[0, 2] == pytest.approx(335.5) and camera.K[1, 2] == pytest.approx(188.5)
        assert camera.K[0, 0] == pytest.approx(250.0, rel=1e-3)  # the ray field's focal
    assert scene.source["backend"] == "pi3" and scene.source["weights"] == "tiny"
    assert scene.source["network_size"] == [672, 378]
    assert scene.conf is not None and (scene.conf >= 0).all()
    again = reconstruct(
        house,
        backend,
        cache=SceneCache(tmp_path),
        settings=ReconstructionSettings(conf_threshold=0.0, max_points=5000),
    )
    assert again.cache_hit


def test_colors_come_from_the_rgb_inputs(pinhole_pi3):
    red = np.zeros((56, 84, 3), np.uint8)
    red[..., 0] = 250
    backend = Pi3Reconstructor(network=pinhole_pi3, weights_id="tiny", device="cpu")
    scene = reconstruct(
        [red, red],
        backend,
        cache=False,
        settings=ReconstructionSettings(conf_threshold=0.0, edge_rtol=None),
    ).scene
    assert (scene.colors[:, 0] > 240).all() and (scene.colors[:, 1:] < 10).all()


def test_single_image_gives_a_single_camera_scene(pinhole_pi3):
    image = np.random.default_rng(0).integers(0, 255, (60, 80, 3), dtype=np.uint8)
    backend = Pi3Reconstructor(network=pinhole_pi3, weights_id="tiny", device="cpu")
    scene = reconstruct(
        [image], backend, cache=False, settings=ReconstructionSettings(conf_threshold=0.0)
    ).scene
    assert scene.num_cameras == 1 and scene.num_points > 0
    assert (scene.camera(1).width, scene.camera(1).height) == (80, 60)


def test_weights_from_a_checkpoint_file(pinhole_pi3, tmp_path):
    from safetensors.torch import save_file

    path = tmp_path / "pinhole.safetensors"
    save_file({k: v.contiguous() for k, v in pinhole_pi3.state_dict().items()}, str(path))
    backend = Pi3Reconstructor(weights=path, device="cpu")
    assert backend.weights_id.startswith("pinhole.safetensors:")
    image = np.random.default_rng(1).integers(0, 255, (28, 28, 3), dtype=np.uint8)
    scene = reconstruct(
        [image, image], backend, cache=False, settings=ReconstructionSettings(conf_threshold=0.0)
    ).scene
    assert scene.num_cameras == 2


def test_degenerate_predictions_are_an_error_not_a_scene(tiny_pi3):
    from think3d.errors import ReconstructionError

    # The fully random network predicts rays without a consistent focal length.
    backend = Pi3Reconstructor(network=tiny_pi3, weights_id="random", device="cpu")
    image = np.random.default_rng(2).integers(0, 255, (28, 42, 3), dtype=np.uint8)
    with pytest.raises(ReconstructionError):
        reconstruct(
            [image, image],
            backend,
            cache=False,
            settings=ReconstructionSettings(conf_threshold=0.0, edge_rtol=None),
        )
