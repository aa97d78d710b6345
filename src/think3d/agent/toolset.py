"""A :class:`ToolSet` is what an agent, the RL environment and the MCP server offer: tools
composed from the registry (:data:`~think3d.agent.tools.TOOLS`, one object per tool), with the
one path every call takes, :meth:`ToolSet.call`: refuse (the budget is spent) → validate (a
model's mistake is a :class:`~think3d.agent.tools.ToolError`, shown to the model; it never
raises) → execute → the observation (a sentence for the model, a JSON object for programs, an
image for the tools that draw; a geometry failure is the text ``Error: …``).

Budgets (:class:`ToolBudget`): the image tools (``render_view``, ``top_down_map``) share the
render budget K; the text tools have their own (``max_tool_calls``, default 8). Named points
(``locate``'s P1, P2, …) live in a :class:`~think3d.agent.tools.PointBook`: one per episode,
one per scene id in MCP; both are held, with the images drawn so far, by a
:class:`ToolSession`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from think3d.agent.tools import (
    RENDER_SIZE,
    RENDER_VIEW,
    TOOLS,
    CameraPoseArgs,
    LocateArgs,
    MapArgs,
    MeasureArgs,
    PointBook,
    RenderArgs,
    Tool,
    ToolContext,
    ToolError,
    ToolOutput,
    ToolSpec,
    read_arguments,
    refusal,
    validate_arguments,
)
from think3d.agent.tools.base import (
    check_call,
    docstring,
    json_parameters,
    openai_schema,
    oversized,
    with_final_turn,
)
from think3d.errors import InvalidInputError
from think3d.limits import echo
from think3d.render import RenderOptions
from think3d.sandbox import CellResult, Kernel, KernelLimits, SandboxName
from think3d.scene import Scene

__all__ = [
    "DEFAULT_MAX_TOOL_CALLS",
    "IMAGE_TOOLS",
    "THINK3D_TOOLS",
    "TOOL_NAMES",
    "TOOL_SETS",
    "CallOutcome",
    "PointBook",
    "ToolBudget",
    "ToolCallArgs",
    "ToolName",
    "ToolOutput",
    "ToolSession",
    "ToolSet",
]

ToolName = str
"""A tool's name: a key of :data:`~think3d.agent.tools.TOOLS`."""
TOOL_NAMES: tuple[ToolName, ...] = tuple(TOOLS)
IMAGE_TOOLS: frozenset[str] = frozenset(name for name, tool in TOOLS.items() if tool.draws_image)
"""The tools whose result is an image: they share the render budget K."""

TOOL_SETS: dict[str, tuple[ToolName, ...]] = {
    "think3d": ("render_view",),  # the paper
    "spatial": ("render_view", "camera_pose", "locate", "measure", "top_down_map"),
    "code": ("render_view", "run_python"),  # SpatialClaw's style: views and code
}
"""Tool sets by name: ``think3d`` is the paper's (render_view alone, every default),
``spatial`` the views and the geometry tools, ``code`` the views and ``run_python``."""

KERNEL_TOOLS: tuple[ToolName, ...] = (*TOOL_SETS["spatial"][1:], "render_view")
"""The tools a ``run_python`` cell calls as functions (whatever the set offers the model)."""

DEFAULT_MAX_TOOL_CALLS = 8
"""The text tools' own budget per episode (``--max-tool-calls``), besides K for images."""

ToolCallArgs = RenderArgs | CameraPoseArgs | LocateArgs | MeasureArgs | MapArgs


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
        if name not in TOOLS or TOOLS[name].draws_image:
            return self.image_refusal()
        if self.tool_calls >= self.max_tool_calls:
            return (
                f"Refused: the budget of {self.max_tool_calls} geometry tool call"
                f"{'s' if self.max_tool_calls != 1 else ''} is used up; answer now."
            )
        return None

    def image_refusal(self) -> str | None:
        """The observation refusing one more image (a render, a map, a cell's ``show``) now,
        or ``None`` when K allows it."""
        return refusal(self.max_renders) if self.renders >= self.max_renders else None

    def spend(self, name: str) -> None:
        """Count a successful call to ``name`` (an image tool's spends K)."""
        if TOOLS[name].draws_image:
            self.renders += 1
        else:
            self.tool_calls += 1


@dataclass
class ToolSession:
    """What the calls of one episode (of one MCP scene id) share: the named points, the
    budget (``None``: no limit, as MCP serves), the images drawn so far (``Render n: …``
    counts them), how images are drawn and, for ``run_python``, the episode's kernel (made
    on the first cell with ``code_sandbox`` and ``code_limits``, over the scene and the input
    images; :meth:`close` ends it)."""

    points: PointBook = field(default_factory=PointBook)
    budget: ToolBudget | None = None
    images: int = 0
    size: int = RENDER_SIZE
    render_options: RenderOptions | None = None
    code_sandbox: SandboxName = "bubblewrap"
    code_limits: KernelLimits = field(default_factory=KernelLimits)
    input_images: tuple[np.ndarray, ...] = ()
    kernel: Kernel | None = None

    def kernel_for(self, scene: Scene) -> Kernel:
        """The episode's kernel over ``scene`` (started by its first cell)."""
        if self.kernel is None:
            self.kernel = Kernel(
                scene,
                self.input_images,
                sandbox=self.code_sandbox,
                limits=self.code_limits,
                tools=KERNEL_TOOLS,
            )
        return self.kernel

    def close(self) -> None:
        """End the episode's kernel, if one was started (the episode is over)."""
        kernel, self.kernel = self.kernel, None
        if kernel is not None:
            kernel.close()


