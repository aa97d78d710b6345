"""What every tool is made of: the :class:`Tool` protocol, its typed :class:`Parameter`\\ s,
:class:`ToolError` and :class:`ToolOutput`, and the argument readers the tools share.

A tool is one object that says everything about itself: its name, its parameters (with their
types and bounds, from which the JSON Schema of function calling, the Python signatures of RL's
environment and of MCP's tools, and the docstrings are all written), its description and its
line in the system prompt, how a model's arguments are checked (a mistake is a
:class:`ToolError` whose text the model reads; a check never raises) and how a checked call
runs (:class:`ToolOutput`: a sentence for the model, a JSON object for programs, an image for
the tools that draw). :class:`~think3d.agent.toolset.ToolSet` composes tools and owns the one
path of a call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np

from think3d._json import parse_json
from think3d.limits import MAX_ARGUMENT_CHARS, echo

if TYPE_CHECKING:
    from think3d.agent.tools.points import PointBook
    from think3d.render import RenderOptions
    from think3d.sandbox import CellResult
    from think3d.scene import Scene

__all__ = [
    "RENDER_SIZE",
    "CodeHost",
    "Parameter",
    "Tool",
    "ToolContext",
    "ToolError",
    "ToolOutput",
    "camera_property",
    "check_call",
    "check_camera",
    "check_names",
    "check_text",
    "coerce_number",
    "docstring",
    "json_parameters",
    "openai_schema",
    "oversized",
    "read_arguments",
    "refusal",
    "with_final_turn",
]

RENDER_SIZE = 512
"""Long side of every render the model sees, in evaluation and in RL alike."""

JsonType = Literal["integer", "number", "string", "array"]


@dataclass(frozen=True)
class Parameter:
    """One argument of a tool.

    Args:
        name: the argument's name (a Python identifier: RL and MCP make keywords of it).
        type: its JSON type (``array``: of numbers).
        description: what it is (a camera argument's text is completed with the range of
            camera numbers, which depends on the scene).
        required: a call must give it.
        default: the value RL's environment method passes when the model leaves it out
            (``None``: the argument is left out of the call).
        camera: the argument is an input camera's number, 1 to the scene's cameras.
        schema: further JSON Schema keywords (bounds, ``enum``, ``items``, ...).
    """

    name: str
    type: JsonType
    description: str
    required: bool = True
    default: Any = None
    camera: bool = False
    schema: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"parameter name {self.name!r} is not an identifier")

    def json_schema(self, num_cameras: int | None) -> dict[str, Any]:
        """The argument's JSON Schema for a scene with ``num_cameras`` cameras (``None``: any
        scene, as MCP serves many: the camera's upper bound is left out)."""
        if self.camera:
            return camera_property(num_cameras, self.description)
        return {"type": self.type, **self.schema, "description": self.description}

    @property
    def annotation(self) -> Any:
        """The argument's Python type, as RL's environment methods declare it."""
        python = {"integer": int, "number": float, "string": str, "array": list[float]}
        kind = python[self.type]
        return kind if self.required or self.default is not None else kind | None


@dataclass
class ToolContext:
    """What a checked call runs with: the scene, the episode's named points, the size of the
    images drawn, the number the next image gets (``Render n: …``) and, when the render budget
    K is given as ``final_turn``, whether that image is the K-th (its caption then says to
    answer now)."""

    scene: Scene
    points: PointBook
    render_number: int
    size: int = RENDER_SIZE
    render_options: RenderOptions | None = None
    final_turn: int | None = None
    code: CodeHost | None = None


class CodeHost(Protocol):
    """What ``run_python`` runs a cell with (:class:`~think3d.agent.toolset.ToolSession`'s):
    the episode's kernel, its tool calls answered by the tool set and its ``show`` images
    spending K; ``shown`` holds this cell's images with their captions."""

    shown: list[tuple[np.ndarray, str]]

    def run_cell(self, code: str) -> CellResult: ...


@dataclass(frozen=True)
class ToolError:
    """A model mistake, reported back to the model as an observation."""

    message: str


@dataclass(frozen=True)
class ToolOutput:
    """What a tool call gives: ``text`` for the model (a render's caption, a text tool's
    sentence), ``data`` the JSON object a program checks (``None`` for ``render_view``),
    ``image`` for the image tools, ``args`` the checked arguments; ``shown``, the images a
    ``run_python`` cell showed, each with its caption (``Render n: …``)."""

    tool: str
    text: str
    args: Any
    data: dict[str, Any] | None = None
    image: np.ndarray | None = None
    shown: tuple[tuple[np.ndarray, str], ...] = ()


