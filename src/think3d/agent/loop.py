"""The Think3D loop: observe → manipulate → reflect, with the paper's baseline policies.

One :class:`Think3DAgent` serves the CLI, benchmark evaluation and RL. Per question it sends
the images and the question; while the render budget K lasts, the model may call
``render_view`` (executed in order; calls beyond the budget are refused with an observation)
or answer. After the K-th render the model is told to answer and gets no tools. Invalid calls
become error observations and do not use the budget; a hard cap on model turns ends any loop.
Model backend failures end the episode with status ``model_error``, a scene that cannot be
reconstructed or rendered with ``error``; what was done is kept either way.
"""

from __future__ import annotations

import json
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np

from think3d.agent.episode import Episode, ModelStep, ObservationStep, Step, Task, UserStep
from think3d.agent.prompts import render_prompt
from think3d.agent.protocols import ProtocolName, build_messages, read_tool_calls, system_prompt
from think3d.agent.scene_source import SceneSource
from think3d.agent.tools import (
    RENDER_SIZE,
    RENDER_VIEW,
    CameraPoseArgs,
    PointBook,
    RenderArgs,
    ToolOutput,
    ToolSpec,
)
from think3d.agent.toolset import (
    DEFAULT_MAX_TOOL_CALLS,
    CallOutcome,
    ToolBudget,
    ToolCallArgs,
    ToolName,
    ToolSession,
    ToolSet,
)
from think3d.answers import read_answer
from think3d.errors import InvalidInputError, ModelError, Think3DError
from think3d.geometry import ViewMode
from think3d.images import ImageInput, decode_image, encode_image
from think3d.limits import MAX_RENDER_SIDE, echo
from think3d.models.base import ImagePart, Model, ModelReply, ToolCall
from think3d.recon.base import Reconstructor
from think3d.render import RenderOptions
from think3d.sandbox import SANDBOXES, KernelLimits, SandboxName
from think3d.scene import Scene

__all__ = ["POLICIES", "Policy", "PolicyName", "Think3DAgent"]

PolicyName = Literal[
    "think3d",
    "no-tools",
    "self-refine",
    "self-review",
    "fixed",
    "random",
    "random-uniform",
    "geometry",
]
POLICIES: tuple[PolicyName, ...] = get_args(PolicyName)

RANDOM_CANDIDATES: tuple[tuple[ViewMode, float, float], ...] = tuple(
    ("global", float(azimuth), 30.0) for azimuth in (-135, -90, -45, 0, 45, 90, 135, 180)
)
"""The eight candidate views of the paper's ``random`` baseline, as (mode, azimuth,
elevation). The earlier supplement draws random views "from eight candidate angles" without
listing them; these eight (global views every 45° of azimuth, from 30° above) are our
reading, stated here so that a run says what it drew from."""


@dataclass(frozen=True)
class Policy:
    """How the loop explores.

    Args:
        name: ``think3d`` (the model chooses views with the tool), ``no-tools`` (answer
            directly), ``self-refine`` (the paper's Self-Refine baseline, after Madaan et al.
            and the earlier supplement: an answer, then feedback and refinement turns with
            their own prompts, ``refine_rounds`` turns in all; 3: answer, feedback, refined
            answer), ``self-review`` (ours: ``refine_rounds`` turns, each after the first a
            review that ends in an answer), ``fixed`` (render ``fixed_views`` without asking),
            ``random`` (the supplement's: ``random_views`` views drawn from
            :data:`RANDOM_CANDIDATES` at a random anchor camera), ``random-uniform`` (ours:
            camera, mode and both angles drawn uniformly over their ranges), ``geometry``
            (ours: no model; answers BLINK Multi-view's "did the camera move left or right"
            from ``camera_pose`` of camera 2 seen from camera 1, isolating the
            reconstruction's share of a score). The random draws are seeded by ``seed`` and
            the task id.
    """

    name: PolicyName = "think3d"
    fixed_views: tuple[RenderArgs, ...] = (
        RenderArgs(camera=1, mode="global", azimuth=-45.0, elevation=30.0),
        RenderArgs(camera=1, mode="global", azimuth=45.0, elevation=30.0),
    )
    random_views: int = 2
    refine_rounds: int = 3
    seed: int = 0

    def __post_init__(self) -> None:
        if self.name not in POLICIES:
            raise InvalidInputError(
                f"policy: {self.name!r} is unknown; use one of {', '.join(POLICIES)}"
            )


