"""The ``render_view`` tool, defined once: schema, description, validation and execution.

The OpenAI function schema, the text-protocol schema in the system prompt, the validator and
the RL environment's tool method all derive from :data:`RENDER_VIEW`. A model's mistakes
(unknown camera, bad angle, malformed arguments) become a :class:`ToolError` whose message is
shown to the model; they never raise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Literal

from think3d._checks import is_number
from think3d._json import parse_json
from think3d.errors import InvalidInputError
from think3d.geometry import (
    AZIMUTH_RANGE,
    ELEVATION_RANGE,
    ViewMode,
    ViewOptions,
    make_view,
    scene_anchor,
)
from think3d.limits import MAX_ARGUMENT_CHARS, echo
from think3d.render import RenderOptions, RenderResult, render_view
from think3d.scene import Camera, Scene

__all__ = [
    "ABLATIONS",
    "RENDER_SIZE",
    "RENDER_VIEW",
    "VIEW_PRESETS",
    "Ablation",
    "RenderArgs",
    "ToolError",
    "ToolSpec",
    "ViewPreset",
    "camera_property",
    "caption",
    "check_camera",
    "coerce_number",
    "read_arguments",
    "refusal",
    "render_tool_view",
    "validate_arguments",
]

# Long side of every render the model sees, in evaluation and in RL alike.
RENDER_SIZE = 512

Ablation = Literal["table3-row1", "table3-row2", "table3-row3", "table3-row4"]
ABLATIONS: tuple[Ablation, ...] = ("table3-row1", "table3-row2", "table3-row3", "table3-row4")
ViewPreset = Literal["ours", "paper"]
VIEW_PRESETS: tuple[ViewPreset, ...] = ("ours", "paper")
_MODE_TEXT = {
    "global": "'global': the whole scene seen from around its center;",
    "ego": "'ego': stand at the camera and turn the head.",
}
_OLD_ABLATIONS = {
    "no-anchor": "table3-row1",
    "no-camera-choice": "table3-row2 (camera 1, global only) or the full tool",
    "no-ego": "table3-row3",
}


@dataclass(frozen=True)
class ToolSpec:
    """A tool as the model sees it; its description is written from its settings.

    Args:
        name: the function name.
        modes: the view modes the model may ask for.
        camera_choice: the model picks the anchor camera (else camera 1 is the anchor).
        anchor: ``"camera"`` (views are anchored at an input camera) or ``"scene"`` (at a
            frame of the scene's own, :func:`~think3d.geometry.scene_anchor`).
        view_preset: ``"ours"`` (global views back off to fit the scene and cut away what is
            in front; ego views see a 110° field of view) or ``"paper"`` (Eq. 3 about the
            centroid, no back-off; Eq. 4 with the anchor's own intrinsics).

    The paper's Table 3 rows are cumulative presets (:meth:`ablated`): row 1, 3D
    reconstruction only (``anchor="scene"``, global views, no camera argument); row 2, + the
    camera anchor (camera 1); row 3, + camera choice; row 4, + ego views (the full tool).
    """

    name: str = "render_view"
    modes: tuple[ViewMode, ...] = ("global", "ego")
    camera_choice: bool = True
    anchor: Literal["camera", "scene"] = "camera"
    view_preset: ViewPreset = "ours"

    def __post_init__(self) -> None:
        if self.view_preset not in VIEW_PRESETS:
            raise InvalidInputError(
                f"view preset: {self.view_preset!r}; use one of {', '.join(VIEW_PRESETS)}"
            )
        if not self.modes or any(mode not in ("global", "ego") for mode in self.modes):
            raise InvalidInputError(f"modes: {self.modes!r}; use 'global' and/or 'ego'")
        if self.anchor == "scene" and (self.camera_choice or "ego" in self.modes):
            raise InvalidInputError(
                "anchor 'scene' has no camera to choose or stand at: use camera_choice=False "
                "and global views only"
            )

    def ablated(self, ablation: str | None) -> ToolSpec:
        """This tool as one row of the paper's Table 3 (``None``: unchanged)."""
        if ablation is None:
            return self
        if ablation in _OLD_ABLATIONS:
            raise InvalidInputError(
                f"ablation {ablation!r} is now a Table 3 row: use {_OLD_ABLATIONS[ablation]}"
            )
        rows: dict[str, dict[str, Any]] = {
            "table3-row1": {"anchor": "scene", "camera_choice": False, "modes": ("global",)},
            "table3-row2": {"anchor": "camera", "camera_choice": False, "modes": ("global",)},
            "table3-row3": {"anchor": "camera", "camera_choice": True, "modes": ("global",)},
            "table3-row4": {"anchor": "camera", "camera_choice": True, "modes": ("global", "ego")},
        }
        if ablation not in rows:
            raise InvalidInputError(f"ablation: {ablation!r}; use one of {', '.join(ABLATIONS)}")
        return replace(self, **rows[ablation])

    def with_view_preset(self, view_preset: ViewPreset) -> ToolSpec:
        """This tool with ``"ours"`` or ``"paper"`` views."""
        return replace(self, view_preset=view_preset)

    @property
    def view_options(self) -> ViewOptions:
        return ViewOptions.paper() if self.view_preset == "paper" else ViewOptions()

    @property
    def ablation(self) -> Ablation | None:
        """The Table 3 row this tool is, or ``None`` for a tool that is none of them."""
        for row in ABLATIONS:
            if replace(self.ablated(row), view_preset=self.view_preset) == self:
                return row
        return None

    def sentences(self) -> list[str]:
        """What the tool does, one true sentence per behaviour (description and system prompt)."""
        ego = "ego" in self.modes
        paper = self.view_preset == "paper"
        if self.anchor == "scene":
            lines = [
                "Views are anchored at a viewpoint fixed to the scene, not to any input camera: "
                "it looks horizontally across the scene's center, with up taken from the input "
                "cameras. Pick two angles (mode is always 'global')."
            ]
        elif self.camera_choice:
            lines = ["Pick an anchor camera (the number of an input image), a mode and two angles."]
        else:
            lines = [
                "Views are anchored at camera 1; pick "
                + ("a mode and two angles." if ego else "two angles (mode is always 'global').")
            ]
        on_camera = self.anchor == "camera"
        anchor = "the anchor camera" if on_camera else "the default viewpoint"
        lens = " with the anchor camera's lens" if on_camera else ""
        mode = "mode 'global' " if ego else "Each view "
        senses = (
            f"azimuth > 0 shows the scene from further to {anchor}'s right, azimuth < 0 from its "
            "left, elevation > 0 from above."
        )
        # Both presets turn the view in the anchor's own frame: elevation is measured from its
        # pitch, so 90 is straight down only for an anchor that looks horizontally (the scene
        # anchor of Table 3 row 1 always does).
        frame = (
            " Both angles are measured in the anchor camera's own frame, so elevation 90 looks "
            "straight down only when the anchor camera looks horizontally."
            if on_camera
            else " Elevation 90 is a top-down view."
        )
        if paper:
            lines.append(
                f"{mode}rotates the whole scene about its centroid and renders it from {anchor}, "
                f"which stays where it is{lens}: {senses}{frame}"
            )
            lines.append(
                f"At azimuth 0 and elevation 0 it reproduces {anchor}'s own view"
                + (" (its photo's viewpoint)." if on_camera else ".")
            )
        else:
            lines.append(
                f"{mode}moves {anchor} on an orbit around the scene's center{lens}, turning it "
                "with the orbit, so it keeps the angle it had to the center (a camera that "
                f"looks past the center still looks past it): {senses}{frame}"
            )
            lines.append(
                "When the orbit position is too close to show most of the scene, the viewpoint "
                "backs away along its viewing direction until most of the scene fits in the "
                "image, and whatever lies between it and its orbit position is cut away; so "
                f"azimuth 0 and elevation 0 show {anchor}'s own view, from further back only "
                "when it had to back away."
            )
        lines.append("In these views the input cameras are drawn as numbered frustums.")
        if ego:
            if paper:
                lines.append(
                    "mode 'ego' keeps the anchor camera's position and lens and turns it: "
                    "azimuth > 0 turns right, elevation > 0 looks up; azimuth 0 and elevation 0 "
                    "reproduce its photo's viewpoint."
                )
            else:
                lines.append(
                    "mode 'ego' keeps the anchor camera's position and turns it, seeing a wider "
                    "field of view (110° across) than its photo: azimuth > 0 turns right, "
                    "elevation > 0 looks up."
                )
        return lines

    @property
    def description(self) -> str:
        return (
            "Render a new view of the 3D reconstruction of the input images (a colored point "
            "cloud). " + " ".join(self.sentences())
        )

    def parameters(self, num_cameras: int | None) -> dict[str, Any]:
        """The JSON Schema of the arguments for a scene with ``num_cameras`` cameras
        (``None``: any scene, as MCP serves many: the camera's upper bound is left out)."""
        schema = self._full_parameters(num_cameras)
        if not self.camera_choice:
            del schema["properties"]["camera"]
            schema["required"].remove("camera")
        return schema

    @property
    def arguments(self) -> tuple[str, ...]:
        names = ("camera", "mode", "azimuth", "elevation")
        return names if self.camera_choice else names[1:]

    def _full_parameters(self, num_cameras: int | None) -> dict[str, Any]:
        ego = "ego" in self.modes
        return {
            "type": "object",
            "properties": {
                "camera": camera_property(num_cameras, "Anchor camera"),
                "mode": {
                    "type": "string",
                    "enum": list(self.modes),
                    "description": " ".join(_MODE_TEXT[mode] for mode in self.modes).rstrip(";"),
                },
                "azimuth": {
                    "type": "number",
                    "minimum": AZIMUTH_RANGE[0],
                    "maximum": AZIMUTH_RANGE[1],
                    "description": "Horizontal angle in degrees, -180 to 180. global: positive "
                    "shows the scene from further to the anchor's right"
                    + ("; ego: positive turns right." if ego else "."),
                },
                "elevation": {
                    "type": "number",
                    "minimum": ELEVATION_RANGE[0],
                    "maximum": ELEVATION_RANGE[1],
                    "description": "Vertical angle in degrees, -90 to 90, from the anchor's "
                    "own pitch. global: positive views from above"
                    + ("; ego: positive looks up." if ego else "."),
                },
            },
            "required": ["camera", "mode", "azimuth", "elevation"],
            "additionalProperties": False,
        }

    def docstring(self) -> str:
        """A Google-style docstring (description + ``Args:``) for frameworks that build tool
        schemas from Python signatures, such as TRL's environments."""
        properties = self.parameters(2)["properties"]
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


RENDER_VIEW = ToolSpec()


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

    @classmethod
    def from_json(cls, value: object) -> RenderArgs | None:
        """:meth:`to_json`'s object read back from a file (result rows, trajectories), or
        ``None`` when it is not one: an integer camera, a known mode, finite angles. Files are
        not model calls: nothing is coerced (that is :func:`validate_arguments`' job)."""
        if not isinstance(value, dict):
            return None
        camera, mode = value.get("camera"), value.get("mode")
        azimuth, elevation = value.get("azimuth"), value.get("elevation")
        if isinstance(camera, bool) or not isinstance(camera, int):
            return None
        if mode not in ("global", "ego") or not (is_number(azimuth) and is_number(elevation)):
            return None
        view_mode: ViewMode = "global" if mode == "global" else "ego"
        return cls(camera, view_mode, float(azimuth), float(elevation))


@dataclass(frozen=True)
class ToolError:
    """A model mistake, reported back to the model as an observation."""

    message: str


def caption(render_number: int, args: RenderArgs, anchor: str | None = None) -> str:
    """``Render 2: camera 3, global, azimuth 45°, elevation 30°``; ``anchor`` names the
    viewpoint the view turns about when it is not the argument's camera (Table 3 row 1:
    ``"default viewpoint"``)."""
    return (
        f"Render {render_number}: {anchor or f'camera {args.camera}'}, {args.mode}, azimuth "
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
    # Every error repeats what a correct call looks like: models fix a call from the error
    # text far more often than from the schema they were given.
    modes = " or ".join(f"'{m}'" for m in spec.modes)
    camera_text = f"camera (integer 1-{num_cameras}), " if spec.camera_choice else ""
    allowed = (
        f"call {spec.name} with {camera_text}mode ({modes}), azimuth (-180 to 180) and "
        "elevation (-90 to 90)"
    )
    # Size first: parsing a megabyte of JSON, or echoing it, would cost more than the call.
    if isinstance(raw, str) and len(raw) > MAX_ARGUMENT_CHARS:
        return ToolError(
            f"Error: the arguments are {len(raw):,} characters long (at most "
            f"{MAX_ARGUMENT_CHARS:,}); {allowed}."
        )
    if not name:  # text protocol: the <tool_call> body itself was not a JSON call
        detail = 'it has no "name"'
        if isinstance(raw, str):
            _, problem = parse_json(raw)
            if problem is not None:
                detail = f"it is not valid JSON ({problem})"
        return ToolError(
            f'Error: the tool call could not be read: {detail}; write <tool_call>{{"name": '
            f'"{spec.name}", "arguments": {{...}}}}</tool_call> and {allowed}.'
        )
    if name != spec.name:
        return ToolError(
            f"Error: unknown tool {echo(name)}; the only tool is {spec.name}: {allowed}."
        )
    arguments = read_arguments(raw, allowed)
    if isinstance(arguments, ToolError):
        return arguments
    missing = [key for key in spec.arguments if key not in arguments]
    if missing:
        return ToolError(f"Error: missing argument(s) {', '.join(missing)}; {allowed}.")
    # Extra arguments are an error, not ignored: a model that sends "distance" believes it
    # controls something, and should learn that it does not.
    extra = sorted(str(key)[:40] for key in set(arguments) - set(spec.arguments))
    if extra:
        shown = ", ".join(extra[:5]) + (f" and {len(extra) - 5} more" if len(extra) > 5 else "")
        return ToolError(f"Error: unknown argument(s) {shown}; {allowed}.")
    # Without camera choice (Table 3 rows 1-2) every view is anchored at camera 1.
    camera = check_camera(arguments["camera"], num_cameras) if spec.camera_choice else 1
    if isinstance(camera, ToolError):
        return camera
    mode = arguments["mode"]
    mode = mode.strip().lower() if isinstance(mode, str) else mode  # "Global " is not a mistake
    if mode not in spec.modes:
        return ToolError(f"Error: mode must be {modes}, got {echo(arguments['mode'])}.")
    angles = {}
    for key, (low, high) in (("azimuth", AZIMUTH_RANGE), ("elevation", ELEVATION_RANGE)):
        value = coerce_number(arguments[key])
        if value is None:
            return ToolError(
                f"Error: {key} must be a number of degrees, got {echo(arguments[key])}."
            )
        if not low <= value <= high:
            return ToolError(
                f"Error: {key} {value:g} is out of range; use {low:g} to {high:g} degrees."
            )
        angles[key] = value
    return RenderArgs(
        camera=camera, mode=mode, azimuth=angles["azimuth"], elevation=angles["elevation"]
    )


def read_arguments(raw: object, allowed: str) -> dict[str, Any] | ToolError:
    """A call's arguments as an object: ``raw`` itself, or the JSON object a string holds
    (an empty string is how some servers send "no arguments"); ``allowed`` (what a correct
    call looks like) ends every error."""
    arguments = raw
    if isinstance(raw, str):
        arguments, problem = parse_json(raw) if raw.strip() else ({}, None)
        if problem is not None:
            return ToolError(f"Error: the arguments are not valid JSON ({problem}); {allowed}.")
    if not isinstance(arguments, dict):
        return ToolError(f"Error: the arguments must be a JSON object; {allowed}.")
    return arguments


def camera_property(num_cameras: int | None, text: str) -> dict[str, Any]:
    """The JSON Schema of a camera-number argument (``None``: no upper bound known)."""
    if num_cameras is None:
        return {
            "type": "integer",
            "minimum": 1,
            "description": f"{text}: the number of an input image, from 1.",
        }
    return {
        "type": "integer",
        "minimum": 1,
        "maximum": num_cameras,
        "description": f"{text}: the number of an input image, 1 to {num_cameras}.",
    }


def check_camera(value: object, num_cameras: int, name: str = "camera") -> int | ToolError:
    """An input camera's number (an integer, an integral float or a numeric string) in
    1..``num_cameras``, or the error that says what was wrong."""
    camera = coerce_number(value)
    if camera is None or camera != int(camera):
        return ToolError(
            f"Error: {name} must be an integer from 1 to {num_cameras}, got {echo(value)}."
        )
    if not 1 <= camera <= num_cameras:
        return ToolError(
            f"Error: {name} {int(camera)} does not exist; cameras are numbered "
            f"1 to {num_cameras} (one per input image)."
        )
    return int(camera)


def coerce_number(value: object) -> float | None:
    """A model's number: an int, a float or a numeric string (a trailing ° allowed), finite;
    ``None`` for anything else (booleans, huge ints, 65+ character strings)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        try:
            number = float(value)
        except OverflowError:  # an int past float range, e.g. 10**400
            return None
    elif isinstance(value, str):
        if len(value) > 64:  # no angle needs more; float() of a huge digit string is slow
            return None
        try:
            number = float(value.strip().rstrip("°"))
        except ValueError:
            return None
    else:
        return None
    return number if math.isfinite(number) else None


def render_tool_view(
    spec: ToolSpec,
    scene: Scene,
    args: RenderArgs,
    number: int,
    size: int = RENDER_SIZE,
    *,
    render_options: RenderOptions | None = None,
    budget: int | None = None,
) -> tuple[RenderResult, str]:
    """Execute a validated call: the render and its caption (the agent loop and RL alike).

    With the render ``budget`` K given, the K-th render's caption ends with the instruction to
    answer (:data:`final_turn`): one rule for evaluation and training, whose tools stay
    available, a further call being refused (:func:`refusal`).
    """
    anchor = _anchor(spec, scene, args)
    # Table 3 row 1: no input camera is the anchor.
    text = caption(number, args, "default viewpoint" if isinstance(anchor, Camera) else None)
    if budget is not None and number == budget:
        from think3d.agent.prompts import render_prompt

        text += "\n" + render_prompt("final_turn", max_renders=budget)
    result = render_view(
        scene,
        anchor,
        args.mode,
        args.azimuth,
        args.elevation,
        size,
        view_options=spec.view_options,
        render_options=render_options,
    )
    return result, text


def tool_view_camera(
    spec: ToolSpec, scene: Scene, args: RenderArgs, size: int = RENDER_SIZE
) -> Camera:
    """The virtual camera a validated call renders from, without rendering it (viewers that
    draw many requested viewpoints)."""
    anchor = _anchor(spec, scene, args)
    view = make_view(
        scene,
        anchor,
        args.mode,
        args.azimuth,
        args.elevation,
        size,
        view_options=spec.view_options,
    )
    return view.camera


def _anchor(spec: ToolSpec, scene: Scene, args: RenderArgs) -> int | Camera:
    """The anchor of a call: the chosen camera's number, or, for Table 3 row 1 (anchored at the
    scene's own frame), that frame's camera."""
    return scene_anchor(scene) if spec.anchor == "scene" else args.camera
