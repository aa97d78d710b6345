"""The Think3D-RL environment for TRL's ``environment_factory``: one instance per rollout.

Its public methods are the agent's tools (TRL turns public methods into tools): ``render_view``
and, with a spatial tool set, ``camera_pose``, ``locate``, ``measure`` and ``top_down_map``.
Validation, error messages, captions, budgets and execution are the evaluation's own
(:class:`~think3d.agent.toolset.ToolSet`, :class:`~think3d.agent.toolset.ToolBudget`), never
copied. Heavy state (loaded scenes) is shared through a per-process cache; episode state (the
budgets, the named points, the log) is set by ``reset(**row)``.
"""

from __future__ import annotations

import functools
import types
from collections.abc import Callable
from typing import Any

from PIL import Image

from think3d.agent.tool import RENDER_SIZE, RenderArgs, ToolError
from think3d.agent.toolset import (
    DEFAULT_MAX_TOOL_CALLS,
    THINK3D_TOOLS,
    PointBook,
    ToolBudget,
    ToolOutput,
    ToolSet,
)
from think3d.errors import InvalidInputError
from think3d.images import decode_image, encode_image
from think3d.limits import bounded
from think3d.scene import Scene, load_scene

__all__ = ["Think3DEnv", "ToolEnvironment", "environment_class"]


# Per process, shared by every rollout: 8 rollouts of one prompt load its scene once. 64
# scenes of 1M points are ~1 GB, bounded whatever the data set's size.
@functools.lru_cache(maxsize=64)
def _scene(path: str) -> Scene:
    return load_scene(path)


Observation = list[dict[str, Any]] | str


class ToolEnvironment:
    """One rollout over a cached scene; :func:`environment_class` adds the tool methods of a
    tool set (:class:`Think3DEnv` is the paper's: ``render_view`` alone).

    Args:
        max_renders: the render budget K, as in evaluation.
        render_size: long side of each render (its image tokens count towards TRL's
            ``max_completion_length``).
        tools: the tool set (its render tool: Table 3 row and views), as in evaluation.
        max_tool_calls: the text tools' budget, as in evaluation.

    ``log`` holds one entry per call: the tool, the arguments (bounded), ``valid``, and the
    error, or the render number (and ``view`` for render_view), or a spatial tool's JSON
    ``result``.
    """

    def __init__(
        self,
        max_renders: int = 3,
        render_size: int = RENDER_SIZE,
        tools: ToolSet = THINK3D_TOOLS,
        max_tool_calls: int = DEFAULT_MAX_TOOL_CALLS,
    ) -> None:
        self._tools = tools
        self._render_size = render_size
        self._scene_path: str | None = None
        self._budget = ToolBudget(max_renders, max_tool_calls)
        self._points = PointBook()
        self.log: list[dict[str, Any]] = []

    @property
    def renders(self) -> int:
        return self._budget.renders

    def reset(self, **row: Any) -> str | None:
        """Start an episode on the row's scene (``row["scene"]``: a scene ``.npz`` path)."""
        self._scene_path = str(row["scene"])
        self._budget = ToolBudget(self._budget.max_renders, self._budget.max_tool_calls)
        self._points = PointBook()
        self.log = []
        return None

    def _call(self, name: str, given: dict[str, Any]) -> Observation:
        # The log repeats what the model sent only as bounded text (a 1 MB mode string,
        # a 400-digit camera): it lives as long as the rollout.
        entry: dict[str, Any] = {
            "tool": name,
            "arguments": {key: _bounded(value) for key, value in given.items()},
        }
        self.log.append(entry)
        output = self._run(name, given)
        if isinstance(output, str):  # refused, invalid, or the geometry has no answer
            entry.update(valid=False, error=output)
            return output
        self._budget.spend(name)
        entry["valid"] = True
        if output.data is not None:
            entry["result"] = output.data
        if output.image is None:
            return output.text
        entry["render"] = self._budget.renders
        if isinstance(output.args, RenderArgs):
            entry["view"] = output.args.to_json()
        # The JPEG evaluation sends (agent.loop), decoded: the policy learns on the pixels it
        # is evaluated on.
        image = decode_image(encode_image(output.image, "jpeg"))
        return [
            {"type": "image", "image": Image.fromarray(image)},
            {"type": "text", "text": output.text},
        ]

    def _run(self, name: str, given: dict[str, Any]) -> ToolOutput | str:
        """The call's output, or the observation that refuses or corrects it."""
        refused = self._budget.refusal(name)
        if refused is not None:
            return refused
        scene = self._loaded()
        checked = self._tools.validate(name, given, scene.num_cameras)
        if isinstance(checked, ToolError):
            return checked.message
        try:
            return self._tools.execute(
                scene,
                checked,
                self._points,
                render_number=self._budget.renders + 1,
                size=self._render_size,
                budget=self._budget.max_renders,
            )
        except InvalidInputError as exc:
            return f"Error: {exc}"

    def _loaded(self) -> Scene:
        if self._scene_path is None:
            raise RuntimeError("Think3DEnv.reset(scene=...) must be called before a tool call")
        return _scene(self._scene_path)


