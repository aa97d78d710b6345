"""``think3d serve``: "Think3D(model X)" as an OpenAI-compatible chat model.

``POST /v1/chat/completions`` turns a request's images and text into a Think3D task, runs the
episode (the same :class:`~think3d.agent.Think3DAgent`, renderer and reconstruction cache as
``think3d eval``) against the backend model, and answers with a normal chat completion. Its
content is the episode's answer in the form the request asks for (``--reply answer``, see
:mod:`think3d.serve.reply`) or the backend's whole final text (``--reply full``); usage is
summed over the episode; the trajectory id is in the ``x-think3d-trajectory`` header and the
``think3d`` field, which also holds the final text and the answer read from it. ``GET
/v1/models`` lists the one model. Questions stay as the harness wrote them (options
included); nothing benchmark-specific happens here. Errors use the OpenAI error shape: 400
for a bad request, 413 for a body over :data:`~think3d.limits.MAX_REQUEST_BYTES`, 422 when
the images cannot be reconstructed or rendered, 502 when the backend model failed after its
retries, 500 for anything else; an error after the episode started names its saved
trajectory (``think3d.trajectory``).

Bounds per request: the body (read in chunks, refused once over the limit), the images
(:data:`~think3d.limits.MAX_REQUEST_IMAGES`), their decoded pixels together
(:data:`~think3d.limits.MAX_REQUEST_PIXELS`), and with ``--fetch-urls`` each URL's total time
(:data:`~think3d.limits.URL_FETCH_SECONDS`). Fetched URLs must not name a loopback, link-local,
private or otherwise reserved address (other services on this machine or network), also after
a redirect, unless ``--fetch-urls-allow-private``; the check resolves the name before fetching,
so a DNS answer that changes between the check and the fetch is not covered.
"""

from __future__ import annotations

import base64
import binascii
import http.client
import ipaddress
import logging
import socket
import time
import urllib.parse
import urllib.request
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import anyio

from think3d._io import json_text
from think3d._json import parse_json
from think3d.agent import Task, Think3DAgent
from think3d.answers import listed_options
from think3d.errors import InvalidInputError, MissingDependencyError, Think3DError
from think3d.images import decode_image
from think3d.limits import (
    MAX_REQUEST_BYTES,
    MAX_REQUEST_IMAGES,
    MAX_REQUEST_PIXELS,
    URL_FETCH_SECONDS,
)
from think3d.models.spec import parse_model_spec
from think3d.serve.reply import REPLY_MODES, ReplyMode, served_content

try:
    from starlette.applications import Starlette
    from starlette.requests import ClientDisconnect, Request
    from starlette.responses import JSONResponse
    from starlette.routing import Route
except ImportError as exc:  # the CLI imports this module only for `think3d serve`
    raise MissingDependencyError(
        "think3d serve needs starlette and uvicorn: pip install 'think3d[serve]'"
    ) from exc

