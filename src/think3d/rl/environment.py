"""The Think3D-RL environment for TRL's ``environment_factory``: one instance per rollout.

Its public methods are the agent's tools (TRL turns public methods into tools): ``render_view``
and, with a spatial tool set, ``camera_pose``, ``locate``, ``measure`` and ``top_down_map``,
each generated from the tool's typed signature
(:meth:`~think3d.agent.tools.base.Tool.signature`). Every call takes the evaluation's one path
(:meth:`~think3d.agent.toolset.ToolSet.call`: budgets, validation, error texts, captions and
execution), never a copy. Heavy state (loaded scenes) is shared through a per-process
cache; episode state (the budgets, the named points, the log) is set by ``reset(**row)``.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Any

from PIL import Image

from think3d.agent.tools import RENDER_SIZE, PointBook, RenderArgs, Tool
from think3d.agent.toolset import (
    DEFAULT_MAX_TOOL_CALLS,
    THINK3D_TOOLS,
    ToolBudget,
    ToolSession,
    ToolSet,
)
from think3d.images import decode_image, encode_image
from think3d.limits import bounded
from think3d.sandbox import SandboxName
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
        code_sandbox: where run_python's kernel runs (one per rollout, ended by the next
            ``reset``; eight parallel rollouts are eight kernels).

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
        code_sandbox: SandboxName = "bubblewrap",
    ) -> None:
        self._tools = tools
        self._scene_path: str | None = None
        self._session = ToolSession(
            budget=ToolBudget(max_renders, max_tool_calls),
            size=render_size,
            code_sandbox=code_sandbox,
        )
        self.log: list[dict[str, Any]] = []

    @property
    def _budget(self) -> ToolBudget:
        assert self._session.budget is not None  # every rollout has one
        return self._session.budget

    @property
    def _points(self) -> PointBook:
        return self._session.points

    @property
    def renders(self) -> int:
        return self._budget.renders

    def reset(self, **row: Any) -> str | None:
        """Start an episode on the row's scene (``row["scene"]``: a scene ``.npz`` path); the
        previous episode's run_python kernel, if any, ends."""
        self._scene_path = str(row["scene"])
        self._session.close()
        budget = ToolBudget(self._budget.max_renders, self._budget.max_tool_calls)
        sandbox = self._session.code_sandbox
        self._session = ToolSession(budget=budget, size=self._session.size, code_sandbox=sandbox)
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
        scene = self._loaded()  # one lookup in the process's cache after the first call
        outcome = self._tools.call(
            name, given, self._session, num_cameras=scene.num_cameras, scene=scene
        )
        output = outcome.output
        if output is None:  # refused, invalid, or the geometry has no answer
            entry.update(valid=False, error=outcome.text)
            return outcome.text
        entry["valid"] = True
        if output.data is not None:
            entry["result"] = output.data
        if output.shown:  # a run_python cell's images, each with its caption, then its text
            entry["shown"] = len(output.shown)
            parts: list[dict[str, Any]] = []
            for image, caption in output.shown:
                parts += [_image_part(image), {"type": "text", "text": caption}]
            return [*parts, {"type": "text", "text": output.text}]
        if output.image is None:
            return output.text
        entry["render"] = self._budget.renders
        if isinstance(output.args, RenderArgs):
            entry["view"] = output.args.to_json()
        return [_image_part(output.image), {"type": "text", "text": output.text}]

    def _loaded(self) -> Scene:
        if self._scene_path is None:
            raise RuntimeError("Think3DEnv.reset(scene=...) must be called before a tool call")
        return _scene(self._scene_path)


def _image_part(image: Any) -> dict[str, Any]:
    # The JPEG evaluation sends (agent.loop), decoded: the policy learns on the pixels it is
    # evaluated on.
    return {"type": "image", "image": Image.fromarray(decode_image(encode_image(image, "jpeg")))}


def _bounded(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return [bounded(item) for item in value[:8]]
    return bounded(value)


def _present(given: dict[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in given.items() if value is not None}


def tool_method(tool: Tool, qualname: str) -> Callable[..., Observation]:
    """``tool`` as an environment method with its typed signature (what TRL reads: its
    ``__signature__`` and annotations), whose keywords are the call's arguments; one left at
    ``None`` is left out of the call, as the model left it out."""
    parameters = tool.signature()
    signature = inspect.Signature(
        [
            inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD),
            *(
                inspect.Parameter(
                    p.name,
                    inspect.Parameter.POSITIONAL_OR_KEYWORD,
                    default=inspect.Parameter.empty if p.required else p.default,
                    annotation=p.annotation,
                )
                for p in parameters
            ),
        ],
        return_annotation=Observation,
    )

    def method(self: ToolEnvironment, *args: Any, **kwargs: Any) -> Observation:
        try:
            bound = signature.bind(self, *args, **kwargs)
        except TypeError as exc:  # a keyword the tool has not, a required one left out
            raise TypeError(f"{qualname}() {exc}") from None
        bound.apply_defaults()
        given = {key: value for key, value in bound.arguments.items() if key != "self"}
        return self._call(tool.name, _present(given))

    method.__signature__ = signature  # type: ignore[attr-defined]
    method.__annotations__ = {
        **{p.name: p.annotation for p in parameters},
        "return": Observation,
    }
    method.__name__, method.__qualname__ = tool.name, qualname
    return method


def environment_class(
    tools: ToolSet,
    max_tool_calls: int = DEFAULT_MAX_TOOL_CALLS,
    code_sandbox: SandboxName = "bubblewrap",
) -> type[ToolEnvironment]:
    """An environment class whose public tool methods are exactly the tools of ``tools``,
    each with its description as docstring (what TRL shows the model), over the evaluation's
    tools with the run's views."""

    # A class per tool set, not an argument: TRL instantiates the factory without arguments
    # and finds the tools among the class's public functions.
    def __init__(
        self: ToolEnvironment, max_renders: int = 3, render_size: int = RENDER_SIZE
    ) -> None:
        ToolEnvironment.__init__(
            self, max_renders, render_size, tools, max_tool_calls, code_sandbox
        )

    namespace: dict[str, Any] = {"__init__": __init__, "__doc__": ToolEnvironment.__doc__}
    for tool in tools.tools:
        method = tool_method(tool, f"Think3DEnv.{tool.name}")
        method.__doc__ = tools.docstring(tool.name)
        namespace[tool.name] = method
    cls = type("Think3DEnv", (ToolEnvironment,), namespace)
    cls.__qualname__ = "Think3DEnv"
    return cls


Think3DEnv = environment_class(THINK3D_TOOLS)
"""The paper's environment: ``render_view`` alone, the evaluation's default views."""
