"""An episode: the task and a list of typed steps. Both the next request and the saved
trajectory are built from it, and each image is stored once."""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from PIL import Image

from think3d._io import atomic_write_bytes, atomic_write_json
from think3d.agent.tools import RenderArgs
from think3d.answers import ParsedChoice, offered_letters
from think3d.errors import InvalidInputError
from think3d.images import ImageInput, encode_image, load_images
from think3d.limits import plain_text
from think3d.models.base import ImagePart, ModelReply, ToolCall, Usage

__all__ = [
    "TASK_IMAGE_SIDE",
    "TRAJECTORY_FORMAT",
    "Episode",
    "EpisodeStatus",
    "ModelStep",
    "ObservationStep",
    "Step",
    "Task",
    "UserStep",
    "encode_task_images",
]

EpisodeStatus = Literal["answered", "unparsed", "model_error", "error", "turn_limit", "running"]

TRAJECTORY_FORMAT = "think3d-trajectory-v1"
"""The ``format`` of a saved ``trajectory.json`` (read back by ``agent.trajectory``)."""

TASK_IMAGE_SIDE = 1024
"""Long side of the input images a model is sent (larger ones are downscaled): requests stay
small, and reconstruction still uses the full-resolution originals."""


@dataclass(frozen=True, eq=False)
class Task:
    """A question about a set of images.

    Args:
        question: the question text (options may be inline or in ``options``).
        images: the input images, encoded (JPEG/PNG); image k is camera k.
        options: letter → option text, or empty when the question lists them inline.
        id: a stable identifier (benchmark item id); random when not given.
        options_in_question: the question already lists the options; the prompt then shows
            them only there (``options`` still drive answer parsing).
        benchmark: the benchmark the question comes from (``mindcube``, ``blink``,
            ``vsibench``): its answer is then read the way that benchmark reads answers
            (:func:`~think3d.answers.read_answer`); ``None`` for a free question.
        video_frames: the images are frames of one video, in order (VSI-Bench, ``ask
            --video``): the prompt says so, as VSI-Bench's own prompt does (its appearance-order
            questions depend on it).
    """

    question: str
    images: tuple[ImagePart, ...]
    options: Mapping[str, str] = field(default_factory=dict)
    # 12 hex digits: unique enough for one person's runs, short enough for folder names.
    id: str = field(default_factory=lambda: uuid.uuid4().hex[:12])
    options_in_question: bool = False
    benchmark: str | None = None
    video_frames: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.question, str) or not isinstance(self.id, str):
            raise InvalidInputError("task: question and id must be text")
        if not isinstance(self.images, tuple) or not all(
            isinstance(i, ImagePart) for i in self.images
        ):
            raise InvalidInputError(
                "task: images must be a tuple of ImagePart (use Task.from_images)"
            )
        if not isinstance(self.options, Mapping) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in self.options.items()
        ):
            raise InvalidInputError("task: options must map letters to option texts")
        # Text enters here from every front door (a request, a data set, the command line):
        # lone surrogates become U+FFFD once, so the task can always be written as UTF-8.
        object.__setattr__(self, "question", plain_text(self.question))
        object.__setattr__(self, "id", plain_text(self.id))
        object.__setattr__(
            self, "options", {plain_text(k): plain_text(v) for k, v in self.options.items()}
        )

    @classmethod
    def from_images(
        cls,
        images: Sequence[ImageInput],
        question: str,
        options: Mapping[str, str] | None = None,
        *,
        id: str | None = None,
        options_in_question: bool = False,
        benchmark: str | None = None,
        video_frames: bool = False,
    ) -> Task:
        """A task over input images (paths, PIL images or RGB arrays), each sent to the model
        as a JPEG at most :data:`TASK_IMAGE_SIDE` pixels on its long side."""
        named = {} if id is None else {"id": id}  # else the field's random default
        return cls(
            question=question,
            images=encode_task_images(images),
            options=dict(options or {}),
            options_in_question=options_in_question,
            benchmark=benchmark,
            video_frames=video_frames,
            **named,
        )

    @property
    def letters(self) -> tuple[str, ...]:
        """The letters the task offers (:func:`~think3d.answers.offered_letters`)."""
        return offered_letters(self.options)


def encode_task_images(images: Sequence[ImageInput]) -> tuple[ImagePart, ...]:
    """Input images as the JPEG parts of a :class:`Task` (RGB, downscaled with LANCZOS to at
    most :data:`TASK_IMAGE_SIDE` on the long side; quality 92, so that small text stays legible)."""
    parts = []
    for image in load_images(images):
        if max(image.shape[:2]) > TASK_IMAGE_SIDE:
            pil = Image.fromarray(image)
            pil.thumbnail((TASK_IMAGE_SIDE, TASK_IMAGE_SIDE), Image.Resampling.LANCZOS)
            image = np.asarray(pil)
        parts.append(ImagePart(encode_image(image, "jpeg", quality=92)))
    return tuple(parts)


@dataclass(frozen=True, eq=False)
class ModelStep:
    """One assistant reply and the tool calls read from it (native or parsed from text)."""

    reply: ModelReply
    tool_calls: tuple[ToolCall, ...]


