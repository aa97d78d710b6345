"""``think3d serve``: "Think3D(model X)" as an OpenAI-compatible chat model.

``POST /v1/chat/completions`` turns a request's images and text into a Think3D task, runs the
episode (the same :class:`~think3d.agent.Think3DAgent`, renderer and reconstruction cache as
``think3d eval``) against the backend model, and answers with a normal chat completion whose
content is the backend's final text, usage summed over the episode, and the trajectory id in
the ``x-think3d-trajectory`` header and the ``think3d`` field. ``GET /v1/models`` lists the one
model. Questions stay as the harness wrote them (options included); nothing benchmark-specific
happens here. Errors use the OpenAI error shape: 400 for a bad request, 502 when the backend
model failed after its retries.
"""

from __future__ import annotations

import base64
import binascii
import time
import urllib.request
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import anyio

from think3d._json import parse_json
from think3d.agent import Task, Think3DAgent
from think3d.errors import InvalidInputError, MissingDependencyError, Think3DError
from think3d.images import decode_image
from think3d.limits import MAX_REQUEST_BYTES, MAX_REQUEST_IMAGES
from think3d.models.spec import parse_model_spec

try:
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import JSONResponse
    from starlette.routing import Route
except ImportError as exc:  # the CLI imports this module only for `think3d serve`
    raise MissingDependencyError(
        "think3d serve needs starlette and uvicorn: pip install 'think3d[serve]'"
    ) from exc

__all__ = ["ServeSettings", "build_app", "task_from_request"]


@dataclass(frozen=True)
class ServeSettings:
    """Args:
    name: the model id clients send and ``/v1/models`` lists.
    out: where trajectories are saved (one folder per request).
    concurrency: episodes run at once (reconstruction and rendering happen in them).
    fetch_urls: allow http(s) image URLs (off: only data URLs).
    """

    name: str
    out: Path
    concurrency: int = 16
    fetch_urls: bool = False


def _error(status: int, message: str, kind: str = "invalid_request_error") -> JSONResponse:
    return JSONResponse({"error": {"message": message, "type": kind, "code": status}}, status)


def _image_bytes(url: str, fetch_urls: bool) -> bytes:
    if url.startswith("data:"):
        header, _, payload = url.partition(",")
        if ";base64" not in header:
            raise InvalidInputError("image data URLs must be base64 (data:image/png;base64,...)")
        try:
            return base64.b64decode(payload, validate=True)
        except (binascii.Error, ValueError):
            raise InvalidInputError("an image data URL is not valid base64") from None
    if url.startswith(("http://", "https://")):
        if not fetch_urls:
            raise InvalidInputError(
                "image URLs are not fetched by this server (start it with --fetch-urls); send "
                "data URLs instead"
            )
        try:  # the standard library: no HTTP client of our own to depend on
            with urllib.request.urlopen(url, timeout=30.0) as response:
                data = response.read(MAX_REQUEST_BYTES + 1)
        except (OSError, ValueError) as exc:  # HTTP errors, DNS, timeouts, bad URLs
            raise InvalidInputError(f"could not fetch an image URL ({exc})") from None
        if len(data) > MAX_REQUEST_BYTES:
            raise InvalidInputError(f"an image URL gave over {MAX_REQUEST_BYTES // 2**20} MB")
        return data
    raise InvalidInputError("image_url.url must be a data: or http(s): URL")


