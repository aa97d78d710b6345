"""The tools a model may call, each defined once: ``render_view`` (the paper's, in
:mod:`think3d.agent.tool`) and the spatial tools that compute geometry from the reconstruction
(``camera_pose``, ``locate``, ``measure``, ``top_down_map``; their geometry is
:mod:`think3d.spatial`).

A :class:`ToolSet` is what an agent, the RL environment and the MCP server offer: the JSON
schemas of native function calling and of the text protocol's system prompt, the system
prompt's lines, validation (a model's mistake is a :class:`~think3d.agent.tool.ToolError`,
shown to the model; it never raises) and execution (a sentence for the model, a JSON object
for programs, and an image for the two tools that draw one) all come from here.

Budgets (:class:`ToolBudget`): ``render_view`` and ``top_down_map`` draw images and share the
render budget K; the text tools have their own (``max_tool_calls``, default 8). Named points
(``locate``'s P1, P2, …) live in a :class:`PointBook`: one per episode, one per scene id in MCP.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from think3d.agent.tool import (
    RENDER_SIZE,
    RENDER_VIEW,
    RenderArgs,
    ToolError,
    ToolSpec,
    camera_property,
    check_camera,
    coerce_number,
    read_arguments,
    refusal,
    render_tool_view,
    validate_arguments,
)
from think3d.errors import InvalidInputError
from think3d.limits import MAX_ARGUMENT_CHARS, MAX_NAMED_POINTS, echo
from think3d.render import RenderOptions
from think3d.scene import Scene
from think3d.spatial import (
    GROUNDING_SCALE,
    LocatedPoint,
    Place,
    camera_pose,
    locate,
    measure,
    top_down_map,
)

__all__ = [
    "DEFAULT_MAX_TOOL_CALLS",
    "IMAGE_TOOLS",
    "THINK3D_TOOLS",
    "TOOL_NAMES",
    "TOOL_SETS",
    "PointBook",
    "ToolBudget",
    "ToolCallArgs",
    "ToolName",
    "ToolOutput",
    "ToolSet",
]

ToolName = Literal["render_view", "camera_pose", "locate", "measure", "top_down_map"]
TOOL_NAMES: tuple[ToolName, ...] = get_args(ToolName)
IMAGE_TOOLS: frozenset[str] = frozenset({"render_view", "top_down_map"})
"""The tools whose result is an image: they share the render budget K."""

TOOL_SETS: dict[str, tuple[ToolName, ...]] = {
    "think3d": ("render_view",),  # the paper
    "spatial": TOOL_NAMES,
}
"""Tool sets by name: ``think3d`` is the paper's (render_view alone, every default), ``spatial``
all five."""

DEFAULT_MAX_TOOL_CALLS = 8
"""The text tools' own budget per episode (``--max-tool-calls``), besides K for images."""

MAX_LABEL_CHARS = 80
"""Characters of a ``locate`` label or of a place name ``measure`` reads."""


@dataclass(frozen=True)
class CameraPoseArgs:
    camera: int
    relative_to: int


@dataclass(frozen=True)
class LocateArgs:
    camera: int
    x: float | None = None
    y: float | None = None
    box: tuple[float, float, float, float] | None = None
    label: str | None = None


@dataclass(frozen=True)
class MeasureArgs:
    a: str
    b: str
    facing: str | None = None


@dataclass(frozen=True)
class MapArgs:
    pass


ToolCallArgs = RenderArgs | CameraPoseArgs | LocateArgs | MeasureArgs | MapArgs


@dataclass(frozen=True)
class ToolOutput:
    """What a tool call gives: ``text`` for the model (a render's caption, a text tool's
    sentence), ``data`` the JSON object a program checks (``None`` for ``render_view``),
    ``image`` for the image tools, ``args`` the validated arguments."""

    tool: ToolName
    text: str
    args: ToolCallArgs
    data: dict[str, Any] | None = None
    image: np.ndarray | None = None


