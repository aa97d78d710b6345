"""The paper's tool, ``render_view``: a :class:`ToolSpec` is the tool with its settings (Table 3
row, view preset), and writes its own description, schema and prompt paragraph from them.

Validation coerces what a model plainly meant (numeric strings, an integral float camera, mode
case) and turns everything else into a :class:`~think3d.agent.tools.base.ToolError` naming the
argument and what is allowed; execution renders with :func:`~think3d.render.render_view`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

from think3d._checks import is_number
from think3d._json import parse_json
from think3d.agent.tools.base import (
    RENDER_SIZE,
    Parameter,
    ToolContext,
    ToolError,
    ToolOutput,
    check_call,
    check_camera,
    coerce_number,
    docstring,
    json_parameters,
    openai_schema,
    oversized,
    read_arguments,
    with_final_turn,
)
from think3d.errors import InvalidInputError
from think3d.geometry import (
    AZIMUTH_RANGE,
    ELEVATION_RANGE,
    ViewMode,
    ViewOptions,
    make_view,
    scene_anchor,
)
from think3d.limits import echo
from think3d.render import RenderOptions, RenderResult, render_view
from think3d.scene import Camera, Scene

__all__ = [
    "ABLATIONS",
    "RENDER_VIEW",
    "VIEW_PRESETS",
    "Ablation",
    "RenderArgs",
    "ToolSpec",
    "ViewPreset",
    "caption",
    "render_tool_view",
    "tool_view_camera",
    "validate_arguments",
]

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
        return ViewOptions.preset(self.view_preset)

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

    # ---- the Tool protocol (think3d.agent.tools.base.Tool) ------------------------------

    draws_image = True
    nulls_are_values = True  # {"camera": null} is told what a camera must be
    fails_on_bad_scene = True  # a checked view that cannot be rendered is the scene's fault
    prompt_line = None  # the system prompt has a paragraph of its own: sentences()

    @property
    def args_type(self) -> type:
        return RenderArgs

    def signature(self) -> tuple[Parameter, ...]:
        ego = "ego" in self.modes
        camera = Parameter("camera", "integer", "Anchor camera", camera=True)
        mode = Parameter(
            "mode",
            "string",
            " ".join(_MODE_TEXT[mode] for mode in self.modes).rstrip(";"),
            schema={"enum": list(self.modes)},
        )
        azimuth = Parameter(
            "azimuth",
            "number",
            "Horizontal angle in degrees, -180 to 180. global: positive shows the scene from "
            "further to the anchor's right" + ("; ego: positive turns right." if ego else "."),
            schema={"minimum": AZIMUTH_RANGE[0], "maximum": AZIMUTH_RANGE[1]},
        )
        elevation = Parameter(
            "elevation",
            "number",
            "Vertical angle in degrees, -90 to 90, from the anchor's own pitch. global: "
            "positive views from above" + ("; ego: positive looks up." if ego else "."),
            schema={"minimum": ELEVATION_RANGE[0], "maximum": ELEVATION_RANGE[1]},
        )
        # Without camera choice (Table 3 rows 1-2) every view is anchored at camera 1.
        return (
            (camera, mode, azimuth, elevation) if self.camera_choice else (mode, azimuth, elevation)
        )

    def allowed(self, num_cameras: int) -> str:
        modes = " or ".join(f"'{m}'" for m in self.modes)
        camera_text = f"camera (integer 1-{num_cameras}), " if self.camera_choice else ""
        return (
            f"call {self.name} with {camera_text}mode ({modes}), azimuth (-180 to 180) and "
            "elevation (-90 to 90)"
        )

    def validate(self, arguments: dict[str, Any], num_cameras: int) -> RenderArgs | ToolError:
        """Check and coerce a call's arguments (an object). Coercions: numeric strings
        (``"45"``, ``"2"``), integral floats for the camera (``2.0``), mode case and
        whitespace."""
        camera = check_camera(arguments["camera"], num_cameras) if self.camera_choice else 1
        if isinstance(camera, ToolError):
            return camera
        mode = arguments["mode"]
        mode = mode.strip().lower() if isinstance(mode, str) else mode  # "Global " is not a mistake
        if mode not in self.modes:
            modes = " or ".join(f"'{m}'" for m in self.modes)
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

    def execute(self, args: RenderArgs, context: ToolContext) -> ToolOutput:
        result, text = render_tool_view(
            self, context.scene, args, context.render_number, context.size,
            render_options=context.render_options, budget=context.final_turn,
        )  # fmt: skip
        return ToolOutput(self.name, text, args, image=result.image)

    # ---- the same, as the JSON and text that frameworks take --------------------------

    def parameters(self, num_cameras: int | None) -> dict[str, Any]:
        """The JSON Schema of the arguments for a scene with ``num_cameras`` cameras
        (``None``: any scene, as MCP serves many: the camera's upper bound is left out)."""
        return json_parameters(self, num_cameras)

    @property
    def arguments(self) -> tuple[str, ...]:
        return tuple(parameter.name for parameter in self.signature())

    def docstring(self) -> str:
        """A Google-style docstring (description + ``Args:``) for frameworks that build tool
        schemas from Python signatures, such as TRL's environments."""
        return docstring(self)

    def openai_schema(self, num_cameras: int) -> dict[str, Any]:
        """The ``tools`` entry of a Chat Completions request."""
        return openai_schema(self, num_cameras)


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


def caption(render_number: int, args: RenderArgs, anchor: str | None = None) -> str:
    """``Render 2: camera 3, global, azimuth 45°, elevation 30°``; ``anchor`` names the
    viewpoint the view turns about when it is not the argument's camera (Table 3 row 1:
    ``"default viewpoint"``)."""
    return (
        f"Render {render_number}: {anchor or f'camera {args.camera}'}, {args.mode}, azimuth "
        f"{args.azimuth:g}°, elevation {args.elevation:g}°"
    )


def validate_arguments(
    raw: object, num_cameras: int, name: str = "render_view", spec: ToolSpec | None = None
) -> RenderArgs | ToolError:
    """Check and coerce a call of the paper's tool set, ``render_view`` alone: its name and
    its arguments (a JSON string or an object), with that set's own error texts.

    Coercions: numeric strings (``"45"``, ``"2"``), integral floats for the camera
    (``2.0``), mode case and whitespace. Everything else that does not fit the schema is a
    :class:`ToolError` naming the argument and what is allowed.
    """
    spec = spec or RENDER_VIEW
    allowed = spec.allowed(num_cameras)
    too_long = oversized(raw, allowed)
    if too_long is not None:
        return too_long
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
    checked: RenderArgs | ToolError = check_call(spec, arguments, num_cameras)
    return checked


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
    answer (:func:`~think3d.agent.tools.base.with_final_turn`).
    """
    anchor = _anchor(spec, scene, args)
    # Table 3 row 1: no input camera is the anchor.
    text = caption(number, args, "default viewpoint" if isinstance(anchor, Camera) else None)
    text = with_final_turn(text, number, budget)
    view = (scene, anchor, args.mode, args.azimuth, args.elevation, size)
    return render_view(*view, view_options=spec.view_options, render_options=render_options), text


def tool_view_camera(
    spec: ToolSpec, scene: Scene, args: RenderArgs, size: int = RENDER_SIZE
) -> Camera:
    """The virtual camera a validated call renders from, without rendering it (viewers that
    draw many requested viewpoints)."""
    anchor = _anchor(spec, scene, args)
    view = (scene, anchor, args.mode, args.azimuth, args.elevation, size)
    return make_view(*view, view_options=spec.view_options).camera


def _anchor(spec: ToolSpec, scene: Scene, args: RenderArgs) -> int | Camera:
    """The anchor of a call: the chosen camera's number, or, for Table 3 row 1 (anchored at the
    scene's own frame), that frame's camera."""
    return scene_anchor(scene) if spec.anchor == "scene" else args.camera
