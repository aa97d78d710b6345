"""The one builder of the agent every front door runs (``ask``, ``eval``, ``serve``, the viewer)
and of the render tool RL trains with: typed settings in, a ready :class:`Think3DAgent` out.

The front doors only translate their options into :class:`AgentSettings`; what a policy needs
(a model, a reconstructor or not, which tool) is decided here and by the agent itself.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from think3d.agent.episode import Episode, Step, Task
from think3d.agent.loop import Policy, PolicyName, Think3DAgent
from think3d.agent.scene_source import SceneSource
from think3d.agent.tools import RENDER_VIEW, Ablation, ToolSpec, ViewPreset
from think3d.agent.toolset import DEFAULT_MAX_TOOL_CALLS, ToolSet
from think3d.answers import lettered
from think3d.errors import InvalidInputError
from think3d.images import ImageInput, load_inputs
from think3d.limits import MAX_TURN_TOKENS
from think3d.models.base import ProtocolName
from think3d.recon.base import BackendOptions, create_backend
from think3d.sandbox import SandboxName, check_sandbox
from think3d.scene import Scene

__all__ = ["AgentSettings", "ask_question", "build_agent", "build_tool"]


def build_tool(ablation: Ablation | None = None, view_preset: ViewPreset = "ours") -> ToolSpec:
    """The render tool: a Table 3 row (``None``: the full tool) with ``ours`` or ``paper``
    views. Evaluation and RL both take their tool from here."""
    return RENDER_VIEW.ablated(ablation).with_view_preset(view_preset)


@dataclass(frozen=True)
class AgentSettings:
    """How an agent behaves, from whichever front door.

    Args:
        model: a model spec (``openai:gpt-4.1``, ``openai:MODEL@http://host:8000/v1``,
            ``gemini:...``, ``hf:REPO``).
        api_key: the key (else ``OPENAI_API_KEY`` / ``GEMINI_API_KEY``); never printed.
        timeout: seconds per model request (> 0).
        temperature: sampling temperature (≥ 0).
        policy: ``think3d`` or one of the paper's baselines.
        protocol: ``native`` or ``text``; ``None``: the model spec's default (``text`` for
            ``hf:``).
        max_renders: the render budget K.
        max_images: the most images one request may hold (the served model's limit, e.g.
            vLLM's ``--limit-mm-per-prompt``); older renders are then dropped from the
            context and the model is told so (``None``: no limit; see ``agent.protocols``).
        max_tokens: tokens per model turn (the paper's 1,024: ``limits.MAX_TURN_TOKENS``).
        view_preset: ``ours`` or ``paper`` views.
        ablation: a Table 3 row, or ``None`` for the full tool.
        backend: how a task's scene is reconstructed when the policy renders; ``None`` when
            every scene is given (``ask --scene``).
        tools: the tool set: ``think3d`` (render_view alone, the paper's), ``spatial`` (with
            camera_pose, locate, measure and top_down_map), ``code`` (with run_python) or a
            comma-separated list.
        max_tool_calls: the text tools' budget per episode, besides K (a run_python cell
            counts once).
        code_sandbox: where run_python's kernel runs (``bubblewrap``; ``none``: a plain
            subprocess, for code you trust).
        cell_timeout: wall-clock seconds per run_python cell.
    """

    model: str
    api_key: str | None = field(default=None, repr=False)
    timeout: float = 120.0
    temperature: float = 0.0
    policy: PolicyName = "think3d"
    protocol: ProtocolName | None = None
    max_renders: int = 3
    max_images: int | None = None
    max_tokens: int = MAX_TURN_TOKENS
    view_preset: ViewPreset = "ours"
    ablation: Ablation | None = None
    backend: BackendOptions | None = field(default_factory=BackendOptions)
    tools: str = "think3d"
    max_tool_calls: int = DEFAULT_MAX_TOOL_CALLS
    code_sandbox: SandboxName = "bubblewrap"
    cell_timeout: float = 30.0

    def __post_init__(self) -> None:
        if not self.model and self.policy != "geometry":
            raise InvalidInputError(
                "model: a model spec is required, e.g. openai:gpt-4.1 or "
                "openai:Qwen/Qwen3-VL-4B-Instruct@http://localhost:8000/v1"
            )
        for name, value, positive in (
            ("timeout", self.timeout, True),
            ("temperature", self.temperature, False),
        ):
            if not math.isfinite(value) or value < 0 or (positive and value == 0):
                bound = "> 0" if positive else "≥ 0"
                raise InvalidInputError(f"{name}: must be a finite number {bound}, got {value}")
        for name, count in (("max_tokens", self.max_tokens), ("max_images", self.max_images)):
            if count is not None and (isinstance(count, bool) or count < 1):
                raise InvalidInputError(f"{name}: must be ≥ 1, got {count}")
        ToolSet.parse(self.tools)  # an unknown tool fails before any model is built


def build_agent(settings: AgentSettings) -> Think3DAgent:
    """The agent ``settings`` describe. The model's credentials are checked now (a missing key
    fails before any reconstruction); a reconstructor is made only when the policy renders
    (building one is cheap: its network loads on the first reconstruction).
    """
    from think3d.models.base import Model, NoModel
    from think3d.models.spec import create_model, parse_model_spec

    model: Model = NoModel()
    protocol = settings.protocol or "native"
    if settings.policy != "geometry":  # the one policy that asks no model
        spec = parse_model_spec(settings.model)
        model = create_model(
            spec,
            api_key=settings.api_key,
            timeout=settings.timeout,
            temperature=settings.temperature,
            max_tokens=settings.max_tokens,
        )
        protocol = settings.protocol or spec.default_protocol
    agent = Think3DAgent(
        model,
        protocol=protocol,
        max_renders=settings.max_renders,
        max_images=settings.max_images,
        policy=Policy(settings.policy),
        tool=build_tool(settings.ablation, settings.view_preset),
        tools=ToolSet.parse(settings.tools).names,
        max_tool_calls=settings.max_tool_calls,
        code_sandbox=settings.code_sandbox,
        cell_timeout=settings.cell_timeout,
    )
    if "run_python" in agent.tools and agent.uses_tools:
        # Where no sandbox can start, the code tool is refused now, saying why.
        check_sandbox(settings.code_sandbox)
    # A policy that never renders gets no reconstructor: no-tools and self-refine baselines
    # then run without weights or PyTorch installed.
    if agent.needs_scene and settings.backend is not None:
        return replace(agent, reconstructor=create_backend(settings.backend))
    return agent


def ask_question(
    settings: AgentSettings,
    question: str,
    options: Sequence[str] = (),
    *,
    images: Sequence[ImageInput] = (),
    video: str | os.PathLike[str] | None = None,
    frames: int = 7,
    scene: Scene | None = None,
    on_step: Callable[[Step], None] | None = None,
) -> Episode:
    """One question about ``images`` or ``frames`` frames of ``video`` (camera k is image k),
    answered by the agent ``settings`` describe: what ``think3d ask`` runs. The model's
    credentials are checked before any image is read.

    Args:
        options: the answer options, lettered A, B, ... (none: they are in the question).
        scene: a precomputed scene with one camera per image; ``None``: reconstructed on the
            model's first render (through the cache) when the policy renders.
        on_step: called with each step as the episode adds it (the viewer's live panel).
    """
    if not question:
        raise InvalidInputError("question: the question is empty")
    # With a scene given there is nothing to reconstruct: no backend is built, so no weights
    # are needed (Pi3's constructor already looks for its checkpoint).
    agent = build_agent(replace(settings, backend=None) if scene is not None else settings)
    inputs = load_inputs(images, video, frames)
    if scene is not None and scene.num_cameras != len(inputs):
        raise InvalidInputError(
            f"the scene has {scene.num_cameras} cameras but {len(inputs)} images were given; "
            "they must match one to one"
        )
    task = Task.from_images(inputs, question, lettered(options), video_frames=video is not None)
    source = SceneSource.fixed(scene) if scene is not None else agent.scene_for(inputs)
    return agent.run(task, source, on_step=on_step)