@dataclass
class PointBook:
    """The named points of one episode (of one scene id in MCP), in the order ``locate``
    found them: P1, P2, … At most :data:`~think3d.limits.MAX_NAMED_POINTS` are kept (a long
    MCP session's oldest go first; names are never reused), so that what a map draws and an
    error lists stays bounded."""

    points: list[LocatedPoint] = field(default_factory=list)
    named: int = 0  # points ever named: the next is P{named + 1}

    def next_name(self) -> str:
        return f"P{max(self.named, len(self.points)) + 1}"

    def add(self, point: LocatedPoint) -> None:
        self.named = max(self.named, len(self.points)) + 1
        self.points.append(point)
        del self.points[:-MAX_NAMED_POINTS]

    def place(self, scene: Scene, reference: str) -> Place:
        """The place ``reference`` names: ``"P2"``, a point's label (the latest point with it),
        or ``"camera 3"``.

        Raises:
            InvalidInputError: the name fits nothing (the message lists what does: the
                latest :data:`LISTED_PLACES` points).
        """
        text = reference.strip()
        camera = re.fullmatch(r"(?:camera|cam)\s*#?\s*(\d{1,6})", text, flags=re.IGNORECASE)
        if camera:
            number = int(camera.group(1))
            if not 1 <= number <= scene.num_cameras:
                raise InvalidInputError(
                    f"camera {number} does not exist; cameras are 'camera 1' to "
                    f"'camera {scene.num_cameras}'"
                )
            return Place.of_camera(scene, number)
        for point in self.points:
            if point.point.lower() == text.lower():
                return Place.of_point(point)
        for point in reversed(self.points):
            if point.label is not None and point.label.lower() == text.lower():
                return Place.of_point(point)
        latest = self.points[-LISTED_PLACES:]
        names = [p.point + (f" ({p.label[:40]})" if p.label else "") for p in latest]
        known = ", ".join(names) if names else "none yet (call locate first)"
        if len(self.points) > len(latest):
            known = f"{known} and {len(self.points) - len(latest)} earlier"
        raise InvalidInputError(
            f"unknown place {echo(reference)}: name a located point ({known}) or a camera "
            f"('camera 1' to 'camera {scene.num_cameras}')"
        )


LISTED_PLACES = 10
"""Named points an unknown-place error lists (the latest ones)."""


@dataclass
class ToolBudget:
    """The two budgets of an episode, one rule for evaluation and RL: image tools (render_view,
    top_down_map) spend K, text tools ``max_tool_calls``; a call with its budget spent is
    refused."""

    max_renders: int
    max_tool_calls: int = DEFAULT_MAX_TOOL_CALLS
    renders: int = 0
    tool_calls: int = 0

    def refusal(self, name: str) -> str | None:
        """The observation refusing a call to ``name`` now, or ``None`` when it may run."""
        if name in IMAGE_TOOLS or name not in TOOL_NAMES:
            return refusal(self.max_renders) if self.renders >= self.max_renders else None
        if self.tool_calls >= self.max_tool_calls:
            return (
                f"Refused: the budget of {self.max_tool_calls} geometry tool call"
                f"{'s' if self.max_tool_calls != 1 else ''} is used up; answer now."
            )
        return None

    def spend(self, name: str) -> None:
        """Count a successful call to ``name``."""
        if name in IMAGE_TOOLS:
            self.renders += 1
        else:
            self.tool_calls += 1


# ---- the spatial tools' schemas and prompt lines ---------------------------------------------


def _coordinate(text: str) -> dict[str, Any]:
    return {"type": "number", "minimum": 0, "maximum": GROUNDING_SCALE, "description": text}


_PLACE = "A located point ('P1', or its label) or a camera ('camera 2')."

_DESCRIPTIONS: dict[str, str] = {
    "camera_pose": (
        "Where input camera `camera` stands and looks, seen from camera `relative_to`, computed "
        "from the 3D reconstruction: its position in relative_to's frame (right, up, forward), "
        "its distance, and how it is turned: yaw > 0 when it is turned to the right of "
        "relative_to's view direction, pitch > 0 when it looks more upward (degrees, about "
        "gravity). Lengths are in the scene's units."
    ),
    "locate": (
        "Point at something in input image `camera` to find it in 3D: give x and y (a pixel), "
        "or box = [x0, y0, x1, y1] around an object, in coordinates from 0 to 1000 of the "
        "image's width and height (the grounding convention of Qwen-VL models: 0, 0 is the "
        "top-left corner, 1000, 1000 the bottom-right). The surface visible there becomes a "
        "named point (P1, P2, ... in the order found) with its distance from the camera and its "
        "direction in the camera's frame; later tools name it ('P1') or by its label."
    ),
    "measure": (
        "The distance from a to b and the direction of b as seen from a; each is a located "
        "point ('P1', or its label) or a camera ('camera 2'). With facing (a point or camera): "
        "standing at a and looking towards facing, gravity up, so angle > 0 means b is to the "
        "right; without it, directions are in camera 1's frame."
    ),
    "top_down_map": (
        "A map of the whole scene seen from straight above, gravity-aligned, turned so that "
        "camera 1 looks towards the top of the image: input cameras as numbered frustums, "
        "located points as labelled crosses, and a scale bar. It is an image and counts as one "
        "of the renders."
    ),
}

