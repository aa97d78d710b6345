"""Pi3 preprocessing sizes, RGB order, image loading, video frame sampling."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from think3d.errors import InvalidInputError
from think3d.images import load_images, sample_video_frames
from think3d.recon.preprocess import PIXEL_LIMIT, pi3_resize, pi3_target_size


@pytest.mark.parametrize(
    ("size", "expected"),
    [
        ((640, 480), (574, 434)),
        ((1296, 968), (574, 434)),
        ((1920, 1080), (672, 378)),
        ((1280, 720), (672, 378)),
        ((500, 500), (504, 504)),
        ((480, 640), (434, 574)),
        ((64, 48), (574, 434)),
    ],  # small images are scaled up
)
def test_official_target_sizes(size, expected):
    assert pi3_target_size(*size) == expected


@pytest.mark.parametrize("size", [(333, 111), (4000, 3000), (17, 1000), (672, 378)])
def test_target_sizes_respect_the_limit_and_the_patch(size):
    width, height = pi3_target_size(*size)
    assert width % 14 == 0 and height % 14 == 0 and width * height <= PIXEL_LIMIT


def test_resize_uses_the_first_image_size_and_keeps_rgb_order():
    red = np.zeros((480, 640, 3), np.uint8)
    red[..., 0] = 255
    other = np.zeros((300, 300, 3), np.uint8)
    other[..., 2] = 200
    resized = pi3_resize([red, other])
    assert resized.shape == (2, 434, 574, 3)
    assert (resized[0, ..., 0] == 255).all() and (resized[0, ..., 1:] == 0).all()
    assert (resized[1, ..., 2] == 200).all() and (resized[1, ..., :2] == 0).all()


def test_load_images_converts_everything_to_rgb(tmp_path):
    rgba = Image.new("RGBA", (8, 6), (255, 0, 0, 128))
    gray = Image.new("L", (8, 6), 90)
    bgr_file = tmp_path / "red.png"
    Image.new("RGB", (8, 6), (255, 0, 0)).save(bgr_file)
    images = load_images([rgba, gray, bgr_file, np.full((6, 8, 3), 0.5)])
    assert [image.shape for image in images] == [(6, 8, 3)] * 4
    assert tuple(images[0][0, 0]) == (255, 0, 0)
    assert tuple(images[1][0, 0]) == (90, 90, 90)
    assert tuple(images[2][0, 0]) == (255, 0, 0)  # file read as RGB, not BGR
    assert tuple(images[3][0, 0]) == (128, 128, 128)
    with pytest.raises(InvalidInputError, match="no such image"):
        load_images([tmp_path / "absent.png"])
    with pytest.raises(InvalidInputError, match="at least one"):
        load_images([])
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"not an image")
    with pytest.raises(InvalidInputError, match="not a readable image"):
        load_images([broken])


def test_video_frames_are_uniform_and_include_first_and_last(shared_copy):
    import av

    video = shared_copy("video/house.mp4")
    with av.open(str(video)) as container:
        every = [frame.to_ndarray(format="rgb24") for frame in container.decode(video=0)]
    frames = sample_video_frames(video, 7)
    assert len(frames) == 7
    np.testing.assert_array_equal(frames[0], every[0])
    np.testing.assert_array_equal(frames[-1], every[-1])
    middle = round((len(every) - 1) / 2)
    np.testing.assert_array_equal(frames[3], every[middle])
    assert frames[0].dtype == np.uint8 and frames[0].shape[2] == 3


def test_video_errors(tmp_path):
    with pytest.raises(InvalidInputError, match="no such video"):
        sample_video_frames(tmp_path / "absent.mp4")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"\x00" * 100)
    with pytest.raises(InvalidInputError, match="video"):
        sample_video_frames(bad)
