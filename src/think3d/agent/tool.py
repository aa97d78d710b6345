"""The ``render_view`` tool, defined once: schema, description, validation and execution.

The OpenAI function schema, the text-protocol schema in the system prompt, the validator and
the RL environment's tool method all derive from :data:`RENDER_VIEW`. A model's mistakes
(unknown camera, bad angle, malformed arguments) become a :class:`ToolError` whose message is
shown to the model; they never raise.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from typing import Any, Literal

from think3d.errors import InvalidInputError
from think3d.geometry import AZIMUTH_RANGE, ELEVATION_RANGE, ViewMode

__all__ = [
    "ABLATIONS",
    "RENDER_VIEW",
    "Ablation",
    "RenderArgs",
    "ToolError",
    "ToolSpec",
    "caption",
    "refusal",
    "validate_arguments",
]


Ablation = Literal["no-anchor", "no-camera-choice", "no-ego"]
ABLATIONS: tuple[Ablation, ...] = ("no-anchor", "no-camera-choice", "no-ego")


@dataclass(frozen=True)
class ToolSpec:
    """A tool as the model sees it.

    The ablations of the paper's Table 3 are variants of the one tool: ``camera_choice=False``
    drops the ``camera`` argument (camera 1 is used), ``modes=("global",)`` drops ego views,
    and ``anchor="default"`` renders from a default global camera instead of an input camera.
    """

    name: str
    description: str
    modes: tuple[str, ...] = ("global", "ego")
    camera_choice: bool = True
    anchor: Literal["camera", "default"] = "camera"

    def ablated(self, ablation: Ablation | None) -> ToolSpec:
        """This tool under one of the paper's ablations (``None``: unchanged)."""
        if ablation is None:
            return self
        if ablation == "no-ego":
            return replace(self, modes=("global",), description=_description(False, True))
        if ablation == "no-camera-choice":
            return replace(
                self, camera_choice=False, description=_description("ego" in self.modes, False)
            )
        if ablation == "no-anchor":
            return replace(
                self,
                camera_choice=False,
                modes=("global",),
                anchor="default",
                description=_description(False, False),
            )
        raise InvalidInputError(f"ablation: {ablation!r}; use one of {', '.join(ABLATIONS)}")

    def parameters(self, num_cameras: int) -> dict[str, Any]:
        """The JSON Schema of the arguments for a scene with ``num_cameras`` cameras."""
        schema = self._full_parameters(num_cameras)
        if not self.camera_choice:
            del schema["properties"]["camera"]
            schema["required"].remove("camera")
        schema["properties"]["mode"]["enum"] = list(self.modes)
        return schema

    @property
    def arguments(self) -> tuple[str, ...]:
        names = ("camera", "mode", "azimuth", "elevation")
        return names if self.camera_choice else names[1:]

    def _full_parameters(self, num_cameras: int) -> dict[str, Any]:
        return {
            "type": "object",
            "properties": {
                "camera": {
                    "type": "integer",
                    "minimum": 1,
                    "maximum": num_cameras,
                    "description": f"Anchor camera: the number of an input image, 1 to "
                    f"{num_cameras}.",
                },
                "mode": {
                    "type": "string",
                    "enum": ["global", "ego"],
                    "description": "'global': orbit around the scene center and look at the "
                    "whole scene; 'ego': stand at the camera and turn the head.",
                },
                "azimuth": {
                    "type": "number",
                    "minimum": AZIMUTH_RANGE[0],
                    "maximum": AZIMUTH_RANGE[1],
                    "description": "Horizontal angle in degrees, -180 to 180. global: positive "
                    "moves the viewpoint to the camera's right; ego: positive "
                    "turns right.",
                },
                "elevation": {
                    "type": "number",
                    "minimum": ELEVATION_RANGE[0],
                    "maximum": ELEVATION_RANGE[1],
                    "description": "Vertical angle in degrees, -90 to 90. global: positive "
                    "views from above, 90 is top-down; ego: positive looks up.",
                },
            },
            "required": ["camera", "mode", "azimuth", "elevation"],
            "additionalProperties": False,
        }

    def docstring(self) -> str:
        """A Google-style docstring (description + ``Args:``) for frameworks that build tool
        schemas from Python signatures, such as TRL's environments."""
        properties = self._full_parameters(2)["properties"]
        lines = [self.description, "", "Args:"]
        for name in self.arguments:
            text = properties[name]["description"].replace(
                "1 to 2", "1 to the number of input images"
            )
            lines.append(f"    {name}: {text}")
        return "\n".join(lines)

    def openai_schema(self, num_cameras: int) -> dict[str, Any]:
        """The ``tools`` entry of a Chat Completions request."""
        return {
            "type": "function",
            "function": {
                "name": self.name,
                "description": self.description,
                "parameters": self.parameters(num_cameras),
            },
        }


def _description(ego: bool, camera_choice: bool) -> str:
    anchor = (
        "Pick an anchor camera, a mode and two angles. "
        if camera_choice
        else "Views are anchored at camera 1; pick a mode and two angles. "
        if ego
        else "Pick two angles. "
    )
    text = (
        "Render a new view of the 3D reconstruction of the input images (a colored point "
        "cloud; input cameras are drawn as numbered frustums in global views). "
        + anchor
        + "mode 'global' rotates the whole scene about its center and renders it with the "
        "anchor camera: azimuth > 0 shows the scene from further to that camera's right, "
        "azimuth < 0 from its left, elevation > 0 from above, elevation 90 is a top-down view."
    )
    if ego:
        text += (
            " mode 'ego' keeps the anchor camera's position and turns it with a wide field "
            "of view: azimuth > 0 turns right, elevation > 0 looks up."
        )
    return text + " azimuth 0 and elevation 0 reproduce the anchor camera's own view."