_PROMPT_LINES: dict[str, str] = {
    "camera_pose": "camera_pose(camera, relative_to): where a camera stands and how it is "
    "turned relative to another (yaw > 0: turned right; pitch > 0: looks more upward).",
    "locate": "locate(camera, x, y) or locate(camera, box=[x0, y0, x1, y1], label=...): point "
    f"into input image `camera` (coordinates 0 to {GROUNDING_SCALE} of its width and height, "
    "0, 0 = top-left) to get a named 3D point P1, P2, ... with its distance and direction "
    "from that camera.",
    "measure": "measure(a, b, facing): the distance from a to b and b's direction from a "
    "(points 'P1' or labels, cameras 'camera 2'); with facing, as seen standing at a looking "
    "at facing (angle > 0: to the right), else in camera 1's frame.",
    "top_down_map": "top_down_map(): the scene from above, camera 1 looking up the image, "
    "cameras and named points drawn, with a scale bar; an image that counts as one render.",
}


def _parameters(name: str, num_cameras: int | None) -> dict[str, Any]:
    if name == "camera_pose":
        properties: dict[str, Any] = {
            "camera": camera_property(num_cameras, "The camera to describe"),
            "relative_to": camera_property(
                num_cameras, "The camera whose frame it is described in (default 1)"
            ),
        }
        required = ["camera"]
    elif name == "locate":
        properties = {
            "camera": camera_property(num_cameras, "The input image pointed into"),
            "x": _coordinate(f"Pixel column, 0 (left edge) to {GROUNDING_SCALE} (right edge)."),
            "y": _coordinate(f"Pixel row, 0 (top edge) to {GROUNDING_SCALE} (bottom edge)."),
            "box": {
                "type": "array",
                "items": {"type": "number", "minimum": 0, "maximum": GROUNDING_SCALE},
                "minItems": 4,
                "maxItems": 4,
                "description": f"[x0, y0, x1, y1] around an object, 0 to {GROUNDING_SCALE}; "
                "instead of x and y.",
            },
            "label": {
                "type": "string",
                "maxLength": MAX_LABEL_CHARS,
                "description": "What is pointed at ('sofa'): later tools may name it so.",
            },
        }
        required = ["camera"]
    elif name == "measure":
        properties = {
            "a": {"type": "string", "description": "Where to measure from. " + _PLACE},
            "b": {"type": "string", "description": "What to measure to. " + _PLACE},
            "facing": {
                "type": "string",
                "description": "Optional: what a faces (sets left/right). " + _PLACE,
            },
        }
        required = ["a", "b"]
    else:
        properties, required = {}, []
    return {
        "type": "object",
        "properties": properties,
        "required": required,
        "additionalProperties": False,
    }


def _openai_schema(name: str, num_cameras: int) -> dict[str, Any]:
    return {
        "type": "function",
        "function": {
            "name": name,
            "description": _DESCRIPTIONS[name],
            "parameters": _parameters(name, num_cameras),
        },
    }


def _docstring(name: str) -> str:
    properties = _parameters(name, 2)["properties"]
    lines = [_DESCRIPTIONS[name]]
    if properties:
        lines += ["", "Args:"]
        lines += [
            f"    {key}: {value['description'].replace('1 to 2', '1 to the number of images')}"
            for key, value in properties.items()
        ]
    return "\n".join(lines)


# ---- validation --------------------------------------------------------------------------


def _allowed(name: str) -> str:
    return {
        "camera_pose": "call camera_pose with camera and relative_to (camera numbers)",
        "locate": f"call locate with camera and either x and y, or box [x0, y0, x1, y1] "
        f"(0 to {GROUNDING_SCALE}), and an optional label",
        "measure": "call measure with a and b (and optionally facing), each 'P1', a point's "
        "label or 'camera 2'",
        "top_down_map": "call top_down_map with no arguments",
    }[name]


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


def _text_value(value: object, key: str, allowed: str) -> str | ToolError:
    if not isinstance(value, str) or not value.strip():
        return ToolError(f"Error: {key} must be a non-empty text, got {echo(value)}; {allowed}.")
    if len(value) > MAX_LABEL_CHARS:
        return ToolError(f"Error: {key} is longer than {MAX_LABEL_CHARS} characters; {allowed}.")
    return value.strip()