def _bounded(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return [bounded(item) for item in value[:8]]
    return bounded(value)


# The tools as methods: TRL calls them by name with the model's arguments. Their signatures
# are what TRL would build a schema from; use_tool_schemas gives it the evaluation's instead.
def _render_view(
    self: ToolEnvironment, camera: int, mode: str, azimuth: float, elevation: float
) -> Observation:
    given = {"camera": camera, "mode": mode, "azimuth": azimuth, "elevation": elevation}
    return self._call("render_view", given)


def _camera_pose(self: ToolEnvironment, camera: int, relative_to: int = 1) -> Observation:
    return self._call("camera_pose", {"camera": camera, "relative_to": relative_to})


def _locate(
    self: ToolEnvironment,
    camera: int,
    x: float | None = None,
    y: float | None = None,
    box: list[float] | None = None,
    label: str | None = None,
) -> Observation:
    given = {"camera": camera, "x": x, "y": y, "box": box, "label": label}
    return self._call("locate", {key: value for key, value in given.items() if value is not None})


def _measure(self: ToolEnvironment, a: str, b: str, facing: str | None = None) -> Observation:
    given = {"a": a, "b": b, "facing": facing}
    return self._call("measure", {key: value for key, value in given.items() if value is not None})


def _top_down_map(self: ToolEnvironment) -> Observation:
    return self._call("top_down_map", {})


_METHODS: dict[str, Callable[..., Observation]] = {
    "render_view": _render_view,
    "camera_pose": _camera_pose,
    "locate": _locate,
    "measure": _measure,
    "top_down_map": _top_down_map,
}


def environment_class(
    tools: ToolSet, max_tool_calls: int = DEFAULT_MAX_TOOL_CALLS
) -> type[ToolEnvironment]:
    """An environment class whose public tool methods are exactly the tools of ``tools``,
    each with its description as docstring (what TRL shows the model), over the evaluation's
    tools with the run's views."""

    # A class per tool set, not an argument: TRL instantiates the factory without arguments
    # and finds the tools among the class's public functions.
    def __init__(
        self: ToolEnvironment, max_renders: int = 3, render_size: int = RENDER_SIZE
    ) -> None:
        ToolEnvironment.__init__(self, max_renders, render_size, tools, max_tool_calls)

    namespace: dict[str, Any] = {"__init__": __init__, "__doc__": ToolEnvironment.__doc__}
    for name in tools.names:
        method = _METHODS[name]
        # A fresh function per class, so that its docstring is this set's own.
        copy = types.FunctionType(
            method.__code__, method.__globals__, name, method.__defaults__, method.__closure__
        )
        copy.__kwdefaults__, copy.__annotations__ = method.__kwdefaults__, method.__annotations__
        copy.__doc__ = tools.docstring(name)
        copy.__qualname__ = f"Think3DEnv.{name}"
        namespace[name] = copy
    cls = type("Think3DEnv", (ToolEnvironment,), namespace)
    cls.__qualname__ = "Think3DEnv"
    return cls


Think3DEnv = environment_class(THINK3D_TOOLS)
"""The paper's environment: ``render_view`` alone, the evaluation's default views."""