@dataclass
class Think3DAgent:
    """The agent loop.

    Args:
        model: any :class:`~think3d.models.base.Model`.
        protocol: ``"native"`` function calling or the ``"text"`` ``<tool_call>`` protocol.
        max_renders: the render budget K (paper: 3).
        max_turns: hard cap on model turns (default ``2 K + 2``).
        max_images: image limit of the model, or ``None`` (see ``protocols``).
        render_size: long side of renders in pixels (the same default as RL).
        policy: exploration policy.
        tool: the render tool: one of its Table 3 rows (``RENDER_VIEW.ablated("table3-row3")``)
            and its view preset (``RENDER_VIEW.with_view_preset("paper")``).
        tools: the tools offered (:data:`~think3d.agent.toolset.TOOL_NAMES`): render_view
            alone is the paper's (``ToolSet.parse("spatial").names`` adds the spatial tools).
        max_tool_calls: the text tools' budget (camera_pose, locate, measure, and each
            run_python cell), besides K.
        code_sandbox: where run_python's kernel runs: ``"bubblewrap"`` (the sandbox) or
            ``"none"`` (a plain subprocess, for code you trust; it warns).
        cell_timeout: wall-clock seconds per run_python cell (past it the kernel restarts).
        render_options: how points are drawn.
        reconstructor: what :meth:`scene_for` reconstructs a task's images with (``None``: the
            caller gives every scene, or the policy never renders).
    """

    model: Model
    protocol: ProtocolName = "native"
    max_renders: int = 3
    max_turns: int | None = None
    max_images: int | None = None
    render_size: int = RENDER_SIZE
    policy: Policy = field(default_factory=Policy)
    render_options: RenderOptions | None = None
    tool: ToolSpec = RENDER_VIEW
    reconstructor: Reconstructor | None = None
    tools: tuple[ToolName, ...] = ("render_view",)
    max_tool_calls: int = DEFAULT_MAX_TOOL_CALLS
    code_sandbox: SandboxName = "bubblewrap"
    cell_timeout: float = 30.0

    def __post_init__(self) -> None:
        if self.protocol not in ("native", "text"):
            raise InvalidInputError(f"protocol: {self.protocol!r}; use 'native' or 'text'")
        # Bounds that no experiment needs to pass and that keep a typo (K = 3000) from
        # running for hours: the paper uses K ≤ 3.
        for name, value, low, high in (
            ("max_renders", self.max_renders, 0, 64),
            ("max_turns", 1 if self.max_turns is None else self.max_turns, 1, 256),
            ("render_size", self.render_size, 16, MAX_RENDER_SIDE),
            ("max_tool_calls", self.max_tool_calls, 0, 64),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise InvalidInputError(
                    f"{name}: must be an integer {low} to {high}, got {echo(value)}"
                )
        ToolSet(self.tools, self.tool)  # an unknown tool name fails here, not mid-run
        if self.code_sandbox not in SANDBOXES:
            raise InvalidInputError(
                f"code_sandbox: {echo(self.code_sandbox)}; use one of {', '.join(SANDBOXES)}"
            )
        timeout = self.cell_timeout
        if (
            isinstance(timeout, bool)
            or not isinstance(timeout, int | float)
            or not (0 < timeout <= 600)
        ):
            raise InvalidInputError(f"cell_timeout: must be 0 to 600 seconds, got {echo(timeout)}")

    @property
    def toolset(self) -> ToolSet:
        """The tools offered, with the render tool's settings."""
        return ToolSet(self.tools, self.tool)

    @property
    def uses_tools(self) -> bool:
        """The model is offered tools: the think3d policy with a budget for one of them."""
        if self.policy.name != "think3d":
            return False
        images = self.max_renders > 0 and self.toolset.draws_images
        return images or (self.max_tool_calls > 0 and bool(self.toolset.text_tools))

    @property
    def _injected_views(self) -> int:
        """Views the policy renders itself before the first model turn (the baselines)."""
        injected = {
            "fixed": len(self.policy.fixed_views),
            "random": self.policy.random_views,
            "random-uniform": self.policy.random_views,
        }
        return injected.get(self.policy.name, 0)

    @property
    def needs_scene(self) -> bool:
        """An episode may render: the model has the tool, or the policy injects views."""
        return self.uses_tools or self._injected_views > 0 or self.policy.name == "geometry"

    def scene_for(self, images: Sequence[ImageInput]) -> SceneSource:
        """The scene of a task over ``images``: reconstructed on the first render, through the
        cache, with :attr:`reconstructor`; none at all when the policy never renders."""
        if not self.needs_scene:
            return SceneSource.none()
        if self.reconstructor is None:
            raise InvalidInputError(
                f"policy {self.policy.name!r} renders views, but the agent has no "
                "reconstructor: build it with a backend (build_agent) or pass a SceneSource"
            )
        return SceneSource.lazy(images, self.reconstructor)

    def run(
        self, task: Task, scene: SceneSource, on_step: Callable[[Step], None] | None = None
    ) -> Episode:
        """Run one episode; never raises for model mistakes or model backend failures.
        ``on_step`` is called with each step as it is added (a viewer showing it live)."""
        episode = Episode(
            task=task,
            system_prompt=self._system_prompt(task),
            policy=self.policy.name,
            protocol=self.protocol,
            model_id=self.model.model_id,
            on_step=on_step,
            settings={
                **self.model.settings(),
                "max_renders": self.max_renders,
                "max_turns": self._turn_cap(),
                "max_images": self.max_images,
                "render_size": self.render_size,
                "view_preset": self.tool.view_preset,
                "ablation": self.tool.ablation,
                "tools": self.toolset.label,
                "max_tool_calls": self.max_tool_calls,
                # Which sandbox ran the model's code (only where code can run).
                **(
                    {"code_sandbox": self.code_sandbox, "cell_timeout": self.cell_timeout}
                    if "run_python" in self.tools
                    else {}
                ),
            },
        )
        started = time.perf_counter()
        try:
            self._check_image_limit(task)
            # Baselines inject their views before the first model turn, so the model sees them
            # as the tool-using policy sees its own renders (then answers without tools).
            if self.policy.name in ("fixed", "random", "random-uniform"):
                self._inject_views(episode, scene)
            if self.policy.name == "geometry":
                self._geometry(episode, scene)
            elif self.policy.name in ("self-refine", "self-review"):
                self._self_refine(episode)
            else:
                self._explore(episode, scene)
        except ModelError as exc:  # retries exhausted or a 4xx: the episode ends, kept as is
            episode.status = "model_error"
            episode.error = str(exc)
        except Think3DError as exc:  # the scene could not be made or rendered: kept as is too
            episode.status = "error"
            episode.error = str(exc)
        episode.add_seconds("total", time.perf_counter() - started)
        if episode.status not in ("model_error", "error"):
            # The one reading of the answer: evaluation scores this same result.
            episode.answer = read_answer(
                episode.final_text, task.options or task.letters, task.benchmark
            )
            if episode.answer.choice is not None:
                episode.status = "answered"
            elif episode.status == "running":
                episode.status = "unparsed"
        return episode

    def _check_image_limit(self, task: Task) -> None:
        """Refuse a ``max_images`` that the inputs alone reach while the policy renders (or
        exceed): no request could hold a render, so every one would break the limit."""
        if self.max_images is None:
            return
        inputs = len(task.images)
        model_renders = self.uses_tools and self.max_renders > 0 and self.toolset.draws_images
        renders = model_renders or self._injected_views > 0
        if inputs > self.max_images or (renders and inputs >= self.max_images):
            need = inputs + 1 if renders else inputs
            raise InvalidInputError(
                f"--max-images {self.max_images} leaves no room for "
                + ("a render" if renders else "the input images")
                + f": this task has {inputs} input images; use --max-images {need} or more "
                "(the server's image limit must allow it too), or leave it unset"
            )

    def _turn_cap(self) -> int:
        # 2K + 2: every render may cost one invalid call before it, plus the answer turn and
        # one spare; invalid calls do not use the budget, so without a cap a model that keeps
        # writing bad calls would never stop.
        calls = self.max_renders + (self.max_tool_calls if self.toolset.text_tools else 0)
        return self.max_turns if self.max_turns is not None else 2 * calls + 2

    def _system_prompt(self, task: Task) -> str:
        return system_prompt(
            self.toolset if self.uses_tools else None,
            len(task.images),
            self.max_renders,
            text_protocol=self.protocol == "text",
            video_frames=task.video_frames,
            max_tool_calls=self.max_tool_calls,
        )

    def _ask(self, episode: Episode, tools: bool) -> ModelStep:
        messages = build_messages(episode, self.protocol, self.max_images)
        schemas = (
            self.toolset.openai_schemas(len(episode.task.images))
            if tools and self.protocol == "native"
            else None
        )
        started = time.perf_counter()
        reply = self.model.generate(messages, schemas)
        episode.add_seconds("model", time.perf_counter() - started)
        calls = read_tool_calls(reply, self.protocol, len(episode.steps)) if tools else ()
        step = ModelStep(reply=reply, tool_calls=calls)
        episode.add(step)
        return step

    def _explore(self, episode: Episode, scene: SceneSource) -> None:
        # One rule with RL (rl.environment): the K-th image's caption says to answer now, the
        # tools stay available, and a call beyond its budget is refused. After one refused
        # round (RL's last tool iteration) the model is asked once more without tools.
        tools = self.uses_tools
        session = ToolSession(
            budget=ToolBudget(self.max_renders, self.max_tool_calls),
            size=self.render_size,
            render_options=self.render_options,
            code_sandbox=self.code_sandbox,
            code_limits=KernelLimits(cell_seconds=self.cell_timeout),
            input_images=self._input_arrays(episode),
        )
        try:
            self._explore_with(episode, scene, session, tools)
        finally:
            session.close()  # the episode's kernel, if a cell started one

    def _input_arrays(self, episode: Episode) -> tuple[np.ndarray, ...]:
        """The input images as arrays, for ``run_python``'s ``scene.cameras[k].image``."""
        if "run_python" not in self.tools:
            return ()
        return tuple(decode_image(image.data, f"image {k}")
                     for k, image in enumerate(episode.task.images, start=1))  # fmt: skip

    def _explore_with(
        self, episode: Episode, scene: SceneSource, session: ToolSession, tools: bool
    ) -> None:
        for _ in range(self._turn_cap()):
            step = self._ask(episode, tools)
            if not step.tool_calls:
                return  # the model answered (or stopped without an answer)
            refused = False
            for call in step.tool_calls:
                outcome = self.toolset.call(
                    call.name,
                    call.payload,
                    session,
                    num_cameras=len(episode.task.images),
                    scene=lambda: self._loaded(episode, scene),
                )
                episode.add(self._observation(episode, outcome, call))
                if outcome.output is not None and outcome.output.shown:
                    self._add_shown(episode, outcome.output, session)
                refused = refused or outcome.status == "refused"
            if refused:
                break
        else:
            episode.status = "turn_limit"  # only invalid calls until the cap
        episode.add(UserStep(render_prompt("answer_now")))
        self._ask(episode, tools=False)

    def _loaded(self, episode: Episode, scene: SceneSource) -> Scene:
        """The episode's scene, reconstructed on first use (its time and info recorded)."""
        loaded = scene.get()
        if loaded.reconstructed_now:
            episode.reconstruction = loaded.info
            episode.add_seconds("reconstruction", loaded.seconds)
        return loaded.scene

    def _observation(
        self, episode: Episode, outcome: CallOutcome, call: ToolCall
    ) -> ObservationStep:
        """A model's call as the step the model reads next."""
        if outcome.status == "refused":
            return ObservationStep(call=call, text=outcome.text, error="budget exhausted")
        if outcome.failure is not None and self.toolset.tool(outcome.name).fails_on_bad_scene:
            raise outcome.failure  # a validated view that cannot be rendered: the scene's fault
        if outcome.output is None:
            return ObservationStep(call=call, text=outcome.text, error=outcome.text)
        return self._step(episode, outcome.output, outcome.seconds, outcome.render_number, call)

    def _add_shown(self, episode: Episode, output: ToolOutput, session: ToolSession) -> None:
        """A cell's shown images, each as a step of its own after the cell's (its caption,
        then the image, as the model reads an injected view), numbered as renders."""
        first = session.images - len(output.shown) + 1
        for number, (image, caption) in enumerate(output.shown, start=first):
            started = time.perf_counter()
            part = ImagePart(encode_image(image, "jpeg"))
            encoded = time.perf_counter() - started
            episode.add_seconds("encode", encoded)
            episode.add(
                ObservationStep(
                    call=None, text=caption, image=part, render_number=number,
                    seconds={"encode": encoded}, shown_by=output.tool,
                )
            )  # fmt: skip

    def _run_tool(
        self,
        episode: Episode,
        scene: SceneSource,
        args: ToolCallArgs,
        number: int,
        call: ToolCall | None,
    ) -> ObservationStep:
        """A call the policy makes itself, already valid (an injected view, ``call`` =
        ``None``, or the geometry policy's pose); ``number`` is the render number an image
        would get."""
        loaded = self._loaded(episode, scene)
        started = time.perf_counter()
        output = self.toolset.execute(
            loaded, args, PointBook(), render_number=number, size=self.render_size,
            render_options=self.render_options,
            budget=self.max_renders if call is not None else None,
        )  # fmt: skip
        return self._step(episode, output, time.perf_counter() - started, number, call)

    def _step(
        self,
        episode: Episode,
        output: ToolOutput,
        seconds: float,
        number: int | None,
        call: ToolCall | None,
    ) -> ObservationStep:
        """An executed call's observation, its time added to the episode's."""
        if output.image is None:
            episode.add_seconds("geometry", seconds)
            return ObservationStep(
                call=call, text=output.text, data=output.data, seconds={"geometry": seconds}
            )
        started = time.perf_counter()
        # JPEG: 5x faster to encode than PNG and a third of its bytes in every later request.
        image = ImagePart(encode_image(output.image, "jpeg"))
        encoded = time.perf_counter() - started
        # Timed apart from encoding: the report's efficiency table shows both.
        episode.add_seconds("render", seconds)
        episode.add_seconds("encode", encoded)
        return ObservationStep(
            call=call,
            text=output.text,
            args=output.args if isinstance(output.args, RenderArgs) else None,
            image=image,
            render_number=number,
            data=output.data,
            seconds={"render": seconds, "encode": encoded},
        )

    def _inject_views(self, episode: Episode, scene: SceneSource) -> None:
        views = self.policy.fixed_views
        # Seeded by the task, not by the order of evaluation: the same question gets the same
        # random views in every run and at every concurrency.
        rng = random.Random(f"{self.policy.seed}:{episode.task.id}")
        if self.policy.name == "random":
            views = tuple(
                RenderArgs(camera=rng.randint(1, len(episode.task.images)), mode=mode,
                           azimuth=azimuth, elevation=elevation)
                for mode, azimuth, elevation in rng.sample(
                    RANDOM_CANDIDATES, min(self.policy.random_views, len(RANDOM_CANDIDATES))
                )
            )  # fmt: skip
        if self.policy.name == "random-uniform":
            views = tuple(
                RenderArgs(
                    camera=rng.randint(1, len(episode.task.images)),
                    mode=rng.choice(("global", "ego")),
                    azimuth=float(rng.randint(-180, 180)),
                    elevation=float(rng.randint(-90, 90)),
                )
                for _ in range(self.policy.random_views)
            )
        for number, args in enumerate(views, start=1):
            if args.camera > len(episode.task.images):
                raise InvalidInputError(
                    f"fixed view camera {args.camera}: the task has {len(episode.task.images)}"
                )
            episode.add(self._run_tool(episode, scene, args, number, call=None))
        episode.add(UserStep(render_prompt("injected_views", count=len(views))))

    def _geometry(self, episode: Episode, scene: SceneSource) -> None:
        """BLINK Multi-view's camera motion from the reconstruction alone: where camera 2
        stands in camera 1's frame (``camera_pose``); moving right is a positive ``right``
        (on an exact tie, a turn to the left, as an orbit to the right turns). The policy's
        reasoning and answer are its one reply (no model is asked)."""
        options = {text.strip().lower(): letter for letter, text in episode.task.options.items()}
        if len(episode.task.images) < 2 or not {"left", "right"} <= options.keys():
            text = (
                "The geometry policy answers only whether the camera moved left or right "
                "between two images (BLINK Multi-view); this question is not one."
            )
            episode.add(ModelStep(reply=ModelReply(text=text), tool_calls=()))
            return
        arguments = {"camera": 2, "relative_to": 1}
        call = ToolCall(id="geometry_0", name="camera_pose", arguments=json.dumps(arguments))
        observation = self._run_tool(episode, scene, CameraPoseArgs(**arguments), 1, call)
        episode.add(observation)
        assert observation.data is not None  # camera_pose of two cameras always answers
        right, yaw = observation.data["position"]["right"], observation.data["yaw"]
        moved = "right" if right > 0 or (right == 0 and yaw < 0) else "left"
        text = f"{observation.text} The camera moved {moved}. <answer>{options[moved]}</answer>"
        episode.add(ModelStep(reply=ModelReply(text=text), tool_calls=()))

    def _self_refine(self, episode: Episode) -> None:
        self._ask(episode, tools=False)
        if self.policy.name == "self-review":
            for _ in range(self.policy.refine_rounds - 1):
                episode.add(UserStep(render_prompt("review")))
                self._ask(episode, tools=False)
            return
        # Self-Refine: feedback on the last answer, then a refinement that uses it; the
        # feedback turn gives no answer, so the episode ends on a refinement.
        for _ in range((self.policy.refine_rounds - 1) // 2):
            episode.add(UserStep(render_prompt("refine_feedback")))
            self._ask(episode, tools=False)
            episode.add(UserStep(render_prompt("refine")))
            self._ask(episode, tools=False)