@dataclass(frozen=True, eq=False)
class ObservationStep:
    """What the model was shown after a tool call (or unasked, for injected views).

    ``error`` is set for invalid and refused calls (no image); ``render_number`` counts
    successful images (renders and maps) from 1; ``data`` is a spatial tool's JSON object
    (:mod:`think3d.agent.toolset`), ``None`` for ``render_view``; ``shown_by`` names the tool
    whose cell showed the image of a step without a call of its own (``run_python``).
    """

    call: ToolCall | None
    text: str
    args: RenderArgs | None = None
    image: ImagePart | None = None
    render_number: int | None = None
    error: str | None = None
    seconds: Mapping[str, float] = field(default_factory=dict)
    data: Mapping[str, Any] | None = None
    shown_by: str | None = None

    @property
    def tool(self) -> str:
        """The tool called (an injected view is a ``render_view``; an image a ``run_python``
        cell showed, its ``shown_by``)."""
        if self.call is None:
            return self.shown_by or "render_view"
        return self.call.name


@dataclass(frozen=True, eq=False)
class UserStep:
    """An instruction the loop adds (answer now, critique, ...)."""

    text: str


Step = ModelStep | ObservationStep | UserStep


@dataclass(eq=False)
class Episode:
    """A whole run of the loop on one task."""

    task: Task
    system_prompt: str
    policy: str
    protocol: str
    model_id: str
    settings: dict[str, Any]
    steps: list[Step] = field(default_factory=list)
    status: EpisodeStatus = "running"
    answer: ParsedChoice | None = None
    error: str | None = None
    seconds: dict[str, float] = field(default_factory=dict)
    reconstruction: dict[str, Any] = field(default_factory=dict)
    on_step: Callable[[Step], None] | None = field(default=None, repr=False)

    def add(self, step: Step) -> None:
        """Append ``step`` and tell :attr:`on_step` (a viewer showing the episode live)."""
        self.steps.append(step)
        if self.on_step is not None:
            self.on_step(step)

    @property
    def renders(self) -> list[ObservationStep]:
        return [s for s in self.steps if isinstance(s, ObservationStep) and s.image is not None]

    @property
    def usage(self) -> Usage:
        total = Usage()
        for step in self.steps:
            if isinstance(step, ModelStep):
                total = total + step.reply.usage
        return total

    @property
    def final_text(self) -> str:
        """The last reply's text: where the answer is read (earlier turns may hold drafts)."""
        replies = [s for s in self.steps if isinstance(s, ModelStep)]
        return replies[-1].reply.text if replies else ""

    def add_seconds(self, name: str, seconds: float) -> None:
        self.seconds[name] = self.seconds.get(name, 0.0) + seconds

    def save(self, folder: str | os.PathLike[str]) -> Path:
        """Write ``trajectory.json`` and the images it references into ``folder``."""
        folder = Path(folder)
        (folder / "images").mkdir(parents=True, exist_ok=True)
        # By object identity: the protocol sends the same ImagePart in every request, and an
        # image is written once however often it was shown.
        names: dict[int, str] = {}

        def image_ref(image: ImagePart, stem: str) -> str:
            if id(image) not in names:
                suffix = ".png" if image.media_type == "image/png" else ".jpg"
                names[id(image)] = f"images/{stem}{suffix}"
                atomic_write_bytes(folder / names[id(image)], image.data)
            return names[id(image)]

        document = {
            "format": TRAJECTORY_FORMAT,
            "task": {
                "id": self.task.id,
                "question": self.task.question,
                "options": dict(self.task.options),
                "options_in_question": self.task.options_in_question,
                "benchmark": self.task.benchmark,
                "video_frames": self.task.video_frames,
                "images": [
                    image_ref(image, f"input_{k}")
                    for k, image in enumerate(self.task.images, start=1)
                ],
            },
            "policy": self.policy,
            "protocol": self.protocol,
            "model": {"id": self.model_id, "settings": self.settings},
            "system_prompt": self.system_prompt,
            "steps": [_step_json(step, image_ref) for step in self.steps],
            "status": self.status,
            "answer": None
            if self.answer is None
            else {
                "choice": self.answer.choice,
                "method": self.answer.method,
                "strict": self.answer.strict,
            },
            "error": self.error,
            "seconds": self.seconds,
            "usage": self.usage.to_json(),
            "reconstruction": self.reconstruction,
            "renders": len(self.renders),
        }
        # The JSON last, after its images: a reader never sees a reference to a missing file.
        path = folder / "trajectory.json"
        atomic_write_json(path, document)
        return path


def _step_json(step: Step, image_ref) -> dict[str, Any]:
    if isinstance(step, ModelStep):
        return {
            "type": "model",
            "text": step.reply.text,
            "tool_calls": [_call_json(call) for call in step.tool_calls],
            "usage": step.reply.usage.to_json(),
            "latency_s": step.reply.latency_s,
            "attempts": step.reply.attempts,
            "finish_reason": step.reply.finish_reason,
        }
    if isinstance(step, ObservationStep):
        number = step.render_number
        return {
            "type": "observation",
            "call": None if step.call is None else _call_json(step.call),
            "text": step.text,
            "valid": step.error is None,
            "error": step.error,
            "arguments": None if step.args is None else step.args.to_json(),
            "result": None if step.data is None else dict(step.data),
            "render_number": number,
            "image": None if step.image is None else image_ref(step.image, f"render_{number}"),
            "seconds": dict(step.seconds),
            # Only where set: the trajectories of every other step stay as they were.
            **({"shown_by": step.shown_by} if step.shown_by is not None else {}),
        }
    return {"type": "user", "text": step.text}


def _call_json(call: ToolCall) -> dict[str, Any]:
    return {"id": call.id, "name": call.name, "arguments": call.arguments}
