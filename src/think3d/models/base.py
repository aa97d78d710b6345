"""What the agent loop sees of a model: typed messages in, one typed reply out.

Every backend (OpenAI-compatible HTTP, local transformers) implements
``generate(messages, tools) -> ModelReply``; the loop knows nothing else about it.
"""

from __future__ import annotations

import base64
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

from think3d.errors import InvalidInputError
from think3d.limits import MAX_RECORD_NUMBER

__all__ = [
    "ImagePart",
    "Message",
    "Model",
    "ModelReply",
    "NoModel",
    "ProtocolName",
    "Role",
    "TextPart",
    "ToolCall",
    "Usage",
]

Role = Literal["system", "user", "assistant", "tool"]

ProtocolName = Literal["native", "text"]
"""How tools reach a model: ``native`` function calling, or ``text`` ``<tool_call>`` tags in the
model's own words (the Hermes / Qwen convention of open models' chat templates)."""


@dataclass(frozen=True)
class TextPart:
    text: str


@dataclass(frozen=True, eq=False)
class ImagePart:
    """An encoded image (JPEG or PNG bytes), stored once and referenced by every request."""

    data: bytes
    media_type: str = "image/jpeg"

    def data_url(self) -> str:
        return f"data:{self.media_type};base64,{base64.b64encode(self.data).decode('ascii')}"


@dataclass(frozen=True)
class ToolCall:
    """A tool call as the model wrote it.

    Args:
        id: the call's id (the server's, or ours for calls read from text).
        name: the tool's name (``""`` when it could not be read).
        arguments: the arguments as JSON text, as recorded in trajectories.
        decoded: the arguments already parsed from JSON, when the reader had to parse them
            anyway (the text protocol's ``<tool_call>`` body); validation then uses them
            instead of parsing ``arguments`` a second time.
    """

    id: str
    name: str
    arguments: str
    decoded: Any = field(default=None, compare=False, repr=False)

    @property
    def payload(self) -> Any:
        """What to validate: the decoded arguments, else the raw JSON text."""
        return self.arguments if self.decoded is None else self.decoded


@dataclass(frozen=True)
class Message:
    """One chat message. ``tool_calls`` only on assistant messages, ``tool_call_id`` only on
    tool messages."""

    role: Role
    content: tuple[TextPart | ImagePart, ...] = ()
    tool_calls: tuple[ToolCall, ...] = ()
    tool_call_id: str | None = None

    @classmethod
    def text(cls, role: Role, text: str) -> Message:
        return cls(role=role, content=(TextPart(text),))

    @property
    def plain_text(self) -> str:
        return "".join(part.text for part in self.content if isinstance(part, TextPart))

    @property
    def images(self) -> list[ImagePart]:
        return [part for part in self.content if isinstance(part, ImagePart)]


@dataclass(frozen=True)
class Usage:
    """Tokens of one reply or a sum of them; :meth:`to_json` is the one spelling in every file
    (trajectories, result rows, ``think3d serve`` replies), the OpenAI API's."""

    prompt_tokens: int = 0
    completion_tokens: int = 0

    def to_json(self) -> dict[str, int]:
        return {"prompt_tokens": self.prompt_tokens, "completion_tokens": self.completion_tokens}

    @classmethod
    def from_json(cls, value: object) -> Usage:
        """Read :meth:`to_json`'s object; ``InvalidInputError`` for anything else. Result files
        written before the spelling was unified (``prompt``/``completion``) still read."""
        if not isinstance(value, dict):
            raise InvalidInputError("usage: expected an object of token counts")
        legacy = "prompt" in value and "prompt_tokens" not in value
        keys = ("prompt", "completion") if legacy else ("prompt_tokens", "completion_tokens")
        counts: list[int] = []
        for key in keys:
            count = value.get(key)
            if (
                isinstance(count, bool)
                or not isinstance(count, int)
                or not 0 <= count <= MAX_RECORD_NUMBER
            ):
                raise InvalidInputError(
                    "usage: expected {'prompt_tokens': int, 'completion_tokens': int}"
                )
            counts.append(count)
        return cls(counts[0], counts[1])

    def __add__(self, other: Usage) -> Usage:
        return Usage(
            self.prompt_tokens + other.prompt_tokens,
            self.completion_tokens + other.completion_tokens,
        )

    @property
    def total_tokens(self) -> int:
        return self.prompt_tokens + self.completion_tokens


@dataclass(frozen=True)
class ModelReply:
    """One assistant turn: its text, native tool calls, token usage and latency."""

    text: str
    tool_calls: tuple[ToolCall, ...] = ()
    usage: Usage = field(default_factory=Usage)
    latency_s: float = 0.0
    finish_reason: str | None = None
    attempts: int = 1


@dataclass(frozen=True)
class NoModel:
    """The model of a policy that asks none (``--policy geometry`` answers from the
    reconstruction): it records who answered and refuses to be asked."""

    model_id: str = "none"

    def settings(self) -> dict[str, Any]:
        return {}

    def generate(
        self, messages: Sequence[Message], tools: Sequence[dict[str, Any]] | None
    ) -> ModelReply:
        raise InvalidInputError("this agent has no model (its policy answers without one)")


@runtime_checkable
class Model(Protocol):
    """A chat model."""

    @property
    def model_id(self) -> str:
        """What produced the replies (model name, and server where one is used)."""
        ...

    def settings(self) -> dict[str, Any]:
        """Generation settings worth recording in trajectories (never secrets)."""
        ...

    def generate(
        self, messages: Sequence[Message], tools: Sequence[dict[str, Any]] | None
    ) -> ModelReply:
        """One assistant reply; ``tools`` are OpenAI function schemas or ``None``."""
        ...
