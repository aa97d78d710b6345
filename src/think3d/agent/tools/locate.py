"""``locate``: point into an input image (a pixel or a box, 0-1000 coordinates) to find the
surface there in 3D, a named point P1, P2, … (the geometry: :func:`think3d.spatial.locate`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from think3d.agent.tools.base import (
    Parameter,
    ToolContext,
    ToolError,
    ToolOutput,
    check_camera,
    check_text,
    coerce_number,
)
from think3d.limits import echo
from think3d.spatial import GROUNDING_SCALE, locate

__all__ = ["LOCATE", "MAX_LABEL_CHARS", "LocateArgs", "LocateTool"]

MAX_LABEL_CHARS = 80
"""Characters of a ``locate`` label or of a place name ``measure`` reads."""


@dataclass(frozen=True)
class LocateArgs:
    camera: int
    x: float | None = None
    y: float | None = None
    box: tuple[float, float, float, float] | None = None
    label: str | None = None


@dataclass(frozen=True)
class LocateTool:
    name: str = "locate"
    draws_image = False
    nulls_are_values = False
    fails_on_bad_scene = False
    args_type = LocateArgs
    description = (
        "Point at something in input image `camera` to find it in 3D: give x and y (a pixel), "
        "or box = [x0, y0, x1, y1] around an object, in coordinates from 0 to 1000 of the "
        "image's width and height (the grounding convention of Qwen-VL models: 0, 0 is the "
        "top-left corner, 1000, 1000 the bottom-right). The surface visible there becomes a "
        "named point (P1, P2, ... in the order found) with its distance from the camera and its "
        "direction in the camera's frame; later tools name it ('P1') or by its label."
    )
    prompt_line = (
        "locate(camera, x, y) or locate(camera, box=[x0, y0, x1, y1], label=...): point into "
        f"input image `camera` (coordinates 0 to {GROUNDING_SCALE} of its width and height, "
        "0, 0 = top-left) to get a named 3D point P1, P2, ... with its distance and direction "
        "from that camera."
    )

    def signature(self) -> tuple[Parameter, ...]:
        bounds = {"minimum": 0, "maximum": GROUNDING_SCALE}
        return (
            Parameter("camera", "integer", "The input image pointed into", camera=True),
            Parameter(
                "x",
                "number",
                f"Pixel column, 0 (left edge) to {GROUNDING_SCALE} (right edge).",
                required=False,
                schema=bounds,
            ),
            Parameter(
                "y",
                "number",
                f"Pixel row, 0 (top edge) to {GROUNDING_SCALE} (bottom edge).",
                required=False,
                schema=bounds,
            ),
            Parameter(
                "box",
                "array",
                f"[x0, y0, x1, y1] around an object, 0 to {GROUNDING_SCALE}; instead of x and y.",
                required=False,
                schema={"items": {"type": "number", **bounds}, "minItems": 4, "maxItems": 4},
            ),
            Parameter(
                "label",
                "string",
                "What is pointed at ('sofa'): later tools may name it so.",
                required=False,
                schema={"maxLength": MAX_LABEL_CHARS},
            ),
        )

    def allowed(self, num_cameras: int) -> str:
        return (
            "call locate with camera and either x and y, or box [x0, y0, x1, y1] "
            f"(0 to {GROUNDING_SCALE}), and an optional label"
        )

    def validate(self, arguments: dict[str, Any], num_cameras: int) -> LocateArgs | ToolError:
        allowed = self.allowed(num_cameras)
        camera = check_camera(arguments["camera"], num_cameras)
        if isinstance(camera, ToolError):
            return camera
        label = arguments.get("label")
        if label is not None:
            label = check_text(label, "label", allowed, MAX_LABEL_CHARS)
            if isinstance(label, ToolError):
                return label
        box, x, y = arguments.get("box"), arguments.get("x"), arguments.get("y")
        if (box is None) == (x is None and y is None):
            return ToolError(f"Error: give either x and y, or box, not both or neither; {allowed}.")
        if box is not None:
            if not isinstance(box, list | tuple) or len(box) != 4:
                return ToolError(f"Error: box must be 4 numbers [x0, y0, x1, y1]; {allowed}.")
            corners = []
            for key, value in zip(("box x0", "box y0", "box x1", "box y1"), box, strict=True):
                number = _coordinate_value(value, key)
                if isinstance(number, ToolError):
                    return number
                corners.append(number)
            return LocateArgs(camera, box=(corners[0], corners[1], corners[2], corners[3]),
                              label=label)  # fmt: skip
        if x is None or y is None:
            return ToolError(f"Error: missing argument {'x' if x is None else 'y'}; {allowed}.")
        column, row = _coordinate_value(x, "x"), _coordinate_value(y, "y")
        if isinstance(column, ToolError):
            return column
        if isinstance(row, ToolError):
            return row
        return LocateArgs(camera, x=column, y=row, label=label)

    def execute(self, args: LocateArgs, context: ToolContext) -> ToolOutput:
        point = locate(
            context.scene, args.camera, x=args.x, y=args.y, box=args.box, label=args.label,
            name=context.points.next_name(),
        )  # fmt: skip
        context.points.add(point)
        return ToolOutput(self.name, point.sentence(), args, data=point.to_json())


def _coordinate_value(value: object, key: str) -> float | ToolError:
    number = coerce_number(value)
    if number is None:
        return ToolError(
            f"Error: {key} must be a number from 0 to {GROUNDING_SCALE}, got {echo(value)}."
        )
    if not 0 <= number <= GROUNDING_SCALE:
        return ToolError(
            f"Error: {key} {number:g} is outside the image; coordinates are 0 to "
            f"{GROUNDING_SCALE} of its width and height (0 = left / top edge)."
        )
    return number


LOCATE = LocateTool()
