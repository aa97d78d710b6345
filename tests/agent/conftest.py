"""Agent fixtures: a small exact scene, its input images, and model clients on loopback."""

from __future__ import annotations

import numpy as np
import openai
import pytest

from think3d.agent import SceneSource, Task
from think3d.models.openai_chat import OpenAIChatModel
from think3d.models.retry import RetryPolicy
from think3d.synthetic import demo_room

SECRET = "sk-think3d-test-secret-0123456789"


@pytest.fixture(scope="session")
def room():
    return demo_room(96, 72)


@pytest.fixture(scope="session")
def room_images(room) -> list[np.ndarray]:
    # The inputs of the task are what the four cameras see: re-render the scene's points.
    from think3d.render import RenderOptions, render_points

    return [
        render_points(room.points, room.colors, camera, render_options=RenderOptions(splat=1)).image
        for camera in room.cameras
    ]


@pytest.fixture
def task(room_images) -> Task:
    return Task.from_images(
        room_images,
        question="Where is the red cube relative to camera 1?",
        options={"A": "left", "B": "right", "C": "behind", "D": "above"},
        id="q1",
    )


@pytest.fixture
def scene_source(room) -> SceneSource:
    return SceneSource.fixed(room)


def make_model(server, *, timeout: float = 5.0, attempts: int = 3, sleep=None) -> OpenAIChatModel:
    client = openai.OpenAI(api_key=SECRET, base_url=server.base_url, timeout=timeout, max_retries=0)
    kwargs = {"sleep": sleep} if sleep is not None else {}
    return OpenAIChatModel(
        client,
        "scripted-vlm",
        retry=RetryPolicy(max_attempts=attempts, base_delay=0.01, max_delay=5.0),
        **kwargs,
    )


__all__ = ["SECRET", "make_model"]
