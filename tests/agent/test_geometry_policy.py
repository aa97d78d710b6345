"""``--policy geometry``: BLINK Multi-view's left/right from camera_pose alone, no model."""

from __future__ import annotations

import numpy as np
import pytest

from think3d.agent import SceneSource, Task
from think3d.agent.build import AgentSettings, build_agent
from think3d.geometry import look_at
from think3d.scene import Camera, Scene
from think3d.synthetic import pinhole

BLINK_PROMPT = (
    "The images are frames from a video. The video is shooting a static scene. The camera is "
    "either moving clockwise (left) or counter-clockwise (right) around the object. The first "
    "image is from the beginning of the video and the second image is from the end. Is the "
    "camera moving left or right when shooting the video? Select from the following options.\n"
    "(A) left\n(B) right"
)


def orbit_scene(step_degrees: float) -> Scene:
    """Two cameras on a circle around an object at (0, 0, 4): camera 2 is camera 1 moved
    ``step_degrees`` along the orbit (> 0: to camera 1's right), both looking at the object."""
    centre = np.array([0.0, 0.0, 4.0])
    rng = np.random.default_rng(0)
    points = (rng.normal(size=(500, 3)) * 0.3 + centre).astype(np.float32)
    cameras = []
    for degrees in (0.0, step_degrees):
        a = np.radians(degrees)
        eye = centre + 4.0 * np.array([np.sin(a), 0.0, -np.cos(a)])
        R = look_at(eye, centre)
        cameras.append(Camera(K=pinhole(64, 48, 60.0), R=R, t=eye, width=64, height=48))
    scene = Scene(points=points, colors=np.full((500, 3), 200, np.uint8), cameras=tuple(cameras))
    return scene


@pytest.mark.parametrize(("step", "expected"), [(25.0, "B"), (-25.0, "A")])
def test_the_geometry_policy_reads_the_motion_from_the_cameras(step, expected):
    scene = orbit_scene(step)
    images = [np.zeros((48, 64, 3), np.uint8)] * 2
    task = Task.from_images(images, BLINK_PROMPT, {"A": "left", "B": "right"},
                            options_in_question=True, benchmark="blink")  # fmt: skip
    agent = build_agent(AgentSettings(model="", policy="geometry", backend=None))
    episode = agent.run(task, SceneSource.fixed(scene))
    assert episode.status == "answered" and episode.answer.choice == expected
    assert episode.model_id == "none" and episode.usage.total_tokens == 0
    pose = episode.steps[0]
    assert pose.tool == "camera_pose" and pose.data["relative_to"] == 1
    # An orbit to the right turns the camera left to keep the object in view.
    assert (pose.data["position"]["right"] > 0) == (step > 0) and (pose.data["yaw"] < 0) == (
        step > 0
    )


def test_the_geometry_policy_declines_other_questions(room):
    images = [np.zeros((72, 96, 3), np.uint8)] * room.num_cameras
    task = Task.from_images(images, "How many chairs?", {"A": "2", "B": "3"})
    agent = build_agent(AgentSettings(model="", policy="geometry", backend=None))
    episode = agent.run(task, SceneSource.fixed(room))
    assert episode.status == "unparsed" and "answers only whether the camera moved" in (
        episode.final_text
    )


def test_eval_policy_geometry_runs_without_a_model(tmp_path, monkeypatch):
    """`think3d eval --policy geometry` on local BLINK files, reconstructed with DA3 (tiny
    random weights): no --model, every row answered from camera_pose, the config says so."""
    import json

    from think3d.bench.results import read_results

    from ..bench.fixtures import blink_folder
    from ..recon.tiny_da3 import write_tiny
    from ..test_cli import think3d

    monkeypatch.setenv("THINK3D_DA3_WEIGHTS", str(write_tiny(tmp_path / "da3.safetensors")))
    monkeypatch.setenv("THINK3D_CACHE_DIR", str(tmp_path / "cache"))
    data = blink_folder(tmp_path / "blink", count=3)
    result = think3d(
        "eval", "--benchmark", "blink", "--policy", "geometry", "--backend", "da3",
        "--data-dir", str(data), "--out", "run", cwd=tmp_path,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    rows = read_results(tmp_path / "run")
    assert len(rows) == 3 and all(row.status == "answered" for row in rows)
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert (config["policy"], config["model"]) == ("geometry", "none")
