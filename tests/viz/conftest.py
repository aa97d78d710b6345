"""Viewer fixtures: the agent tests' room and its images."""

from ..agent.conftest import room, room_images  # noqa: F401  (fixtures, registered by import)
