"""``camera_pose``: where one input camera stands and how it is turned, seen from another
(the geometry: :func:`think3d.spatial.camera_pose`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from think3d.agent.tools.base import (
    Parameter,
    ToolContext,
    ToolError,
    ToolOutput,
    check_camera,
)
from think3d.spatial import camera_pose

__all__ = ["CAMERA_POSE", "CameraPoseArgs", "CameraPoseTool"]


@dataclass(frozen=True)
class CameraPoseArgs:
    camera: int
    relative_to: int


@dataclass(frozen=True)
class CameraPoseTool:
    name: str = "camera_pose"
    draws_image = False
    nulls_are_values = False
    fails_on_bad_scene = False
    args_type = CameraPoseArgs
    description = (
        "Where input camera `camera` stands and looks, seen from camera `relative_to`, computed "
        "from the 3D reconstruction: its position in relative_to's frame (right, up, forward), "
        "its distance, and how it is turned: yaw > 0 when it is turned to the right of "
        "relative_to's view direction, pitch > 0 when it looks more upward (degrees, about "
        "gravity). Lengths are in the scene's units."
    )
    prompt_line = (
        "camera_pose(camera, relative_to): where a camera stands and how it is turned relative "
        "to another (yaw > 0: turned right; pitch > 0: looks more upward)."
    )

    def signature(self) -> tuple[Parameter, ...]:
        return (
            Parameter("camera", "integer", "The camera to describe", camera=True),
            Parameter(
                "relative_to",
                "integer",
                "The camera whose frame it is described in (default 1)",
                required=False,
                default=1,
                camera=True,
            ),
        )

    def allowed(self, num_cameras: int) -> str:
        return "call camera_pose with camera and relative_to (camera numbers)"

    def validate(self, arguments: dict[str, Any], num_cameras: int) -> CameraPoseArgs | ToolError:
        camera = check_camera(arguments["camera"], num_cameras)
        if isinstance(camera, ToolError):
            return camera
        given = arguments.get("relative_to")
        reference = 1 if given is None else check_camera(given, num_cameras, "relative_to")
        if isinstance(reference, ToolError):
            return reference
        return CameraPoseArgs(camera, reference)

    def execute(self, args: CameraPoseArgs, context: ToolContext) -> ToolOutput:
        pose = camera_pose(context.scene, args.camera, args.relative_to)
        return ToolOutput(self.name, pose.sentence(), args, data=pose.to_json())


CAMERA_POSE = CameraPoseTool()
