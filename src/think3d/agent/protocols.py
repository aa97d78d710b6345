"""Wire protocols: how an episode becomes chat messages and how tool calls are read back.

* ``native``: OpenAI function calling. The request carries ``tools``; replies carry
  ``tool_calls``; each result goes back as a ``tool`` message (text only, as the API requires)
  followed by a ``user`` message holding the rendered image and its caption.
* ``text``: the Hermes / Qwen convention of the paper's open models. The tool schema is in
  the system prompt, the model writes ``<tool_call>{"name": …, "arguments": …}</tool_call>``,
  and results come back as ``user`` messages wrapped in ``<tool_response>``.

Image limit: with ``max_images`` set, the originals and the newest renders are kept and older
renders are replaced by a one-line note; at least one render is always kept, so the total may
exceed the limit when the originals alone reach it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

from think3d._json import parse_json
from think3d._tags import tag_bodies
from think3d.agent.episode import Episode, ModelStep, ObservationStep, UserStep
from think3d.agent.tool import ToolSpec
from think3d.limits import MAX_TOOL_CALLS
from think3d.models.base import (
    ImagePart,
    Message,
    ModelReply,
    ProtocolName,
    TextPart,
    ToolCall,
)

__all__ = ["ProtocolName", "build_messages", "read_tool_calls", "system_prompt", "task_layout"]


def read_tool_calls(
    reply: ModelReply, protocol: ProtocolName, step_index: int
) -> tuple[ToolCall, ...]:
    """The tool calls of a reply: native ones, or those written in ``<tool_call>`` tags.

    A tag whose content is not JSON with a ``name`` still yields a call (name ``""`` and the
    raw text as arguments), so that validation can tell the model what was wrong.
    """
    if protocol == "native":
        return reply.tool_calls
    calls = []
    for index, body in enumerate(tag_bodies(reply.text, "tool_call")[:MAX_TOOL_CALLS]):
        call_id = f"call_{step_index}_{index}"
        payload, _ = parse_json(body)
        if not isinstance(payload, dict):
            calls.append(ToolCall(id=call_id, name="", arguments=body))
            continue
        arguments = payload.get("arguments", payload.get("parameters", {}))
        name = payload.get("name", "")
        # Parsed once here; the JSON text is only the trajectory's record of it.
        text, decoded = (arguments, None) if isinstance(arguments, str) else (None, arguments)
        calls.append(
            ToolCall(
                id=call_id,
                name=name if isinstance(name, str) else "",
                arguments=text if text is not None else json.dumps(decoded),
                decoded=decoded,
            )
        )
    return tuple(calls)


def build_messages(
    episode: Episode, protocol: ProtocolName, max_images: int | None = None
) -> list[Message]:
    """The full message list for the next request of ``episode``."""
    kept = _renders_to_keep(episode, max_images)
    task = episode.task
    user_parts: list[TextPart | ImagePart] = [
        TextPart(part) if isinstance(part, str) else task.images[part]
        for part in task_layout(
            task.question, task.options, len(task.images), task.options_in_question
        )
    ]
    messages = [
        Message.text("system", episode.system_prompt),
        Message(role="user", content=tuple(user_parts)),
    ]
    pending: list[ObservationStep] = []  # native: images follow the tool messages
    for step in episode.steps:
        if isinstance(step, ModelStep):
            messages += _flush(pending, protocol, kept)
            pending = []
            if protocol == "native":
                # An empty content part next to tool calls is refused by some servers (Gemini's
                # OpenAI endpoint); a reply that is only calls is sent without content.
                messages.append(
                    Message(
                        role="assistant",
                        content=(TextPart(step.reply.text),) if step.reply.text else (),
                        tool_calls=step.tool_calls,
                    )
                )
            else:  # the text protocol replays what the model wrote, <tool_call> tags included
                messages.append(Message.text("assistant", step.reply.text))
        elif isinstance(step, ObservationStep):
            # Native: every call needs its tool message (text only, as the API requires), and
            # the images follow together in one user message after the last of them.
            if protocol == "native" and step.call is not None:
                messages.append(
                    Message(role="tool", content=(TextPart(step.text),), tool_call_id=step.call.id)
                )
            pending.append(step)
        elif isinstance(step, UserStep):
            messages += _flush(pending, protocol, kept, trailing=step.text)
            pending = []
    messages += _flush(pending, protocol, kept)
    return messages


def system_prompt(
    tool: ToolSpec | None, num_images: int, max_renders: int, *, text_protocol: bool = False
) -> str:
    """The system prompt: the images, the tool (its own sentences, true for its variant and
    views; ``None``: no tool) and, for the text protocol, its schema in Hermes form."""
    from think3d.agent.prompts import render_prompt

    return render_prompt(
        "system",
        num_images=num_images,
        tools=tool is not None,
        tool_lines=tool.sentences() if tool is not None else [],
        max_renders=max_renders,
        text_protocol=tool is not None and text_protocol,
        # The same schema the native protocol sends, so both protocols describe one tool.
        tool_schema=json.dumps(tool.openai_schema(num_images)) if tool is not None else "",
    )


def task_layout(
    question: str,
    options: Mapping[str, str],
    num_images: int,
    options_in_question: bool = False,
) -> list[str | int]:
    """The first user message, in order: texts, and 0-based indices where input images go.

    The question (with its options, listed once) comes first, then each image after its label
    ``Image k (camera k):``. Evaluation fills the indices with the encoded images and RL with
    TRL's image placeholders, so a trained policy is evaluated on the inputs it learned on.
    """
    from think3d.agent.prompts import render_prompt

    text = render_prompt(
        "task", question=question, options=dict(options), options_in_question=options_in_question
    )
    layout: list[str | int] = [text]
    for index in range(num_images):
        layout += [f"Image {index + 1} (camera {index + 1}):", index]
    return layout


def _flush(
    pending: list[ObservationStep],
    protocol: ProtocolName,
    kept: set[int],
    trailing: str | None = None,
) -> list[Message]:
    """One user message with the observations' captions and images (and an instruction)."""
    parts: list[TextPart | ImagePart] = []
    for step in pending:
        if protocol == "native" and step.call is not None and step.image is None:
            continue  # an error: the tool message already said it
        text = step.text
        if protocol == "text" and step.call is not None:
            text = f"<tool_response>\n{text}\n</tool_response>"
        if step.image is not None and step.render_number not in kept:
            parts.append(TextPart(f"{text} (image omitted: image limit)"))
            continue
        parts.append(TextPart(text))
        if step.image is not None:
            parts.append(step.image)
    if trailing:
        parts.append(TextPart(trailing))
    return [Message(role="user", content=tuple(parts))] if parts else []


def _renders_to_keep(episode: Episode, max_images: int | None) -> set[int]:
    numbers = [step.render_number for step in episode.renders if step.render_number is not None]
    if max_images is None:
        return set(numbers)
    room = max(1, max_images - len(episode.task.images))
    return set(numbers[-room:])