def _check(name: str, arguments: dict[str, Any], num_cameras: int) -> ToolCallArgs | ToolError:
    """The arguments of a spatial tool, checked against its schema."""
    allowed = _allowed(name)
    parameters = _parameters(name, num_cameras)
    missing = [key for key in parameters["required"] if arguments.get(key) is None]
    if missing:
        return ToolError(f"Error: missing argument(s) {', '.join(missing)}; {allowed}.")
    extra = sorted(str(key)[:40] for key in set(arguments) - set(parameters["properties"]))
    if extra:
        shown = ", ".join(extra[:5]) + (f" and {len(extra) - 5} more" if len(extra) > 5 else "")
        return ToolError(f"Error: unknown argument(s) {shown}; {allowed}.")
    if name == "camera_pose":
        camera = check_camera(arguments["camera"], num_cameras)
        if isinstance(camera, ToolError):
            return camera
        given = arguments.get("relative_to")
        reference = 1 if given is None else check_camera(given, num_cameras, "relative_to")
        if isinstance(reference, ToolError):
            return reference
        return CameraPoseArgs(camera, reference)
    if name == "locate":
        return _check_locate(arguments, num_cameras, allowed)
    if name == "measure":
        places = {}
        for key in ("a", "b", "facing"):
            if arguments.get(key) is None:
                continue
            text = _text_value(arguments[key], key, allowed)
            if isinstance(text, ToolError):
                return text
            places[key] = text
        return MeasureArgs(places["a"], places["b"], places.get("facing"))
    return MapArgs()


def _check_locate(
    arguments: dict[str, Any], num_cameras: int, allowed: str
) -> LocateArgs | ToolError:
    camera = check_camera(arguments["camera"], num_cameras)
    if isinstance(camera, ToolError):
        return camera
    label = arguments.get("label")
    if label is not None:
        label = _text_value(label, "label", allowed)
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


# ---- the set -----------------------------------------------------------------------------


