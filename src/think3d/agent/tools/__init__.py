"""The tools a model may call, one object and one module each.

``render_view`` (the paper's, :mod:`~think3d.agent.tools.render_view`), the spatial tools
that compute geometry from the reconstruction (``camera_pose``, ``locate``, ``measure`` and
``top_down_map``) and ``run_python``, the model's code in a sandboxed kernel. Each is a
:class:`~think3d.agent.tools.base.Tool`; :data:`TOOLS` registers
them, and :class:`~think3d.agent.toolset.ToolSet` composes them. Adding a tool is one module
here and one line in :data:`TOOLS` (``docs/architecture.md`` has the recipe).
"""

from think3d.agent.tools.base import (
    RENDER_SIZE,
    Parameter,
    Tool,
    ToolContext,
    ToolError,
    ToolOutput,
    camera_property,
    check_camera,
    coerce_number,
    read_arguments,
    refusal,
)
from think3d.agent.tools.camera_pose import CAMERA_POSE, CameraPoseArgs
from think3d.agent.tools.locate import LOCATE, LocateArgs
from think3d.agent.tools.measure import MEASURE, MeasureArgs
from think3d.agent.tools.points import PointBook
from think3d.agent.tools.render_view import (
    ABLATIONS,
    RENDER_VIEW,
    VIEW_PRESETS,
    Ablation,
    RenderArgs,
    ToolSpec,
    ViewPreset,
    caption,
    render_tool_view,
    tool_view_camera,
    validate_arguments,
)
from think3d.agent.tools.run_python import RUN_PYTHON, RunPythonArgs
from think3d.agent.tools.top_down_map import TOP_DOWN_MAP, MapArgs

__all__ = [
    "ABLATIONS",
    "CAMERA_POSE",
    "LOCATE",
    "MEASURE",
    "RENDER_SIZE",
    "RENDER_VIEW",
    "RUN_PYTHON",
    "TOOLS",
    "TOP_DOWN_MAP",
    "VIEW_PRESETS",
    "Ablation",
    "CameraPoseArgs",
    "LocateArgs",
    "MapArgs",
    "MeasureArgs",
    "Parameter",
    "PointBook",
    "RenderArgs",
    "RunPythonArgs",
    "Tool",
    "ToolContext",
    "ToolError",
    "ToolOutput",
    "ToolSpec",
    "ViewPreset",
    "camera_property",
    "caption",
    "check_camera",
    "coerce_number",
    "read_arguments",
    "refusal",
    "render_tool_view",
    "tool_view_camera",
    "validate_arguments",
]

TOOLS: dict[str, Tool] = {
    tool.name: tool
    for tool in (
        RENDER_VIEW,
        CAMERA_POSE,
        LOCATE,
        MEASURE,
        TOP_DOWN_MAP,
        RUN_PYTHON,
    )
}
"""Every tool by name, in the order a set lists them: the registry. ``render_view`` is the
full tool; a :class:`~think3d.agent.toolset.ToolSet` carries its Table 3 row and views."""
