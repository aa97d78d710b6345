"""OpenAI-compatible Chat Completions: OpenAI, Gemini's OpenAI endpoint, vLLM, SGLang, ...

Built on the official ``openai`` package with its own retries turned off: think3d's single
retry layer (:mod:`think3d.models.retry`) retries HTTP 429, 5xx, connection errors and
timeouts with exponential backoff and jitter, honouring ``Retry-After``. The API key lives
only inside the injected client; it never reaches messages, trajectories or logs.
"""

from __future__ import annotations

import email.utils
import json
import logging
import time
import uuid
from collections.abc import Callable, Sequence
from typing import Any

from think3d.errors import MissingDependencyError, ModelError
from think3d.models.base import Message, ModelReply, TextPart, ToolCall, Usage
from think3d.models.retry import RetryPolicy, retry_delay

__all__ = ["OpenAIChatModel", "to_wire"]

logger = logging.getLogger(__name__)


def to_wire(message: Message) -> dict[str, Any]:
    """A :class:`Message` as a Chat Completions message dict."""
    wire: dict[str, Any] = {"role": message.role}
    if message.role in ("system", "tool") or all(isinstance(p, TextPart) for p in message.content):
        wire["content"] = message.plain_text
    else:
        wire["content"] = [
            {"type": "text", "text": part.text}
            if isinstance(part, TextPart)
            else {"type": "image_url", "image_url": {"url": part.data_url()}}
            for part in message.content
        ]
    if message.tool_calls:
        wire["tool_calls"] = [
            {
                "id": call.id,
                "type": "function",
                "function": {"name": call.name, "arguments": call.arguments},
            }
            for call in message.tool_calls
        ]
        if not message.plain_text:
            wire["content"] = None
    if message.tool_call_id is not None:
        wire["tool_call_id"] = message.tool_call_id
    return wire


class OpenAIChatModel:
    """A chat model behind an OpenAI-compatible endpoint.

    Args:
        client: an ``openai.OpenAI`` client (tests point it at a loopback server); its own
            ``max_retries`` should be 0.
        model: the model name sent in each request.
        temperature, max_tokens: generation settings (``None``: the server's default).
        retry: the retry policy.
        sleep: how to wait between attempts.
    """

    def __init__(
        self,
        client: Any,
        model: str,
        *,
        temperature: float | None = 0.0,
        max_tokens: int | None = 2048,
        retry: RetryPolicy | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.client = client
        self.model = model
        self.temperature = temperature
        self.max_tokens = max_tokens
        self.retry = retry or RetryPolicy()
        self._sleep = sleep

    @property
    def model_id(self) -> str:
        return f"{self.model}@{self.client.base_url}"

    def settings(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "base_url": str(self.client.base_url),
            "temperature": self.temperature,
            "max_tokens": self.max_tokens,
            "timeout_s": _timeout_seconds(self.client.timeout),
            "max_attempts": self.retry.max_attempts,
        }

    def generate(
        self, messages: Sequence[Message], tools: Sequence[dict[str, Any]] | None
    ) -> ModelReply:
        try:
            import openai
        except ImportError as exc:  # pragma: no cover - the client itself needs it
            raise MissingDependencyError("pip install 'think3d[agent]'") from exc
        request: dict[str, Any] = {"model": self.model, "messages": [to_wire(m) for m in messages]}
        if tools:
            request["tools"] = list(tools)
        if self.temperature is not None:
            request["temperature"] = self.temperature
        if self.max_tokens is not None:
            request["max_tokens"] = self.max_tokens
        transient = (
            openai.RateLimitError,
            openai.InternalServerError,
            openai.APIConnectionError,
            openai.APITimeoutError,
        )
        started = time.perf_counter()
        for attempt in range(1, self.retry.max_attempts + 1):
            try:
                response = self.client.chat.completions.create(**request)
                break
            except transient as exc:
                if attempt == self.retry.max_attempts:
                    raise ModelError(
                        f"{self.model}: {_describe(exc)} after {attempt} attempts"
                    ) from None
                delay = retry_delay(self.retry, attempt, _retry_after(exc))
                logger.warning(
                    "%s: %s; retrying in %.1f s (attempt %d of %d)",
                    self.model,
                    _describe(exc),
                    delay,
                    attempt + 1,
                    self.retry.max_attempts,
                )
                self._sleep(delay)
            except openai.APIStatusError as exc:  # 4xx other than 429: not worth retrying
                raise ModelError(f"{self.model}: {_describe(exc)}") from None
        latency = time.perf_counter() - started
        return _reply(response, latency, attempt)


def _reply(response: Any, latency: float, attempts: int) -> ModelReply:
    if not getattr(response, "choices", None):
        raise ModelError("the server returned no choices")
    choice = response.choices[0]
    message = choice.message
    calls = tuple(
        ToolCall(
            id=call.id or f"call_{uuid.uuid4().hex[:12]}",  # some servers send no id
            name=call.function.name or "",
            arguments=_arguments_text(call.function.arguments),
        )
        for call in message.tool_calls or ()
    )
    usage = response.usage
    return ModelReply(
        text=message.content or "",
        tool_calls=calls,
        usage=Usage(usage.prompt_tokens or 0, usage.completion_tokens or 0) if usage else Usage(),
        latency_s=latency,
        finish_reason=choice.finish_reason,
        attempts=attempts,
    )


def _arguments_text(arguments: Any) -> str:
    """Arguments as JSON text; some OpenAI-compatible servers send an object instead."""
    if arguments is None:
        return ""
    return arguments if isinstance(arguments, str) else json.dumps(arguments)


def _describe(exc: Exception) -> str:
    status = getattr(exc, "status_code", None)
    kind = type(exc).__name__
    return f"HTTP {status} ({kind})" if status else kind


def _retry_after(exc: Exception) -> float | None:
    response = getattr(exc, "response", None)
    headers = getattr(response, "headers", None)
    if not headers:
        return None
    value = headers.get("retry-after")
    if value is None:
        return None
    try:
        return float(value)
    except ValueError:
        parsed = email.utils.parsedate_to_datetime(value)
        return max(0.0, parsed.timestamp() - time.time()) if parsed else None


def _timeout_seconds(timeout: Any) -> float | None:
    if isinstance(timeout, int | float):
        return float(timeout)
    return getattr(timeout, "read", None)
