"""The one reader of saved trajectories: ``load_trajectory(folder) -> Trajectory``.

``Episode.save`` writes ``trajectory.json`` and its images; ``think3d show``, the viewer and
anything else that looks at an episode afterwards read it back through :func:`load_trajectory`,
which checks the format once. A trajectory may come from elsewhere (a shared run), so the
reader trusts nothing: an image reference is kept only when it names a regular file inside the
trajectory's own folder (no absolute paths, no ``..``, no links out), and a field of the wrong
type reads as absent, so that a damaged document still shows what it has.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from think3d._checks import is_number
from think3d._io import inside
from think3d._json import read_json
from think3d.agent.episode import TRAJECTORY_FORMAT
from think3d.agent.tools import RenderArgs
from think3d.answers import PARSE_METHODS, ParsedChoice, ParseMethod
from think3d.errors import InvalidInputError
from think3d.models.base import Usage

__all__ = [
    "Trajectory",
    "TrajectoryImage",
    "TrajectoryStep",
    "load_trajectory",
]


_IMAGE_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}


@dataclass(frozen=True)
class TrajectoryImage:
    """An image a trajectory references: ``reference`` as written; ``path`` the file when it
    is a regular image file (PNG or JPEG by name) inside the trajectory's folder, else
    ``None`` (never to be opened); ``media_type`` from the reference's name (a link inside
    the folder may resolve to a file named otherwise)."""

    reference: str
    path: Path | None
    media_type: str | None = None


@dataclass(frozen=True)
class TrajectoryStep:
    """One saved step: ``kind`` is ``model`` (a reply and its tool calls), ``observation``
    (a tool result or an injected view) or ``user`` (an instruction of the loop). An
    observation names its ``tool``; a spatial tool's JSON object is its ``result``."""

    kind: Literal["model", "observation", "user"]
    text: str
    tool_calls: tuple[Mapping[str, Any], ...] = ()
    usage: Usage = field(default_factory=Usage)
    latency_s: float | None = None
    valid: bool = True
    from_call: bool = True
    arguments: RenderArgs | None = None
    render_number: int | None = None
    image: TrajectoryImage | None = None
    tool: str = "render_view"
    result: Mapping[str, Any] | None = None


@dataclass(frozen=True)
class Trajectory:
    """A saved episode (see ``Episode.save`` for what each field holds)."""

    folder: Path
    task_id: str
    question: str
    options: Mapping[str, str]
    images: tuple[TrajectoryImage, ...]
    steps: tuple[TrajectoryStep, ...]
    policy: str = ""
    protocol: str = ""
    model_id: str = ""
    status: str = ""
    answer: ParsedChoice | None = None
    error: str | None = None
    seconds: Mapping[str, float] = field(default_factory=dict)
    usage: Usage = field(default_factory=Usage)
    reconstruction: Mapping[str, Any] = field(default_factory=dict)

    @property
    def renders(self) -> list[TrajectoryStep]:
        """The observations that carry a render_view view, in order."""
        return [s for s in self.steps if s.kind == "observation" and s.arguments is not None]

    @property
    def tool_results(self) -> list[TrajectoryStep]:
        """The spatial tools' successful results (each with its JSON object), in order."""
        return [s for s in self.steps if s.kind == "observation" and s.result is not None]


def load_trajectory(path: str | os.PathLike[str]) -> Trajectory:
    """Read a trajectory folder (or its ``trajectory.json``).

    Raises:
        InvalidInputError: not a readable think3d trajectory, or one without a task.
    """
    path = Path(path)
    file = path / "trajectory.json" if path.is_dir() else path
    folder = file.parent
    document = read_json(file, "trajectory")
    if document.get("format") != TRAJECTORY_FORMAT:
        raise InvalidInputError(f"{file}: not a think3d trajectory")
    task = document.get("task")
    if not isinstance(task, dict):
        raise InvalidInputError(f"{file}: the trajectory has no task (question and images)")
    model = _mapping(document.get("model"))
    return Trajectory(
        folder=folder,
        task_id=_text(task.get("id")),
        question=_text(task.get("question")),
        options={str(k): _text(v) for k, v in _mapping(task.get("options")).items()},
        images=tuple(_image(folder, reference) for reference in _list(task.get("images"))),
        steps=tuple(_step(folder, _mapping(step)) for step in _list(document.get("steps"))),
        policy=_text(document.get("policy")),
        protocol=_text(document.get("protocol")),
        model_id=_text(model.get("id")),
        status=_text(document.get("status")),
        answer=_answer(document.get("answer")),
        error=_text(document["error"]) if document.get("error") else None,
        seconds={
            str(k): float(v) for k, v in _mapping(document.get("seconds")).items() if is_number(v)
        },
        usage=_usage(document.get("usage")),
        reconstruction=_mapping(document.get("reconstruction")),
    )


def _step(folder: Path, step: Mapping[str, Any]) -> TrajectoryStep:
    kind = step.get("type")
    if kind == "model":
        latency = step.get("latency_s")
        return TrajectoryStep(
            "model",
            _text(step.get("text")),
            tool_calls=tuple(_mapping(call) for call in _list(step.get("tool_calls"))),
            usage=_usage(step.get("usage")),
            latency_s=float(latency) if is_number(latency) else None,
        )
    if kind == "observation":
        image = step.get("image")
        number = step.get("render_number")
        counted = isinstance(number, int) and not isinstance(number, bool)
        call = _mapping(step.get("call"))
        result = step.get("result")
        return TrajectoryStep(
            "observation",
            _text(step.get("text")),
            valid=step.get("valid") is True,
            from_call=bool(step.get("call")),
            arguments=RenderArgs.from_json(step.get("arguments")),
            render_number=number if counted else None,
            image=None if not image else _image(folder, image),
            tool=_text(call.get("name")) if call else _text(step.get("shown_by") or "render_view"),
            result=result if isinstance(result, dict) and step.get("valid") is True else None,
        )
    return TrajectoryStep("user", _text(step.get("text")))


def _image(folder: Path, reference: object) -> TrajectoryImage:
    text = _text(reference)
    if not isinstance(reference, str):
        return TrajectoryImage(text, None)
    media_type = _IMAGE_TYPES.get(Path(reference).suffix.lower())
    if media_type is None:
        return TrajectoryImage(text, None)
    try:
        path = inside(folder, reference)
    except InvalidInputError:  # absolute, "..", or a link out of the folder: never opened
        return TrajectoryImage(text, None)
    # inside() resolves links, so a link that points out of the folder was refused above.
    if not path.is_file():
        return TrajectoryImage(text, None)
    return TrajectoryImage(text, path, media_type)


def _answer(value: object) -> ParsedChoice | None:
    answer = _mapping(value)
    choice = answer.get("choice")
    if not isinstance(choice, str):
        return None
    methods: dict[str, ParseMethod] = {method: method for method in PARSE_METHODS}
    return ParsedChoice(choice, methods.get(str(answer.get("method")), "none"))


def _usage(value: object) -> Usage:
    try:
        return Usage.from_json(value)
    except InvalidInputError:
        return Usage()


def _text(value: object) -> str:
    # A damaged document still shows what it has: a number where text belongs reads as text.
    return value if isinstance(value, str) else "" if value is None else str(value)


def _mapping(value: object) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


def _list(value: object) -> list[Any]:
    return value if isinstance(value, list) else []
