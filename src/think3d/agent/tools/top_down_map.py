"""``top_down_map``: the whole scene from straight above, cameras and named points drawn, with
a scale bar; an image, so it spends the render budget K (the geometry:
:func:`think3d.spatial.top_down_map`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from think3d.agent.tools.base import (
    Parameter,
    ToolContext,
    ToolError,
    ToolOutput,
    with_final_turn,
)
from think3d.spatial import Place, top_down_map

__all__ = ["TOP_DOWN_MAP", "MapArgs", "TopDownMapTool"]


@dataclass(frozen=True)
class MapArgs:
    pass


@dataclass(frozen=True)
class TopDownMapTool:
    name: str = "top_down_map"
    draws_image = True
    nulls_are_values = False
    fails_on_bad_scene = False
    args_type = MapArgs
    description = (
        "A map of the whole scene seen from straight above, gravity-aligned, turned so that "
        "camera 1 looks towards the top of the image: input cameras as numbered frustums, "
        "located points as labelled crosses, and a scale bar. It is an image and counts as one "
        "of the renders."
    )
    prompt_line = (
        "top_down_map(): the scene from above, camera 1 looking up the image, cameras and named "
        "points drawn, with a scale bar; an image that counts as one render."
    )

    def signature(self) -> tuple[Parameter, ...]:
        return ()

    def allowed(self, num_cameras: int) -> str:
        return "call top_down_map with no arguments"

    def validate(self, arguments: dict[str, Any], num_cameras: int) -> MapArgs | ToolError:
        return MapArgs()  # no arguments: check_call has refused any

    def execute(self, args: MapArgs, context: ToolContext) -> ToolOutput:
        # A map needs room for its labels and scale bar: at least 64 pixels.
        places = [Place.of_point(point) for point in context.points.points]
        drawn = top_down_map(context.scene, places, size=max(64, context.size))
        text = with_final_turn(
            f"Render {context.render_number}: {drawn.sentence()}",
            context.render_number,
            context.final_turn,
        )
        return ToolOutput(self.name, text, args, data=drawn.to_json(), image=drawn.image)


TOP_DOWN_MAP = TopDownMapTool()