class Tool(Protocol):
    """One tool, everything about it in one object (one module each under
    ``think3d/agent/tools/``; :data:`~think3d.agent.tools.TOOLS` registers it)."""

    @property
    def name(self) -> str:
        """The function name the model calls."""
        ...

    @property
    def draws_image(self) -> bool:
        """Its result is an image: it spends the render budget K (else ``max_tool_calls``)."""
        ...

    @property
    def nulls_are_values(self) -> bool:
        """A ``null`` argument is a value that :meth:`validate` judges (``render_view``'s
        rule), not an argument left out (every other tool's)."""
        ...

    @property
    def fails_on_bad_scene(self) -> bool:
        """A checked call fails only when the scene cannot be used (the agent then ends the
        episode with an error); otherwise a failure is the model's (an observation)."""
        ...

    @property
    def description(self) -> str:
        """What the tool does (the function description)."""
        ...

    @property
    def prompt_line(self) -> str | None:
        """Its line in the system prompt (``None``: the prompt has a paragraph of its own)."""
        ...

    @property
    def args_type(self) -> type:
        """The type of its checked arguments (what :meth:`validate` returns)."""
        ...

    def signature(self) -> Sequence[Parameter]:
        """Its arguments, in call order (its typed signature)."""
        ...

    def allowed(self, num_cameras: int) -> str:
        """What a correct call looks like; every error ends with it (models fix a call from
        the error text far more often than from the schema they were given)."""
        ...

    def validate(self, arguments: dict[str, Any], num_cameras: int) -> Any:
        """The checked arguments of a call (its arguments as an object, every required one
        there and none unknown: :func:`check_call` has checked the names), or the
        :class:`ToolError` that says what is wrong; never raises."""
        ...

    def execute(self, args: Any, context: ToolContext) -> ToolOutput:
        """Run a checked call.

        Raises:
            InvalidInputError: the geometry has no answer there (a pixel showing
                background, an unknown place): the message is shown to the model.
        """
        ...


def json_parameters(tool: Tool, num_cameras: int | None) -> dict[str, Any]:
    """The JSON Schema of a tool's arguments for a scene with ``num_cameras`` cameras."""
    parameters = tool.signature()
    return {
        "type": "object",
        "properties": {p.name: p.json_schema(num_cameras) for p in parameters},
        "required": [p.name for p in parameters if p.required],
        "additionalProperties": False,
    }


def openai_schema(tool: Tool, num_cameras: int) -> dict[str, Any]:
    """The ``tools`` entry of a Chat Completions request."""
    return {
        "type": "function",
        "function": {
            "name": tool.name,
            "description": tool.description,
            "parameters": json_parameters(tool, num_cameras),
        },
    }


def docstring(tool: Tool) -> str:
    """A Google-style docstring (description + ``Args:``) for frameworks that build tool
    schemas from Python signatures, such as TRL's environments (a camera's range is "1 to the
    number of input images")."""
    properties = json_parameters(tool, 2)["properties"]
    lines = [tool.description]
    if properties:
        lines += ["", "Args:"]
        cameras = "1 to the number of input images"
        lines += [
            f"    {key}: {value['description'].replace('1 to 2', cameras)}"
            for key, value in properties.items()
        ]
    return "\n".join(lines)


def refusal(max_renders: int) -> str:
    """The observation for a call beyond the render budget (agent loop and RL alike)."""
    return f"Refused: the render budget of {max_renders} is used up; answer now."


def with_final_turn(text: str, render_number: int, budget: int | None) -> str:
    """An image's caption; with the render ``budget`` K given, the K-th ends with the
    instruction to answer: one rule for evaluation and training, whose tools stay available (a
    further call is refused, :func:`refusal`)."""
    if budget is None or render_number != budget:
        return text
    from think3d.agent.prompts import render_prompt  # Jinja2 is the agent extra's

    return text + "\n" + render_prompt("final_turn", max_renders=budget)


def oversized(raw: object, allowed: str) -> ToolError | None:
    """The error for arguments longer than :data:`~think3d.limits.MAX_ARGUMENT_CHARS`, or
    ``None``; checked first: parsing a megabyte of JSON, or echoing it, would cost more than
    the call."""
    if isinstance(raw, str) and len(raw) > MAX_ARGUMENT_CHARS:
        return ToolError(
            f"Error: the arguments are {len(raw):,} characters long (at most "
            f"{MAX_ARGUMENT_CHARS:,}); {allowed}."
        )
    return None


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


def check_call(tool: Tool, arguments: dict[str, Any], num_cameras: int) -> Any:
    """A call's arguments checked: their names against the tool's signature, then the tool's
    own :meth:`~Tool.validate`; the checked arguments or the :class:`ToolError`."""
    allowed = tool.allowed(num_cameras)
    wrong = check_names(
        arguments, tool.signature(), allowed, null_is_missing=not tool.nulls_are_values
    )
    return wrong if wrong is not None else tool.validate(arguments, num_cameras)


def check_names(
    arguments: dict[str, Any],
    parameters: Sequence[Parameter],
    allowed: str,
    *,
    null_is_missing: bool = True,
) -> ToolError | None:
    """The error for missing required or unknown arguments, or ``None``. With
    ``null_is_missing`` a ``null`` counts as left out (``render_view`` reads a ``null`` as a
    value, and says what is wrong with it)."""
    given = {k for k, v in arguments.items() if not (null_is_missing and v is None)}
    missing = [p.name for p in parameters if p.required and p.name not in given]
    if missing:
        return ToolError(f"Error: missing argument(s) {', '.join(missing)}; {allowed}.")
    # Extra arguments are an error, not ignored: a model that sends "distance" believes it
    # controls something, and should learn that it does not.
    extra = sorted(str(key)[:40] for key in set(arguments) - {p.name for p in parameters})
    if extra:
        shown = ", ".join(extra[:5]) + (f" and {len(extra) - 5} more" if len(extra) > 5 else "")
        return ToolError(f"Error: unknown argument(s) {shown}; {allowed}.")
    return None


def check_text(value: object, key: str, allowed: str, max_chars: int) -> str | ToolError:
    """A non-empty text of at most ``max_chars`` characters, stripped, or the error."""
    if not isinstance(value, str) or not value.strip():
        return ToolError(f"Error: {key} must be a non-empty text, got {echo(value)}; {allowed}.")
    if len(value) > max_chars:
        return ToolError(f"Error: {key} is longer than {max_chars} characters; {allowed}.")
    return value.strip()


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