RENDER_VIEW = ToolSpec(name="render_view", description=_description(True, True))


@dataclass(frozen=True)
class RenderArgs:
    """Validated ``render_view`` arguments; ``camera`` is 1-based."""

    camera: int
    mode: ViewMode
    azimuth: float
    elevation: float

    def to_json(self) -> dict[str, Any]:
        return {
            "camera": self.camera,
            "mode": self.mode,
            "azimuth": self.azimuth,
            "elevation": self.elevation,
        }


@dataclass(frozen=True)
class ToolError:
    """A model mistake, reported back to the model as an observation."""

    message: str


def caption(render_number: int, args: RenderArgs) -> str:
    """``Render 2: camera 3, global, azimuth 45°, elevation 30°``."""
    return (
        f"Render {render_number}: camera {args.camera}, {args.mode}, azimuth "
        f"{args.azimuth:g}°, elevation {args.elevation:g}°"
    )


def refusal(max_renders: int) -> str:
    """The observation for a call beyond the render budget (agent loop and RL alike)."""
    return f"Refused: the render budget of {max_renders} is used up; answer now."


def validate_arguments(
    raw: object, num_cameras: int, name: str = "render_view", spec: ToolSpec | None = None
) -> RenderArgs | ToolError:
    """Check and coerce a tool call's arguments (a JSON string or an object).

    Coercions: numeric strings (``"45"``, ``"2"``), integral floats for the camera
    (``2.0``), mode case and whitespace. Everything else that does not fit the schema is a
    :class:`ToolError` naming the argument and what is allowed.
    """
    spec = spec or RENDER_VIEW
    modes = " or ".join(f"'{m}'" for m in spec.modes)
    camera_text = f"camera (integer 1-{num_cameras}), " if spec.camera_choice else ""
    allowed = (
        f"call render_view with {camera_text}mode ({modes}), azimuth (-180 to 180) and "
        "elevation (-90 to 90)"
    )
    if not name:  # text protocol: the <tool_call> body itself was not a JSON call
        detail = 'it has no "name"'
        if isinstance(raw, str):
            try:
                json.loads(raw)
            except json.JSONDecodeError as exc:
                detail = f"it is not valid JSON ({exc.msg} at character {exc.pos})"
        return ToolError(
            f'Error: the tool call could not be read: {detail}; write <tool_call>{{"name": '
            f'"render_view", "arguments": {{...}}}}</tool_call> and {allowed}.'
        )
    if name != RENDER_VIEW.name:
        return ToolError(f"Error: unknown tool {name!r}; the only tool is render_view: {allowed}.")
    arguments = raw
    if isinstance(raw, str):
        try:
            arguments = json.loads(raw) if raw.strip() else {}
        except json.JSONDecodeError as exc:
            return ToolError(
                f"Error: the arguments are not valid JSON ({exc.msg} at "
                f"character {exc.pos}); {allowed}."
            )
    if not isinstance(arguments, dict):
        return ToolError(f"Error: the arguments must be a JSON object; {allowed}.")
    missing = [key for key in spec.arguments if key not in arguments]
    if missing:
        return ToolError(f"Error: missing argument(s) {', '.join(missing)}; {allowed}.")
    extra = sorted(set(arguments) - set(spec.arguments))
    if extra:
        return ToolError(f"Error: unknown argument(s) {', '.join(extra)}; {allowed}.")
    camera = _number(arguments["camera"]) if spec.camera_choice else 1.0
    if camera is None or camera != int(camera):
        return ToolError(
            f"Error: camera must be an integer from 1 to {num_cameras}, got "
            f"{arguments['camera']!r}."
        )
    if not 1 <= camera <= num_cameras:
        return ToolError(
            f"Error: camera {int(camera)} does not exist; cameras are numbered "
            f"1 to {num_cameras} (one per input image)."
        )
    mode = arguments["mode"]
    mode = mode.strip().lower() if isinstance(mode, str) else mode
    if mode not in spec.modes:
        return ToolError(f"Error: mode must be {modes}, got {arguments['mode']!r}.")
    angles = {}
    for key, (low, high) in (("azimuth", AZIMUTH_RANGE), ("elevation", ELEVATION_RANGE)):
        value = _number(arguments[key])
        if value is None:
            return ToolError(f"Error: {key} must be a number of degrees, got {arguments[key]!r}.")
        if not low <= value <= high:
            return ToolError(
                f"Error: {key} {value:g} is out of range; use {low:g} to {high:g} degrees."
            )
        angles[key] = value
    return RenderArgs(
        camera=int(camera), mode=mode, azimuth=angles["azimuth"], elevation=angles["elevation"]
    )


def _number(value: object) -> float | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        number = float(value)
    elif isinstance(value, str):
        try:
            number = float(value.strip().rstrip("°"))
        except ValueError:
            return None
    else:
        return None
    return number if math.isfinite(number) else None
