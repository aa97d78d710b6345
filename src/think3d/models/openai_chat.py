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
import math
import time
import uuid
from collections.abc import Callable, Sequence
from typing import Any

from think3d._json import parse_json
from think3d._redact import (
    RedactingFilter,
    redact_text,
    redact_url,
    register_secret,
    register_url_credentials,
)
from think3d.errors import MissingDependencyError, ModelError
from think3d.limits import MAX_REPLY_CHARS, MAX_TOOL_CALLS, MAX_TURN_TOKENS, echo
from think3d.models.base import ImagePart, Message, ModelReply, TextPart, ToolCall, Usage
from think3d.models.retry import RetryPolicy, retry_delay

__all__ = ["OpenAIChatModel", "parse_completion", "to_wire"]

logger = logging.getLogger(__name__)
for _client_logger in ("httpx", "httpx2", "openai"):  # they log request URLs at INFO/DEBUG
    logging.getLogger(_client_logger).addFilter(RedactingFilter())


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
        max_tokens: int | None = MAX_TURN_TOKENS,
        retry: RetryPolicy | None = None,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.client = client
        self.model = model
        # Whatever this client sends as a credential is never written down by think3d.
        register_secret(str(getattr(client, "api_key", "") or ""))
        register_url_credentials(str(getattr(client, "base_url", "") or ""))
        self.temperature = temperature
        self.max_tokens = max_tokens
        self.retry = retry or RetryPolicy()
        self._sleep = sleep

    @property
    def model_id(self) -> str:
        return f"{self.model}@{redact_url(str(self.client.base_url))}"

    def settings(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "base_url": redact_url(str(self.client.base_url)),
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
                # The raw body, not the SDK's parsed object: parse_completion is the one reader
                # of replies, and the SDK's models accept (and hide) malformed ones.
                raw = self.client.chat.completions.with_raw_response.create(**request)
                body = raw.http_response.content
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
                # The server's own message says what it refused (an image limit, a context
                # length): without it a rerun fails the same way, and nobody knows why.
                detail = _server_message(exc)
                raise ModelError(
                    f"{self.model}: {_describe(exc)}"
                    + (f": {detail}" if detail else "")
                    + _advice(exc, detail, messages)
                ) from None
            except openai.OpenAIError as exc:  # anything else the client refuses
                raise ModelError(f"{self.model}: {_describe(exc)}") from None
        latency = time.perf_counter() - started
        try:
            return parse_completion(body, latency, attempt)
        except ModelError as exc:
            raise ModelError(f"{self.model}: {exc}") from None


def parse_completion(body: bytes | str, latency_s: float = 0.0, attempts: int = 1) -> ModelReply:
    """A Chat Completions response body as a :class:`ModelReply`: the one place where a
    server's reply is read.

    Anything that does not fit the schema (not a JSON object, no choices, a message that is
    not an object, content that is not text, a tool call without a function, token counts
    that are not counts) raises :class:`ModelError` with the reason; nothing else can escape.
    Tool calls past :data:`~think3d.limits.MAX_TOOL_CALLS` are dropped (and logged).
    """
    document, problem = parse_json(body)
    if problem is not None:
        raise ModelError(f"the reply is not JSON ({problem})")
    if not isinstance(document, dict):
        raise ModelError("the reply is not a JSON object")
    choices = document.get("choices")
    if not isinstance(choices, list) or not choices:
        raise ModelError("the reply has no choices")
    choice = choices[0]
    message = choice.get("message") if isinstance(choice, dict) else None
    if not isinstance(message, dict):
        raise ModelError("the reply's choice has no message object")
    text = message.get("content")
    if text is None:
        text = ""
    if not isinstance(text, str):
        raise ModelError(f"message.content is a {type(text).__name__}, not text")
    if len(text) > MAX_REPLY_CHARS:
        raise ModelError(
            f"message.content has {len(text):,} characters (at most {MAX_REPLY_CHARS:,})"
        )
    finish_reason = choice.get("finish_reason")
    return ModelReply(
        text=text,
        tool_calls=_tool_calls(message.get("tool_calls")),
        usage=_usage(document.get("usage")),
        latency_s=latency_s,
        finish_reason=finish_reason if isinstance(finish_reason, str) else None,
        attempts=attempts,
    )


def _tool_calls(value: Any) -> tuple[ToolCall, ...]:
    if value is None:
        return ()
    if not isinstance(value, list):
        raise ModelError(f"message.tool_calls is a {type(value).__name__}, not a list")
    if len(value) > MAX_TOOL_CALLS:
        logger.warning(
            "a reply made %d tool calls; keeping the first %d", len(value), MAX_TOOL_CALLS
        )
    calls = []
    for index, call in enumerate(value[:MAX_TOOL_CALLS]):
        function = call.get("function") if isinstance(call, dict) else None
        if not isinstance(function, dict):
            raise ModelError(f"tool call {index + 1} has no function object")
        name = function.get("name")
        call_id = call.get("id")
        arguments = function.get("arguments")
        calls.append(
            ToolCall(
                # some servers send no id; a non-text one cannot be echoed back either
                id=call_id
                if isinstance(call_id, str) and call_id
                else f"call_{uuid.uuid4().hex[:12]}",
                name=name if isinstance(name, str) else "",
                arguments=_arguments_text(arguments),
                # Already parsed when a server sent an object: validation uses it as is.
                decoded=None if isinstance(arguments, str) else arguments,
            )
        )
    return tuple(calls)


def _usage(value: Any) -> Usage:
    if value is None:
        return Usage()
    if not isinstance(value, dict):
        raise ModelError(f"usage is a {type(value).__name__}, not an object")
    counts = []
    for key in ("prompt_tokens", "completion_tokens"):
        count = value.get(key)
        if count is None:  # servers that do not count (some vLLM builds) send null
            count = 0
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise ModelError(f"usage.{key} is {echo(count)}, not a token count")
        counts.append(count)
    return Usage(*counts)


def _arguments_text(arguments: Any) -> str:
    """Arguments as JSON text; some OpenAI-compatible servers send an object instead."""
    if arguments is None:
        return ""
    if isinstance(arguments, str):
        return arguments
    try:
        return json.dumps(arguments)
    except (ValueError, RecursionError):  # parsed once, too deep to write back
        return "<unwritable arguments>"


def _describe(exc: Exception) -> str:
    status = getattr(exc, "status_code", None)
    kind = type(exc).__name__
    return f"HTTP {status} ({kind})" if status else kind


SERVER_MESSAGE_CHARS = 400
"""Characters of a server's error message kept in a :class:`ModelError` (one line)."""


def _server_message(exc: Exception) -> str:
    """The message of an HTTP error's body (``{"error": {"message": …}}``, as OpenAI, vLLM and
    Gemini send it), on one line, bounded, with URL credentials and the registered keys removed
    (:func:`~think3d._redact.redact_text`)."""
    body = getattr(exc, "body", None)
    message: Any = None
    if isinstance(body, dict):
        inner = body.get("error", body)
        message = inner.get("message") if isinstance(inner, dict) else inner
    if not isinstance(message, str) or not message.strip():
        message = getattr(exc, "message", None)
    if not isinstance(message, str):
        return ""
    text = " ".join(redact_text(message).split())
    if len(text) > SERVER_MESSAGE_CHARS:
        text = text[: SERVER_MESSAGE_CHARS - 1] + "…"
    return text


_IMAGE_LIMIT_WORDS = ("image", "multimodal", "mm_", "limit-mm", "at most")


def _advice(exc: Exception, detail: str, messages: Sequence[Message]) -> str:
    """What to change when a 400 names the images of the request (vLLM's per-prompt limit)."""
    if getattr(exc, "status_code", None) != 400:
        return ""
    lowered = detail.lower()
    if not any(word in lowered for word in _IMAGE_LIMIT_WORDS):
        return ""
    images = sum(isinstance(part, ImagePart) for m in messages for part in m.content)
    return (
        f" (the request held {images} images: let the server take more, e.g. vLLM "
        "--limit-mm-per-prompt '{\"image\": 12}', or pass --max-images N to keep at most N "
        "per request; a rerun as it is fails the same way)"
    )


def _retry_after(exc: Exception) -> float | None:
    response = getattr(exc, "response", None)
    headers = getattr(response, "headers", None)
    if not headers:
        return None
    value = headers.get("retry-after")
    if value is None:
        return None
    try:
        seconds = float(value)
    except ValueError:  # an HTTP date, or something that is neither
        try:
            seconds = email.utils.parsedate_to_datetime(value).timestamp() - time.time()
        except (TypeError, ValueError, IndexError, OverflowError):
            return None  # unreadable: our own backoff decides
    return max(0.0, seconds) if math.isfinite(seconds) else None


def _timeout_seconds(timeout: Any) -> float | None:
    if isinstance(timeout, int | float):
        return float(timeout)
    return getattr(timeout, "read", None)