__all__ = ["ServeSettings", "build_app", "task_from_request"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ServeSettings:
    """Args:
    name: the model id clients send and ``/v1/models`` lists.
    out: where trajectories are saved (one folder per request).
    concurrency: episodes run at once (reconstruction and rendering happen in them).
    fetch_urls: allow http(s) image URLs (off: only data URLs).
    fetch_urls_allow_private: let fetched URLs name loopback, link-local and private addresses
        (off: such URLs are refused; they reach other services of this machine or network).
    reply: ``answer`` (the episode's answer alone, as the request's instruction asks) or
        ``full`` (the whole final text).
    """

    name: str
    out: Path
    concurrency: int = 16
    fetch_urls: bool = False
    fetch_urls_allow_private: bool = False
    reply: ReplyMode = "answer"

    def __post_init__(self) -> None:
        if self.reply not in REPLY_MODES:
            raise InvalidInputError(f"reply: {self.reply!r}; use one of {', '.join(REPLY_MODES)}")


class _Response(JSONResponse):
    """A JSON response written as every JSON think3d writes (:func:`~think3d._io.json_text`):
    a backend's message, a model spec or a URL in any body of any status never carries a
    credential; a lone surrogate is replaced, never a crash."""

    def render(self, content: Any) -> bytes:
        return json_text(content, allow_nan=False).encode("utf-8")


def _error(
    status: int,
    message: str,
    kind: str = "invalid_request_error",
    think3d: dict[str, Any] | None = None,
) -> JSONResponse:
    """An error in the OpenAI shape; ``think3d`` names the saved trajectory, if any."""
    body: dict[str, Any] = {"error": {"message": message, "type": kind, "code": status}}
    if think3d:
        body["think3d"] = think3d
    headers = {"x-think3d-trajectory": think3d["trajectory"]} if think3d else None
    return _Response(body, status, headers=headers)


def _public_host(url: str, allow_private: bool) -> None:
    """Refuse a URL whose host resolves to a loopback, link-local, private, multicast or
    reserved address (unless ``allow_private``)."""
    host = urllib.parse.urlsplit(url).hostname
    if not host:
        raise InvalidInputError("an image URL has no host")
    if allow_private:
        return
    try:
        addresses = {str(info[4][0]) for info in socket.getaddrinfo(host, None)}
    except (OSError, UnicodeError) as exc:
        raise InvalidInputError(f"could not resolve an image URL's host ({exc})") from None
    for address in addresses:
        ip = ipaddress.ip_address(address.split("%")[0])
        if not ip.is_global or ip.is_multicast:
            raise InvalidInputError(
                f"an image URL names a non-public address ({ip}); this server does not fetch "
                "from loopback, link-local or private networks (start it with "
                "--fetch-urls-allow-private to allow that)"
            )


class _CheckedRedirects(urllib.request.HTTPRedirectHandler):
    """Redirects are followed only to public addresses too."""

    def __init__(self, allow_private: bool) -> None:
        self.allow_private = allow_private

    def redirect_request(
        self, req: Any, fp: Any, code: int, msg: str, headers: Any, newurl: str
    ) -> Any:
        if not newurl.startswith(("http://", "https://")):
            raise InvalidInputError("an image URL redirected to a non-http(s) URL")
        _public_host(newurl, self.allow_private)
        return super().redirect_request(req, fp, code, msg, headers, newurl)


def _fetch(url: str, allow_private: bool) -> bytes:
    """An image URL's body within :data:`URL_FETCH_SECONDS` in all, however it trickles."""
    _public_host(url, allow_private)
    opener = urllib.request.build_opener(_CheckedRedirects(allow_private))
    deadline = time.monotonic() + URL_FETCH_SECONDS
    chunks: list[bytes] = []
    size = 0
    try:  # the standard library: no HTTP client of our own to depend on
        # Each read waits at most a few seconds; the loop checks the total deadline.
        with opener.open(url, timeout=min(5.0, URL_FETCH_SECONDS)) as response:
            while True:
                if time.monotonic() > deadline:
                    raise InvalidInputError(
                        f"an image URL took over {URL_FETCH_SECONDS:g} s to arrive"
                    )
                chunk = response.read1(65536)
                if not chunk:
                    break
                size += len(chunk)
                if size > MAX_REQUEST_BYTES:
                    raise InvalidInputError(
                        f"an image URL gave over {MAX_REQUEST_BYTES // 2**20} MB"
                    )
                chunks.append(chunk)
    except InvalidInputError:
        raise
    except (OSError, ValueError, http.client.HTTPException) as exc:  # HTTP errors, DNS, ...
        raise InvalidInputError(f"could not fetch an image URL ({exc})") from None
    return b"".join(chunks)


def _image_bytes(url: str, fetch_urls: bool, allow_private: bool = False) -> bytes:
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
        return _fetch(url, allow_private)
    raise InvalidInputError("image_url.url must be a data: or http(s): URL")


def task_from_request(
    body: Any, fetch_urls: bool = False, allow_private: bool = False
) -> tuple[Task, list[Any]]:
    """A request body's messages as a Task (the user texts in order as the question, the images
    as cameras 1, 2, ...) and the decoded images for reconstruction (their pixels together at
    most :data:`~think3d.limits.MAX_REQUEST_PIXELS`).

    Raises:
        InvalidInputError: anything a harness could get wrong, with what is expected.
    """
    if not isinstance(body, dict) or not isinstance(body.get("messages"), list):
        raise InvalidInputError("the body must be a JSON object with a 'messages' list")
    texts: list[str] = []
    images: list[Any] = []
    pixels_left = MAX_REQUEST_PIXELS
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
                data = _image_bytes(url, fetch_urls, allow_private)
                image = decode_image(data, f"image {len(images) + 1}", max_pixels=pixels_left)
                pixels_left -= image.shape[0] * image.shape[1]
                images.append(image)
            else:
                raise InvalidInputError(
                    "content parts must be {'type': 'text'} or {'type': 'image_url'}"
                )
    question = "\n".join(t for t in texts if t.strip())
    if not question:
        raise InvalidInputError("the request has no question text")
    # The options the question lists (a harness writes them inline): the answer is then read
    # against them, so that a reply naming an option's text serves that option's letter.
    options = listed_options(question)
    task = Task.from_images(images, question, options, options_in_question=bool(options))
    return task, images


def build_app(agent: Think3DAgent, settings: ServeSettings) -> Starlette:
    """The ASGI app serving ``agent`` (its model is the backend; its reconstructor makes the
    scenes, through the cache: :meth:`~think3d.agent.Think3DAgent.scene_for`)."""
    limiter = anyio.CapacityLimiter(max(1, settings.concurrency))

    async def models(request: Request) -> JSONResponse:
        return _Response(
            {
                "object": "list",
                "data": [{"id": settings.name, "object": "model", "owned_by": "think3d"}],
            }
        )

    async def read_body(request: Request) -> bytes | JSONResponse:
        """The body, read in chunks and refused as soon as it passes the limit."""
        chunks: list[bytes] = []
        size = 0
        async for chunk in request.stream():
            size += len(chunk)
            if size > MAX_REQUEST_BYTES:
                return _error(413, f"the body is over {MAX_REQUEST_BYTES // 2**20} MB")
            chunks.append(chunk)
        return b"".join(chunks)

    async def completions(request: Request) -> JSONResponse:
        try:
            raw = await read_body(request)
        except ClientDisconnect:  # the client went away mid-body: nobody to answer
            logger.debug("a client disconnected before sending its whole request")
            return _error(400, "the client disconnected")
        if isinstance(raw, JSONResponse):
            return raw
        # Parsing up to 64 MiB of JSON is CPU work too: off the event loop.
        body, problem = await anyio.to_thread.run_sync(lambda: parse_json(raw), limiter=limiter)
        if problem is not None:
            return _error(400, f"the body is not JSON ({problem})")
        if isinstance(body, dict) and body.get("stream"):
            return _error(400, "streaming is not supported; send stream: false")
        try:
            # Decoding images is CPU work (and fetching URLs blocks): off the event loop, and
            # under the same limiter as episodes so that a burst cannot decode unboundedly.
            task, images = await anyio.to_thread.run_sync(
                lambda: task_from_request(
                    body, settings.fetch_urls, settings.fetch_urls_allow_private
                ),
                limiter=limiter,
            )
        except Think3DError as exc:
            return _error(400, str(exc))
        except Exception:  # never a traceback to the client; the server log keeps one
            logger.exception("reading a request failed")
            return _error(500, "the request could not be read (an internal error)", "server_error")
        started = time.perf_counter()
        # Time first (folders sort by arrival), then random: ids of concurrent requests in the
        # same second never collide, and none is derived from the request's content.
        trajectory_id = f"{time.strftime('%Y%m%d-%H%M%S')}-{uuid.uuid4().hex[:8]}"
        folder = settings.out / trajectory_id
        try:
            scene = agent.scene_for(images)
            episode = await anyio.to_thread.run_sync(
                lambda: agent.run(task, scene), limiter=limiter
            )
            # Reading the answer's form parses the request's text: CPU work, off the loop.
            content = await anyio.to_thread.run_sync(
                lambda: served_content(episode, settings.reply), limiter=limiter
            )
        except Exception as exc:  # no episode to save: a one-line JSON error, never a traceback
            logger.exception("an episode failed before it could be saved")
            kind = type(exc).__name__
            return _error(500, f"the episode failed ({kind}: {exc})", "server_error")
        try:
            await anyio.to_thread.run_sync(lambda: episode.save(folder))
        except OSError as exc:  # the trajectory folder cannot be written: said, no traceback
            logger.error("could not save a trajectory under %s: %s", settings.out, exc)
            return _error(
                500,
                "could not save the trajectory under the server's --out folder "
                f"({exc.strerror or type(exc).__name__}); the episode ran, its answer is lost",
                "server_error",
            )
        saved = {"trajectory": trajectory_id}
        if episode.status == "model_error":  # saved all the same: the trajectory shows why
            return _error(502, f"the backend model failed: {episode.error}", "backend_error", saved)
        if episode.status == "error":  # the scene could not be made or rendered
            return _error(422, f"the episode failed: {episode.error}", "episode_error", saved)
        usage = episode.usage
        headers = {"x-think3d-trajectory": trajectory_id}
        return _Response(
            {
                "id": f"chatcmpl-think3d-{trajectory_id}",
                "object": "chat.completion",
                "created": int(time.time()),
                "model": settings.name,
                "choices": [
                    {
                        "index": 0,
                        "message": {
                            "role": "assistant",
                            "content": content,
                        },
                        "finish_reason": "stop",
                    }
                ],
                "usage": {**usage.to_json(), "total_tokens": usage.total_tokens},
                "think3d": {
                    "trajectory": trajectory_id,
                    "status": episode.status,
                    "renders": len(episode.renders),
                    "seconds": round(time.perf_counter() - started, 3),
                    "answer": episode.answer.choice if episode.answer else None,
                    "final_text": episode.final_text,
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