def task_from_request(body: Any, fetch_urls: bool = False) -> tuple[Task, list[Any]]:
    """A request body's messages as a Task (the user texts in order as the question, the images
    as cameras 1, 2, ...) and the decoded images for reconstruction.

    Raises:
        InvalidInputError: anything a harness could get wrong, with what is expected.
    """
    if not isinstance(body, dict) or not isinstance(body.get("messages"), list):
        raise InvalidInputError("the body must be a JSON object with a 'messages' list")
    texts: list[str] = []
    images: list[Any] = []
    for message in body["messages"]:
        if not isinstance(message, dict) or message.get("role") not in (
            "system",
            "user",
            "assistant",
        ):
            raise InvalidInputError("each message needs a role: system, user or assistant")
        if message["role"] != "user":
            # Our own system prompt drives the episode (a harness's would describe no tool);
            # earlier assistant turns carry no images.
            continue
        content = message.get("content")
        parts = [{"type": "text", "text": content}] if isinstance(content, str) else content
        if not isinstance(parts, list):
            raise InvalidInputError("message content must be text or a list of parts")
        for part in parts:
            kind = part.get("type") if isinstance(part, dict) else None
            if kind == "text" and isinstance(part.get("text"), str):
                texts.append(part["text"])
            elif kind == "image_url" and isinstance(part.get("image_url"), dict | str):
                url = (
                    part["image_url"]
                    if isinstance(part["image_url"], str)
                    else part["image_url"].get("url")
                )
                if not isinstance(url, str):
                    raise InvalidInputError("image_url.url must be text")
                if len(images) == MAX_REQUEST_IMAGES:
                    raise InvalidInputError(f"at most {MAX_REQUEST_IMAGES} images per request")
                images.append(
                    decode_image(_image_bytes(url, fetch_urls), f"image {len(images) + 1}")
                )
            else:
                raise InvalidInputError(
                    "content parts must be {'type': 'text'} or {'type': 'image_url'}"
                )
    question = "\n".join(t for t in texts if t.strip())
    if not question:
        raise InvalidInputError("the request has no question text")
    task = Task.from_images(images, question)
    return task, images


def build_app(agent: Think3DAgent, settings: ServeSettings) -> Starlette:
    """The ASGI app serving ``agent`` (its model is the backend; its reconstructor makes the
    scenes, through the cache: :meth:`~think3d.agent.Think3DAgent.scene_for`)."""
    limiter = anyio.CapacityLimiter(max(1, settings.concurrency))

    async def models(request: Request) -> JSONResponse:
        return JSONResponse(
            {
                "object": "list",
                "data": [{"id": settings.name, "object": "model", "owned_by": "think3d"}],
            }
        )

    async def completions(request: Request) -> JSONResponse:
        raw = await request.body()
        if len(raw) > MAX_REQUEST_BYTES:
            return _error(413, f"the body is over {MAX_REQUEST_BYTES // 2**20} MB")
        body, problem = parse_json(raw)
        if problem is not None:
            return _error(400, f"the body is not JSON ({problem})")
        if isinstance(body, dict) and body.get("stream"):
            return _error(400, "streaming is not supported; send stream: false")
        try:
            # Decoding images is CPU work (and fetching URLs blocks): off the event loop, and
            # under the same limiter as episodes so that a burst cannot decode unboundedly.
            task, images = await anyio.to_thread.run_sync(
                lambda: task_from_request(body, settings.fetch_urls), limiter=limiter
            )
        except Think3DError as exc:
            return _error(400, str(exc))
        started = time.perf_counter()
        scene = agent.scene_for(images)
        episode = await anyio.to_thread.run_sync(lambda: agent.run(task, scene), limiter=limiter)
        # Time first (folders sort by arrival), then random: ids of concurrent requests in the
        # same second never collide, and none is derived from the request's content.
        trajectory_id = f"{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:8]}"
        folder = settings.out / trajectory_id
        await anyio.to_thread.run_sync(lambda: episode.save(folder))
        if episode.status == "model_error":  # saved all the same: the trajectory shows why
            return _error(502, f"the backend model failed: {episode.error}", "backend_error")
        usage = episode.usage
        headers = {"x-think3d-trajectory": trajectory_id}
        return JSONResponse(
            {
                "id": f"chatcmpl-think3d-{trajectory_id}",
                "object": "chat.completion",
                "created": int(time.time()),
                "model": settings.name,
                "choices": [
                    {
                        "index": 0,
                        "message": {"role": "assistant", "content": episode.final_text},
                        "finish_reason": "stop",
                    }
                ],
                "usage": {**usage.to_json(), "total_tokens": usage.total_tokens},
                "think3d": {
                    "trajectory": trajectory_id,
                    "status": episode.status,
                    "renders": len(episode.renders),
                    "seconds": round(time.perf_counter() - started, 3),
                },
            },
            headers=headers,
        )

    return Starlette(
        routes=[
            Route("/v1/chat/completions", completions, methods=["POST"]),
            Route("/v1/models", models, methods=["GET"]),
        ]
    )


def served_name(model_spec: str) -> str:
    """``think3d/<backend model>``: what ``/v1/models`` lists."""
    return f"think3d/{parse_model_spec(model_spec).model or model_spec}"