@dataclass(frozen=True)
class CallOutcome:
    """One call's result: ``status`` ``ok`` (``output`` holds it), ``refused`` (its budget is
    spent), ``invalid`` (the arguments are wrong) or ``failed`` (the geometry has no answer
    there; ``failure`` is the exception); ``text`` is the observation the model reads either
    way; ``seconds`` the execution's own time."""

    name: str
    status: Literal["ok", "refused", "invalid", "failed"]
    text: str
    output: ToolOutput | None = None
    render_number: int | None = None
    seconds: float = 0.0
    failure: InvalidInputError | None = None


@dataclass(frozen=True)
class ToolSet:
    """The tools offered: ``names`` (registered tools, :data:`~think3d.agent.tools.TOOLS`, in
    its order) and the render tool's settings (its Table 3 row and views).

    >>> ToolSet.parse("spatial").label
    'spatial'
    >>> ToolSet.parse("render_view,camera_pose").names
    ('render_view', 'camera_pose')
    """

    names: tuple[ToolName, ...] = ("render_view",)
    render: ToolSpec = RENDER_VIEW

    def __post_init__(self) -> None:
        unknown = [name for name in self.names if name not in TOOLS]
        if unknown or not self.names:
            raise InvalidInputError(
                f"tools: {', '.join(map(str, unknown)) or 'none'}; use a set "
                f"({', '.join(TOOL_SETS)}) or a comma-separated list of {', '.join(TOOLS)}"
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
        unknown = [item for item in items if item not in TOOLS]
        if unknown or not items:
            raise InvalidInputError(
                f"tools: {echo(text)} is not a tool set; use one of {', '.join(TOOL_SETS)} or a "
                f"comma-separated list of {', '.join(TOOLS)}"
            )
        return cls(tuple(name for name in TOOLS if name in items), render)

    @property
    def label(self) -> str:
        """The set's name when it has one, else the comma-separated list (results record it)."""
        for name, members in TOOL_SETS.items():
            if members == self.names:
                return name
        return ",".join(self.names)

    @property
    def tools(self) -> tuple[Tool, ...]:
        """The tools offered, in order (render_view with this set's Table 3 row and views)."""
        return tuple(self.tool(name) for name in self.names)

    def tool(self, name: ToolName) -> Tool:
        """A registered tool by name; ``render_view`` is this set's variant of it (the only
        tool with settings of its own)."""
        return self.render if name == RENDER_VIEW.name else TOOLS[name]

    @property
    def text_tools(self) -> tuple[ToolName, ...]:
        return tuple(tool.name for tool in self.tools if not tool.draws_image)

    @property
    def draws_images(self) -> bool:
        return any(tool.draws_image for tool in self.tools)

    def openai_schemas(self, num_cameras: int) -> list[dict[str, Any]]:
        """The ``tools`` of a Chat Completions request (and of the text protocol's prompt)."""
        return [openai_schema(tool, num_cameras) for tool in self.tools]

    def parameters(self, name: ToolName, num_cameras: int | None) -> dict[str, Any]:
        """A tool's argument schema (``num_cameras`` ``None``: any scene, as MCP serves)."""
        return json_parameters(self.tool(name), num_cameras)

    def description(self, name: ToolName) -> str:
        return self.tool(name).description

    def docstring(self, name: ToolName) -> str:
        """A Google-style docstring (TRL builds a tool from a method's signature and this)."""
        return docstring(self.tool(name))

    def prompt_lines(self) -> list[str]:
        """The system prompt's lines for the tools that have one (render_view has its own
        paragraph, :meth:`ToolSpec.sentences`)."""
        return [tool.prompt_line for tool in self.tools if tool.prompt_line is not None]

    def validate(self, name: str, raw: object, num_cameras: int) -> ToolCallArgs | ToolError:
        """Check a call (its name and its arguments: a JSON string or an object)."""
        if self.names == (RENDER_VIEW.name,):  # the paper's set: its messages exactly
            return validate_arguments(raw, num_cameras, name, self.render)
        tools = ", ".join(self.names)
        too_long = oversized(raw, f"the tools are {tools}")
        if too_long is not None:
            return too_long
        if not name:
            return ToolError(
                'Error: the tool call could not be read; write <tool_call>{"name": "<tool>", '
                f'"arguments": {{...}}}}</tool_call> with one of the tools: {tools}.'
            )
        if name not in self.names:
            return ToolError(f"Error: unknown tool {echo(name)}; the tools are {tools}.")
        tool = self.tool(name)
        arguments = read_arguments(raw, tool.allowed(num_cameras))
        if isinstance(arguments, ToolError):
            return arguments
        checked: ToolCallArgs | ToolError = check_call(tool, arguments, num_cameras)
        return checked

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
        session: ToolSession | None = None,
    ) -> ToolOutput:
        """Run a validated call on ``scene`` (any registered tool's: the baselines inject
        views and poses of tools the set may not offer). An image tool's caption is ``Render
        n: …`` (``render_number`` = n; the K-th ends with the instruction to answer when
        ``budget`` = K is given); ``locate`` adds its point to ``points``; ``run_python``
        runs in ``session``'s kernel.

        Raises:
            InvalidInputError: the geometry has no answer (a pixel showing background, a box
                over too few points, an unknown place): the caller shows it to the model.
        """
        code = _CellHost(self, scene, session) if session is not None else None
        context = ToolContext(scene, points, render_number, size, render_options, budget, code)
        return self._tool_for(args).execute(args, context)

    def call(
        self,
        name: str,
        raw: object,
        session: ToolSession,
        *,
        num_cameras: int,
        scene: Scene | Callable[[], Scene],
    ) -> CallOutcome:
        """The one path of a model's call, for the agent loop, RL and MCP alike: refused when
        its budget is spent, else validated, else executed (``scene``, or the function that
        loads it, is used only by a call that passes its checks: a lazy reconstruction waits
        for the first valid one), and counted. Never raises for the model's mistakes or for
        geometry that has no answer: each is the outcome's ``text``."""
        budget = session.budget
        refused = budget.refusal(name) if budget is not None else None
        if refused is not None:
            return CallOutcome(name, "refused", refused)
        checked = self.validate(name, raw, num_cameras)
        if isinstance(checked, ToolError):
            return CallOutcome(name, "invalid", checked.message)
        loaded = scene if isinstance(scene, Scene) else scene()
        number = session.images + 1
        started = time.perf_counter()
        try:
            output = self.execute(
                loaded, checked, session.points, render_number=number, size=session.size,
                render_options=session.render_options,
                budget=budget.max_renders if budget is not None else None, session=session,
            )  # fmt: skip
        except InvalidInputError as exc:
            # The geometry has no answer there (background, an unknown point): the model's.
            return CallOutcome(name, "failed", f"Error: {exc}", failure=exc)
        seconds = time.perf_counter() - started
        if budget is not None:
            budget.spend(name)
        if output.image is None:
            return CallOutcome(name, "ok", output.text, output, seconds=seconds)
        session.images += 1
        return CallOutcome(name, "ok", output.text, output, number, seconds)

    def _tool_for(self, args: ToolCallArgs) -> Tool:
        for tool in (self.render, *TOOLS.values()):
            if isinstance(args, tool.args_type):
                return tool
        raise TypeError(f"no tool takes {type(args).__name__} arguments")