@dataclass(frozen=True)
class ToolSet:
    """The tools offered: ``names`` (a subset of :data:`TOOL_NAMES`, in that order) and the
    render tool's settings (its Table 3 row and views).

    >>> ToolSet.parse("spatial").label
    'spatial'
    >>> ToolSet.parse("render_view,camera_pose").names
    ('render_view', 'camera_pose')
    """

    names: tuple[ToolName, ...] = ("render_view",)
    render: ToolSpec = RENDER_VIEW

    def __post_init__(self) -> None:
        unknown = [name for name in self.names if name not in TOOL_NAMES]
        if unknown or not self.names:
            raise InvalidInputError(
                f"tools: {', '.join(map(str, unknown)) or 'none'}; use a set "
                f"({', '.join(TOOL_SETS)}) or a comma-separated list of {', '.join(TOOL_NAMES)}"
            )

    @classmethod
    def parse(cls, text: str | Iterable[str], render: ToolSpec = RENDER_VIEW) -> ToolSet:
        """A set by name (``think3d``, ``spatial``) or a list (``"render_view,camera_pose"``)."""
        if isinstance(text, str):
            if text.strip() in TOOL_SETS:
                return cls(TOOL_SETS[text.strip()], render)
            items = [item.strip() for item in text.split(",") if item.strip()]
        else:
            items = list(text)
        unknown = [item for item in items if item not in TOOL_NAMES]
        if unknown or not items:
            raise InvalidInputError(
                f"tools: {echo(text)} is not a tool set; use one of {', '.join(TOOL_SETS)} or a "
                f"comma-separated list of {', '.join(TOOL_NAMES)}"
            )
        return cls(tuple(name for name in TOOL_NAMES if name in items), render)

    @property
    def label(self) -> str:
        """The set's name when it has one, else the comma-separated list (results record it)."""
        for name, members in TOOL_SETS.items():
            if members == self.names:
                return name
        return ",".join(self.names)

    @property
    def text_tools(self) -> tuple[ToolName, ...]:
        return tuple(name for name in self.names if name not in IMAGE_TOOLS)

    @property
    def draws_images(self) -> bool:
        return any(name in IMAGE_TOOLS for name in self.names)

    def openai_schemas(self, num_cameras: int) -> list[dict[str, Any]]:
        """The ``tools`` of a Chat Completions request (and of the text protocol's prompt)."""
        return [
            self.render.openai_schema(num_cameras)
            if name == "render_view"
            else _openai_schema(name, num_cameras)
            for name in self.names
        ]

    def parameters(self, name: ToolName, num_cameras: int | None) -> dict[str, Any]:
        """A tool's argument schema (``num_cameras`` ``None``: any scene, as MCP serves)."""
        if name == "render_view":
            return self.render.parameters(num_cameras)
        return _parameters(name, num_cameras)

    def description(self, name: ToolName) -> str:
        return self.render.description if name == "render_view" else _DESCRIPTIONS[name]

    def docstring(self, name: ToolName) -> str:
        """A Google-style docstring (TRL builds a tool from a method's signature and this)."""
        return self.render.docstring() if name == "render_view" else _docstring(name)

    def prompt_lines(self) -> list[str]:
        """The system prompt's lines for the text tools and the map (render_view has its own
        paragraph, :meth:`ToolSpec.sentences`)."""
        return [_PROMPT_LINES[name] for name in self.names if name != "render_view"]

    def validate(self, name: str, raw: object, num_cameras: int) -> ToolCallArgs | ToolError:
        """Check a call (its name and its arguments: a JSON string or an object)."""
        if self.names == ("render_view",):  # the paper's set: its messages exactly
            return validate_arguments(raw, num_cameras, name, self.render)
        tools = ", ".join(self.names)
        if isinstance(raw, str) and len(raw) > MAX_ARGUMENT_CHARS:
            return ToolError(
                f"Error: the arguments are {len(raw):,} characters long (at most "
                f"{MAX_ARGUMENT_CHARS:,}); the tools are {tools}."
            )
        if not name:
            return ToolError(
                'Error: the tool call could not be read; write <tool_call>{"name": "<tool>", '
                f'"arguments": {{...}}}}</tool_call> with one of the tools: {tools}.'
            )
        if name not in self.names:
            return ToolError(f"Error: unknown tool {echo(name)}; the tools are {tools}.")
        if name == "render_view":
            return validate_arguments(raw, num_cameras, name, self.render)
        arguments = read_arguments(raw, _allowed(name))
        if isinstance(arguments, ToolError):
            return arguments
        return _check(name, arguments, num_cameras)

    def execute(
        self,
        scene: Scene,
        args: ToolCallArgs,
        points: PointBook,
        *,
        render_number: int,
        size: int = RENDER_SIZE,
        render_options: RenderOptions | None = None,
        budget: int | None = None,
    ) -> ToolOutput:
        """Run a validated call on ``scene``. An image tool's caption is ``Render n: …``
        (``render_number`` = n; the K-th ends with the instruction to answer when ``budget`` =
        K is given); ``locate`` adds its point to ``points``.

        Raises:
            InvalidInputError: the geometry has no answer (a pixel showing background, a box
                over too few points, an unknown place): the caller shows it to the model.
        """
        if isinstance(args, RenderArgs):
            result, text = render_tool_view(
                self.render, scene, args, render_number, size,
                render_options=render_options, budget=budget,
            )  # fmt: skip
            return ToolOutput("render_view", text, args, image=result.image)
        if isinstance(args, MapArgs):
            # A map needs room for its labels and scale bar: at least 64 pixels.
            places = [Place.of_point(point) for point in points.points]
            drawn = top_down_map(scene, places, size=max(64, size))
            text = f"Render {render_number}: {drawn.sentence()}"
            if budget is not None and render_number == budget:
                from think3d.agent.prompts import render_prompt

                text += "\n" + render_prompt("final_turn", max_renders=budget)
            return ToolOutput("top_down_map", text, args, data=drawn.to_json(), image=drawn.image)
        if isinstance(args, CameraPoseArgs):
            pose = camera_pose(scene, args.camera, args.relative_to)
            return ToolOutput("camera_pose", pose.sentence(), args, data=pose.to_json())
        if isinstance(args, LocateArgs):
            point = locate(
                scene, args.camera, x=args.x, y=args.y, box=args.box, label=args.label,
                name=points.next_name(),
            )  # fmt: skip
            points.add(point)
            return ToolOutput("locate", point.sentence(), args, data=point.to_json())
        origin, to = points.place(scene, args.a), points.place(scene, args.b)
        facing = None if args.facing is None else points.place(scene, args.facing)
        if facing is not None and np.allclose(facing.position, origin.position):
            raise InvalidInputError(
                f"facing: {facing.name} is where {origin.name} is; face something else"
            )
        measured = measure(scene, origin, to, facing)
        return ToolOutput("measure", measured.sentence(), args, data=measured.to_json())


THINK3D_TOOLS = ToolSet()
"""The paper's tool set: render_view alone."""
