"""Wire protocols: how an episode becomes chat messages and how tool calls are read back.

* ``native``: OpenAI function calling. The request carries ``tools``; replies carry
  ``tool_calls``; each result goes back as a ``tool`` message with its caption, and the
  rendered images of one turn follow in one ``user`` message (images only). Images cannot go
  in the tool message itself: OpenAI's API and vLLM's OpenAI server accept only text there
  (vLLM: "tool message content only supports text content", vllm-project/vllm#43203).
* ``text``: the Hermes / Qwen convention of the paper's open models. The tool schema is in
  the system prompt, the model writes ``<tool_call>{"name": …, "arguments": …}</tool_call>``,
  and the results of one turn come back as one ``user`` message: per result
  ``<tool_response>\n``, the image, the caption, ``\n</tool_response>``, results joined by a
  newline. That is, token for token, how Qwen3-VL's chat template renders the ``tool``
  messages of Think3D-RL (TRL puts the environment's ``[image, caption]`` in one tool message
  and the template wraps consecutive tool messages in one user turn), so a trained policy is
  evaluated on the layout it learned on. Use it for RL-trained checkpoints.

The K-th render's caption ends with the instruction to answer, the tool stays offered, and a
call beyond the budget is refused (:func:`~think3d.agent.tool.render_tool_view`): the same rule
as in RL.

Image limit: with ``max_images`` set (the server's limit, e.g. vLLM's
``--limit-mm-per-prompt``), the input images and the newest renders are kept; an older
render's image is left out and its caption says so, telling the model it was removed. A limit
that the inputs alone reach leaves no room for a render: the loop refuses it before the first
turn (one clear error), so a request never holds more than the limit.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

from think3d._json import parse_json
from think3d._tags import tag_bodies
from think3d.agent.episode import Episode, ModelStep, ObservationStep, UserStep
from think3d.agent.toolset import DEFAULT_MAX_TOOL_CALLS, ToolSet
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
    pending: list[ObservationStep] = []  # the observations of one turn, sent together
    for step in episode.steps:
        if isinstance(step, ModelStep):
            messages += _flush(pending, protocol, kept, max_images)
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
            # Native: every call needs its tool message (text only, as the API requires); the
            # images follow together in one user message after the last of them.
            if protocol == "native" and step.call is not None:
                text = _caption(step, kept, max_images)
                messages.append(
                    Message(role="tool", content=(TextPart(text),), tool_call_id=step.call.id)
                )
            pending.append(step)
        elif isinstance(step, UserStep):
            messages += _flush(pending, protocol, kept, max_images, trailing=step.text)
            pending = []
    messages += _flush(pending, protocol, kept, max_images)
    return messages


def system_prompt(
    tools: ToolSet | None,
    num_images: int,
    max_renders: int,
    *,
    text_protocol: bool = False,
    video_frames: bool = False,
    max_tool_calls: int = DEFAULT_MAX_TOOL_CALLS,
) -> str:
    """The system prompt: the images (``video_frames``: frames of one video, in order), the
    tools (render_view's own sentences, true for its variant and views, then one line per
    spatial tool; ``None``: no tools) and, for the text protocol, their schemas in Hermes form."""
    from think3d.agent.prompts import render_prompt

    render = tools.render if tools is not None and "render_view" in tools.names else None
    return render_prompt(
        "system",
        num_images=num_images,
        video_frames=video_frames,
        render_tool=render is not None,
        tool_lines=render.sentences() if render is not None else [],
        geometry_lines=tools.prompt_lines() if tools is not None else [],
        max_renders=max_renders,
        max_tool_calls=max_tool_calls,
        text_tools=tools is not None and bool(tools.text_tools),
        # Another tool that draws (the map) shares K with the renders: the prompt says so.
        map_tool=tools is not None
        and any(tool.draws_image and tool.name != "render_view" for tool in tools.tools),
        text_protocol=tools is not None and text_protocol,
        # The same schemas the native protocol sends, one per line as Qwen's template writes
        # them (``tool | tojson``, hence ensure_ascii=False), so the text protocol's system
        # prompt is the one RL renders from the same schemas.
        tool_schema=""
        if tools is None
        else "\n".join(
            json.dumps(schema, ensure_ascii=False) for schema in tools.openai_schemas(num_images)
        ),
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


def _caption(step: ObservationStep, kept: set[int], max_images: int | None) -> str:
    """An observation's text; a render whose image is left out says so."""
    if step.image is None or step.render_number in kept:
        return step.text
    return (
        f"{step.text}\n(The image of render {step.render_number} was removed from this "
        f"conversation: a request holds at most {max_images} images, and the newest renders "
        "are kept.)"
    )


def _flush(
    pending: list[ObservationStep],
    protocol: ProtocolName,
    kept: set[int],
    max_images: int | None,
    trailing: str | None = None,
) -> list[Message]:
    """The user message that follows one turn's observations (and an instruction).

    Text protocol: each tool result as Qwen3-VL's template renders a ``tool`` message holding
    ``[image, caption]``. Native: the tool messages hold the captions; this message holds the
    images alone. Injected views (no call) are a caption, then the image, in both.
    """
    parts: list[TextPart | ImagePart] = []
    responses = 0
    for step in pending:
        image = step.image if step.image is not None and step.render_number in kept else None
        if step.call is None:  # a view the policy injected before the first turn
            parts.append(TextPart(step.text))
            if image is not None:
                parts.append(image)
        elif protocol == "native":
            if image is not None:
                parts.append(image)
        else:
            parts.append(TextPart("\n<tool_response>\n" if responses else "<tool_response>\n"))
            responses += 1
            if image is not None:
                parts.append(image)
            parts.append(TextPart(_caption(step, kept, max_images) + "\n</tool_response>"))
    if trailing:
        after_text = bool(parts) and isinstance(parts[-1], TextPart)
        parts.append(TextPart(("\n" if after_text else "") + trailing))
    return [Message(role="user", content=_merge_texts(parts))] if parts else []


def _merge_texts(parts: list[TextPart | ImagePart]) -> tuple[TextPart | ImagePart, ...]:
    """Adjacent text parts joined into one: the text between two images is one part, as a
    chat template renders it (servers differ in how they join separate parts)."""
    merged: list[TextPart | ImagePart] = []
    for part in parts:
        if isinstance(part, TextPart) and merged and isinstance(merged[-1], TextPart):
            merged[-1] = TextPart(merged[-1].text + part.text)
        else:
            merged.append(part)
    return tuple(merged)


def _renders_to_keep(episode: Episode, max_images: int | None) -> set[int]:
    numbers = [step.render_number for step in episode.renders if step.render_number is not None]
    if max_images is None:
        return set(numbers)
    room = max_images - len(episode.task.images)  # >= 1 while rendering (the loop checks)
    return set(numbers[-room:]) if room > 0 else set()