THINK3D_TOOLS = ToolSet()
"""The paper's tool set: render_view alone."""


class _CellHost:
    """One ``run_python`` cell's host: the session's kernel; the cell's tool calls answered
    by the tool set (the same validation and execution as a call, on the episode's scene and
    named points, no budget spent), its ``show`` images spending K."""

    def __init__(self, toolset: ToolSet, scene: Scene, session: ToolSession) -> None:
        self._tools = ToolSet(KERNEL_TOOLS, toolset.render)
        self._scene = scene
        self._session = session
        self.shown: list[tuple[np.ndarray, str]] = []

    def run_cell(self, code: str) -> CellResult:
        kernel = self._session.kernel_for(self._scene)
        return kernel.run(code, self._call, self._show)

    def _call(self, name: str, arguments: dict[str, Any]) -> dict[str, Any]:
        checked = self._tools.validate(name, arguments, self._scene.num_cameras)
        if isinstance(checked, ToolError):
            raise InvalidInputError(checked.message)
        session = self._session
        output = self._tools.execute(
            self._scene, checked, session.points, render_number=session.images + 1,
            size=session.size, render_options=session.render_options,
        )  # fmt: skip
        result = dict(output.data) if output.data is not None else {}
        if isinstance(output.args, RenderArgs):
            result = {"view": output.args.to_json()}
        if output.image is not None:
            result["image"] = output.image
        return result

    def _show(self, image: np.ndarray, caption: str) -> str | None:
        session, budget = self._session, self._session.budget
        if budget is not None:
            refused = budget.image_refusal()
            if refused is not None:
                return refused
            budget.renders += 1  # a shown image spends K as a render does
        session.images += 1
        text = f"Render {session.images}: shown by run_python" + (f": {caption}" if caption else "")
        final = budget.max_renders if budget is not None else None
        self.shown.append((image, with_final_turn(text, session.images, final)))
        return None
