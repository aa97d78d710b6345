"""The Think3D agent: the render_view tool, the loop, prompts, protocols and trajectories."""

from think3d.agent.build import AgentSettings, ask_question, build_agent, build_tool
from think3d.agent.episode import Episode, ModelStep, ObservationStep, Task, UserStep
from think3d.agent.loop import POLICIES, Policy, Think3DAgent
from think3d.agent.scene_source import SceneSource
from think3d.agent.tools import RENDER_VIEW, RenderArgs, ToolError, caption, validate_arguments

__all__ = [
    "POLICIES",
    "RENDER_VIEW",
    "AgentSettings",
    "Episode",
    "ModelStep",
    "ObservationStep",
    "Policy",
    "RenderArgs",
    "SceneSource",
    "Task",
    "Think3DAgent",
    "ToolError",
    "UserStep",
    "ask_question",
    "build_agent",
    "build_tool",
    "caption",
    "validate_arguments",
]
