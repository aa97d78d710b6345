"""Angle senses, asserted in rendered pixels (DESIGN §3; docs/conventions.md).

The scene (tests/conftest.py): camera 1 at the origin looks along +z with y down. A red box
stands to its right (+x), a blue box to its left, a green box above (−y), a white box ahead
(+z, right face cyan, left face magenta), a floor lies below. The red box's top is orange.
"""

from __future__ import annotations

import numpy as np
import pytest

from think3d import render_view

from .conftest import (
    AHEAD,
    AHEAD_LEFT,
    AHEAD_RIGHT,
    BLUE,
    FLOOR,
    GREEN,
    RED,
    RED_TOP,
    color_mask,
)


def center_crop(mask: np.ndarray, fraction: float = 0.3) -> np.ndarray:
    h, w = mask.shape
    dh, dw = int(h * fraction / 2), int(w * fraction / 2)
    return mask[h // 2 - dh : h // 2 + dh, w // 2 - dw : w // 2 + dw]


def mean_column(mask: np.ndarray) -> float:
    return float(np.nonzero(mask)[1].mean()) / mask.shape[1]


def mean_row(mask: np.ndarray) -> float:
    return float(np.nonzero(mask)[0].mean()) / mask.shape[0]


def ego(scene, azimuth, elevation):
    return render_view(scene, 1, "ego", azimuth, elevation, 128).image


def test_ego_zero_looks_ahead(sense_scene):
    image = ego(sense_scene, 0, 0)
    assert center_crop(color_mask(image, AHEAD)).mean() > 0.5


def test_ego_positive_azimuth_turns_right(sense_scene):
    # Turning right by 90° puts the red box (on camera 1's right) at the image center.
    right = ego(sense_scene, 90, 0)
    assert center_crop(color_mask(right, RED)).mean() > 0.5
    assert not color_mask(right, BLUE).any()
    # The counter-literal reading (positive = left) would show blue there instead.
    left = ego(sense_scene, -90, 0)
    assert center_crop(color_mask(left, BLUE)).mean() > 0.5
    assert not color_mask(left, RED).any()


def test_ego_small_right_turn_moves_the_scene_left_in_the_image(sense_scene):
    # Turning right by 30° moves the white box ahead from the center towards the left edge.
    image = ego(sense_scene, 30, 0)
    assert mean_column(color_mask(image, AHEAD)) < 0.4


def test_ego_positive_elevation_looks_up(sense_scene):
    up = ego(sense_scene, 0, 90)
    assert center_crop(color_mask(up, GREEN)).mean() > 0.5
    down = ego(sense_scene, 0, -90)
    assert center_crop(color_mask(down, FLOOR)).mean() > 0.5
    assert not color_mask(down, GREEN).any()
    # Looking up by 30°: the green box enters from the top, the floor leaves.
    tilted = ego(sense_scene, 0, 30)
    assert color_mask(tilted, FLOOR).mean() < color_mask(ego(sense_scene, 0, 0), FLOOR).mean()


def glob(scene, azimuth, elevation, **kwargs):
    return render_view(scene, 1, "global", azimuth, elevation, 256, glyphs=False, **kwargs).image


def test_global_positive_azimuth_views_from_the_right(sense_scene):
    # Orbiting 90° to the right, the camera looks back towards −x: the red box is nearest and
    # large, and what was ahead of camera 1 (+z) now lies on the image's right.
    right = glob(sense_scene, 90, 0)
    left = glob(sense_scene, -90, 0)
    assert color_mask(right, RED).sum() > 3 * max(1, color_mask(right, BLUE).sum())
    assert color_mask(left, BLUE).sum() > 3 * max(1, color_mask(left, RED).sum())
    assert mean_column(color_mask(right, AHEAD)) > 0.5
    assert mean_column(color_mask(left, AHEAD)) < 0.5


def test_global_small_azimuth_shows_the_right_hand_side(sense_scene):
    # Camera 1 sees only the front of the white box ahead. From 45° to the right its right
    # (cyan) face comes into view, and its left (magenta) face stays hidden; −45° mirrors it.
    right = glob(sense_scene, 45, 0)
    left = glob(sense_scene, -45, 0)
    assert not color_mask(glob(sense_scene, 0, 0), AHEAD_RIGHT).any()
    assert color_mask(right, AHEAD_RIGHT).sum() > 50
    assert not color_mask(right, AHEAD_LEFT).any()
    assert color_mask(left, AHEAD_LEFT).sum() > 50
    assert not color_mask(left, AHEAD_RIGHT).any()


def test_global_elevation_90_is_top_down(sense_scene):
    top = glob(sense_scene, 0, 90)
    # The floor fills the view, objects are seen from above (the red box's orange top face,
    # not its red sides), left stays left and what was ahead is at the top of the image.
    assert color_mask(top, FLOOR).mean() > 0.4
    top_faces = color_mask(top, RED_TOP).sum()
    assert top_faces > max(200, color_mask(top, RED).sum())
    assert mean_column(color_mask(top, RED_TOP)) > 0.5 > mean_column(color_mask(top, BLUE))
    assert mean_row(color_mask(top, AHEAD)) < 0.5
    # Seen from below (β = −90) the camera's up points backwards: what was ahead is at the
    # bottom of the image, which a sign error in β would not produce.
    bottom = glob(sense_scene, 0, -90)
    assert mean_row(color_mask(bottom, AHEAD)) > 0.5


@pytest.mark.parametrize("mode", ["global", "ego"])
def test_zero_angles_with_paper_literal_options_is_the_anchor_view(sense_scene, mode):
    from think3d import ViewOptions

    literal = ViewOptions(back_off=False, ego_fov_deg=None)
    result = render_view(sense_scene, 2, mode, 0, 0, 96, view_options=literal, glyphs=False)
    camera = sense_scene.camera(2)
    np.testing.assert_allclose(result.camera.R, camera.R, atol=1e-12)
    np.testing.assert_allclose(result.camera.t, camera.t, atol=1e-12)
    np.testing.assert_allclose(result.camera.K, camera.K, atol=1e-9)
