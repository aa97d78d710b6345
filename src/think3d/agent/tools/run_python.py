"""``run_python``: the model's code, one cell at a time, in the episode's sandboxed kernel
(:mod:`think3d.sandbox`), where NumPy, the scene's arrays and the other tools as functions
are at hand. Variables persist between the cells of an episode.

A cell counts once against the text tools' budget (``--max-tool-calls``), whatever it calls;
only its ``show(image)`` calls cost renders (K). The observation is the text the cell printed
and its last expression's value (together at most 4,000 characters, a cut said), the
traceback of the cell's own code for an error, and its shown images after it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from think3d.agent.tools.base import Parameter, ToolContext, ToolError, ToolOutput
from think3d.errors import InvalidInputError
from think3d.limits import echo
from think3d.sandbox import KernelError

__all__ = ["MAX_CODE_CHARS", "RUN_PYTHON", "RunPythonArgs", "RunPythonTool", "cell_text"]

MAX_CODE_CHARS = 8_000
"""Characters of one cell (a cell is a few lines; its tool call's JSON stays under the
argument limit)."""


@dataclass(frozen=True)
class RunPythonArgs:
    code: str


@dataclass(frozen=True)
class RunPythonTool:
    name: str = "run_python"
    draws_image = False  # a cell is a text call; its show() images spend K themselves
    nulls_are_values = False
    fails_on_bad_scene = False
    args_type = RunPythonArgs
    description = (
        "Run Python code in a persistent kernel (variables and imports stay between calls, "
        "as in a notebook), sandboxed, with NumPy as np and the 3D reconstruction as plain "
        "arrays: scene.points (N x 3, camera 1's OpenCV frame: x right, y down, z forward), "
        "scene.colors (N x 3 uint8), scene.cameras[k] for input image k (K, R, t, center, "
        "width, height, image) and scene.gravity_up. The other tools are functions with the "
        "same arguments, returning their JSON object as a dict (images as H x W x 3 uint8 "
        "arrays under 'image'): camera_pose, locate, measure, top_down_map, render_view. "
        "show(image, caption) returns an image to you (it counts as a render). You get what "
        "the code prints and the value of its last line."
    )
    prompt_line = (
        "run_python(code): run Python in a persistent sandboxed kernel with np, scene (points, "
        "colors, cameras[k] with K, R, t, image) and the tools as functions returning dicts; "
        "print results, show(image) to see one (it counts as a render)."
    )

    def signature(self) -> tuple[Parameter, ...]:
        return (
            Parameter(
                "code",
                "string",
                f"Python code (at most {MAX_CODE_CHARS:,} characters); its printed text and "
                "the value of its last line come back.",
                schema={"maxLength": MAX_CODE_CHARS},
            ),
        )

    def allowed(self, num_cameras: int) -> str:
        return "call run_python with code (Python text)"

    def validate(self, arguments: dict[str, Any], num_cameras: int) -> RunPythonArgs | ToolError:
        code = arguments["code"]
        if not isinstance(code, str) or not code.strip():
            return ToolError(
                f"Error: code must be non-empty Python text, got {echo(code)}; "
                f"{self.allowed(num_cameras)}."
            )
        if len(code) > MAX_CODE_CHARS:
            return ToolError(
                f"Error: the code is {len(code):,} characters long (at most "
                f"{MAX_CODE_CHARS:,}); split it into cells: variables persist."
            )
        return RunPythonArgs(code)

    def execute(self, args: RunPythonArgs, context: ToolContext) -> ToolOutput:
        host = context.code
        if host is None:
            raise RuntimeError("run_python runs in a tool session (ToolSet.call)")
        try:
            result = host.run_cell(args.code)
        except KernelError as exc:  # the sandbox did not start: the model is told, as for a
            raise InvalidInputError(str(exc)) from None  # geometry without an answer
        return ToolOutput(
            self.name,
            cell_text(result.output, result.value, result.error, result.cut, result.restarted),
            args,
            data={
                "output": result.output,
                "value": result.value,
                "error": result.error,
                "cut": result.cut,
                "restarted": result.restarted,
                "shown": len(host.shown),
            },
            shown=tuple(host.shown),
        )


def cell_text(output: str, value: str | None, error: str | None, cut: bool, restarted: bool) -> str:
    """What the model reads of a cell."""
    parts = [output.rstrip("\n")] if output.strip() else []
    if value is not None:
        parts.append(value)
    if cut:
        parts.append("(output cut at 4,000 characters)")
    if error is not None:
        parts.append(error.rstrip("\n"))
    elif restarted:
        parts.append("(the kernel had been restarted: earlier variables and imports are gone)")
    return "\n".join(parts) if parts else "(no output)"


RUN_PYTHON = RunPythonTool()
