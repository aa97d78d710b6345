"""``measure``: the distance and direction between two places (named points or cameras),
optionally standing at one facing another (the geometry: :func:`think3d.spatial.measure`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from think3d.agent.tools.base import (
    Parameter,
    ToolContext,
    ToolError,
    ToolOutput,
    check_text,
)
from think3d.agent.tools.locate import MAX_LABEL_CHARS
from think3d.errors import InvalidInputError
from think3d.spatial import measure

__all__ = ["MEASURE", "MeasureArgs", "MeasureTool"]

_PLACE = "A located point ('P1', or its label) or a camera ('camera 2')."


@dataclass(frozen=True)
class MeasureArgs:
    a: str
    b: str
    facing: str | None = None


@dataclass(frozen=True)
class MeasureTool:
    name: str = "measure"
    draws_image = False
    nulls_are_values = False
    fails_on_bad_scene = False
    args_type = MeasureArgs
    description = (
        "The distance from a to b and the direction of b as seen from a; each is a located "
        "point ('P1', or its label) or a camera ('camera 2'). With facing (a point or camera): "
        "standing at a and looking towards facing, gravity up, so angle > 0 means b is to the "
        "right; without it, directions are in camera 1's frame."
    )
    prompt_line = (
        "measure(a, b, facing): the distance from a to b and b's direction from a (points 'P1' "
        "or labels, cameras 'camera 2'); with facing, as seen standing at a looking at facing "
        "(angle > 0: to the right), else in camera 1's frame."
    )

    def signature(self) -> tuple[Parameter, ...]:
        return (
            Parameter("a", "string", "Where to measure from. " + _PLACE),
            Parameter("b", "string", "What to measure to. " + _PLACE),
            Parameter(
                "facing",
                "string",
                "Optional: what a faces (sets left/right). " + _PLACE,
                required=False,
            ),
        )

    def allowed(self, num_cameras: int) -> str:
        return (
            "call measure with a and b (and optionally facing), each 'P1', a point's label or "
            "'camera 2'"
        )

    def validate(self, arguments: dict[str, Any], num_cameras: int) -> MeasureArgs | ToolError:
        allowed = self.allowed(num_cameras)
        places = {}
        for key in ("a", "b", "facing"):
            if arguments.get(key) is None:
                continue
            text = check_text(arguments[key], key, allowed, MAX_LABEL_CHARS)
            if isinstance(text, ToolError):
                return text
            places[key] = text
        return MeasureArgs(places["a"], places["b"], places.get("facing"))

    def execute(self, args: MeasureArgs, context: ToolContext) -> ToolOutput:
        scene, points = context.scene, context.points
        origin, to = points.place(scene, args.a), points.place(scene, args.b)
        facing = None if args.facing is None else points.place(scene, args.facing)
        if facing is not None and np.allclose(facing.position, origin.position):
            raise InvalidInputError(
                f"facing: {facing.name} is where {origin.name} is; face something else"
            )
        measured = measure(scene, origin, to, facing)
        return ToolOutput(self.name, measured.sentence(), args, data=measured.to_json())


MEASURE = MeasureTool()
