"""``think3d mcp``: the 3D toolkit as Model Context Protocol tools (official ``mcp`` 2.x SDK).

Tools: ``reconstruct`` (images or a video → a scene id, through the reconstruction cache),
``open_scene`` (a scene ``.npz`` → a scene id), every agent tool (``render_view``, the Think3D
tool, and the spatial tools ``camera_pose``, ``locate``, ``measure`` and ``top_down_map``: each
an MCP tool generated from the agent tool's typed signature, taking the agent's one call path,
:meth:`~think3d.agent.toolset.ToolSet.call`, so validation, error texts, captions and renderer
are the agent's; a spatial tool's JSON object is the structured content, and ``locate``'s
named points live per scene id for the server's life), ``scene_info`` and ``list_scenes``.
Paths a client sends must lie inside the roots named on the command line.
A scene id is the content address of the scene (the cache key of a reconstruction, the SHA-256
of an opened file), so the same inputs always give the same id.

Every blocking step (resolving paths, decoding images and videos, building a backend, loading
weights, reconstructing, reading a scene, rendering) runs in a worker thread under one bounded
limiter (:attr:`SceneStore.workers`), so a client waiting on the hub or decoding a video never
freezes the others. Bounds per call: :data:`~think3d.limits.MAX_REQUEST_IMAGES` images, their
decoded pixels together :data:`~think3d.limits.MAX_REQUEST_PIXELS` (video frames too), and a
scene's cameras :data:`~think3d.limits.MAX_SCENE_CAMERAS`.
"""

# No `from __future__ import annotations`: the SDK reads the tools' annotations at runtime.
import base64
import hashlib
import hmac
import inspect
import os
import secrets
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import anyio
from mcp_types import CallToolResult, ImageContent, TextContent

from think3d._io import inside
from think3d.agent.tools import RENDER_SIZE, RENDER_VIEW, PointBook, RenderArgs, Tool
from think3d.agent.toolset import TOOL_SETS, ToolName, ToolSession, ToolSet
from think3d.errors import (
    InvalidInputError,
    MissingDependencyError,
    OutsideRootError,
    Think3DError,
)
from think3d.images import decode_image, encode_image, sample_video_frames
from think3d.limits import MAX_REQUEST_IMAGES, MAX_REQUEST_PIXELS, echo
from think3d.recon.base import STAGES, BackendOptions, BackendPool, default_backend
from think3d.recon.cache import SceneCache
from think3d.sandbox import SandboxName
from think3d.scene import Scene, load_scene

try:
    from mcp.server.mcpserver import Context, MCPServer
    from mcp.server.mcpserver.exceptions import ToolError as MCPToolError
    from mcp.server.mcpserver.exceptions import UnexpectedToolError
    from mcp.server.transport_security import DEFAULT_MAX_REQUEST_BODY_SIZE
    from pydantic import ValidationError
except ImportError as exc:  # the CLI imports this module only for `think3d mcp`
    raise MissingDependencyError(
        "think3d mcp needs the MCP SDK: pip install 'think3d[serve]'"
    ) from exc

__all__ = [
    "SPATIAL_TOOLS",
    "SceneStore",
    "build_mcp_server",
    "malformed_request_reply",
    "run_stdio",
    "whole_bodies",
]

SPATIAL_TOOLS = ToolSet(TOOL_SETS["spatial"])
"""What MCP serves: every tool, each taking the ``scene_id`` as ``render_view`` does."""
CODE_TOOLS = ToolSet(TOOL_SETS["code"])
"""``run_python``'s set (its kernel's own tools are every spatial tool and render_view)."""

MAX_KERNELS = 8
"""Kernels a server keeps at once (each is a process and its scene)."""
KERNEL_IDLE_SECONDS = 600.0
"""A kernel unused this long ends (its id then starts nothing: a new call starts a new one)."""

_SCENE_ID = " scene_id: from reconstruct or open_scene."


@dataclass
class KernelEntry:
    """One run_python kernel of an MCP server: its scene, its session (kernel and named
    points), a lock (one cell at a time) and when it was last used."""

    scene_id: str
    session: ToolSession
    lock: threading.Lock = field(default_factory=threading.Lock)
    used: float = field(default_factory=time.monotonic)


@dataclass
class SceneStore:
    """The scenes a server has made or opened, by id; inputs confined to ``roots``.

    Args:
        roots: the folders a client's paths must lie in.
        threads: CPU threads of the reconstruction backends.
        workers: blocking tool calls run at once (the rest wait; the event loop never does).
        backends: the backends built so far, one per option set, kept with their loaded
            networks for the server's life (a second reconstruction does not reload weights).
    """

    roots: Sequence[Path]
    threads: int | None = None
    workers: int = 4
    backends: BackendPool = field(default_factory=BackendPool)
    cache: SceneCache = field(default_factory=SceneCache)
    scenes: dict[str, Scene] = field(default_factory=dict)
    # The agent tools' state per scene id (named points, images drawn), for the server's life.
    sessions: dict[str, ToolSession] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    # Held while an agent tool runs (named points and images are numbered in call order);
    # apart from _lock, which the event loop takes, so that a running tool never stalls it.
    tool_lock: threading.Lock = field(default_factory=threading.Lock)
    code_sandbox: SandboxName = "bubblewrap"
    # run_python's kernels by id: an unguessable id is the capability to use one, so a kernel
    # is private to the client that made it, with or without MCP protocol sessions.
    kernels: dict[str, KernelEntry] = field(default_factory=dict)
    _limiter: Any = None

    def kernel(self, kernel_id: Any, scene_id: str, scene: Scene) -> tuple[str, KernelEntry]:
        """The kernel ``kernel_id`` names (of ``scene_id``), or a new one when it is ``None``.

        Raises:
            InvalidInputError: an unknown or ended id, another scene's kernel, or
                :data:`MAX_KERNELS` in use.
        """
        with self._lock:
            now = time.monotonic()
            for key in [k for k, e in self.kernels.items() if now - e.used > KERNEL_IDLE_SECONDS]:
                self.kernels.pop(key).session.close()
            if kernel_id is None:
                if len(self.kernels) >= MAX_KERNELS:
                    raise InvalidInputError(
                        f"kernel: {MAX_KERNELS} kernels are in use; pass the id of one of yours "
                        f"(an idle one ends after {KERNEL_IDLE_SECONDS:g} s)"
                    )
                kernel_id = secrets.token_hex(16)
                session = ToolSession(code_sandbox=self.code_sandbox)
                self.kernels[kernel_id] = KernelEntry(scene_id, session)
            entry = self.kernels.get(kernel_id) if isinstance(kernel_id, str) else None
            if entry is None:
                raise InvalidInputError(
                    "kernel: not a kernel of this server (it ended, or was never made); omit "
                    "kernel to start a new one"
                )
            if entry.scene_id != scene_id:
                raise InvalidInputError("kernel: this kernel belongs to another scene_id")
            entry.used = now
            return kernel_id, entry

    def close_kernels(self) -> None:
        """End every kernel (the server stops)."""
        with self._lock:
            entries, self.kernels = list(self.kernels.values()), {}
        for entry in entries:
            entry.session.close()

    async def run(self, work: Any) -> Any:
        """``work()`` in a worker thread, at most :attr:`workers` at once."""
        if self._limiter is None:  # made inside the event loop, as anyio requires
            self._limiter = anyio.CapacityLimiter(max(1, self.workers))
        return await anyio.to_thread.run_sync(work, limiter=self._limiter)

    def load_inputs(self, images: list[str] | None, video: str | None, frames: int) -> list[Any]:
        """A call's images (or video frames) decoded, within the per-call bounds."""
        if (images is None) == (video is None):
            raise InvalidInputError("give either images (a list of paths) or video (a path)")
        if video is not None:
            return sample_video_frames(self.path(video), frames)
        if not images:
            raise InvalidInputError("images: give at least one image path")
        if len(images) > MAX_REQUEST_IMAGES:
            raise InvalidInputError(
                f"images: {len(images)} paths; at most {MAX_REQUEST_IMAGES} per call"
            )
        decoded, left = [], MAX_REQUEST_PIXELS
        for number, text in enumerate(images, start=1):
            path = self.path(text)
            if not path.is_file():
                raise InvalidInputError(f"{text}: no such image file")
            image = decode_image(path.read_bytes(), f"image {number}", max_pixels=left)
            left -= image.shape[0] * image.shape[1]
            decoded.append(image)
        return decoded

    def path(self, text: str) -> Path:
        """``text`` as a path inside one of the roots (relative paths: against the first)."""
        if not isinstance(text, str) or not text:
            raise InvalidInputError("a path must be non-empty text")
        for root in self.roots:
            try:
                return inside(root, text)
            except OutsideRootError:  # perhaps inside the next root; other problems are said
                continue
        roots = ", ".join(str(r) for r in self.roots)
        raise InvalidInputError(
            f"{text}: outside the allowed roots ({roots}); start think3d mcp with --root"
        )

    def add(self, scene_id: str, scene: Scene) -> str:
        with self._lock:
            self.scenes[scene_id] = scene
        return scene_id

    def get(self, scene_id: str) -> Scene:
        """The scene of ``scene_id``: made or opened by this server, else found in the
        reconstruction cache (where every reconstruction and every opened scene is stored, so
        that another ``think3d mcp`` process, e.g. a one-shot stdio client's, can use it).
        Blocking (it may read the cache): call it in a worker (:meth:`run`)."""
        scene = self.scenes.get(scene_id)
        if scene is None and isinstance(scene_id, str):
            try:
                scene = self.cache.get(scene_id)
            except InvalidInputError:  # not a digest: no cache entry can have that name
                scene = None
            if scene is not None:
                self.add(scene_id, scene)
        if scene is None:
            known = ", ".join(sorted(self.scenes)[:8]) or "none in this process"
            raise InvalidInputError(
                f"unknown scene id {echo(scene_id)}: not reconstructed or opened here, and not "
                f"in the reconstruction cache; call reconstruct or open_scene first (known: "
                f"{known})"
            )
        return scene

    def cached_ids(self) -> list[str]:
        """The scene ids the reconstruction cache holds (newest first)."""
        return [f.stem for f in self.cache.entries()]

    def session(self, scene_id: str, render_size: int = RENDER_SIZE) -> ToolSession:
        """The agent tools' state of a scene: its named points (P1, P2, ...) and the images
        drawn of it (captions count them across calls), for the server's life; no budget."""
        with self._lock:
            return self.sessions.setdefault(scene_id, ToolSession(size=render_size))

    def point_book(self, scene_id: str) -> PointBook:
        """The named points of a scene (P1, P2, ...), for the server's life."""
        return self.session(scene_id).points


def summary(scene_id: str, scene: Scene) -> dict[str, Any]:
    """What a client learns about a scene: its id, size, cameras and bounds."""
    low, high = scene.points.min(axis=0), scene.points.max(axis=0)
    return {
        "scene_id": scene_id,
        "cameras": scene.num_cameras,
        "points": scene.num_points,
        "bounds": {"min": low.round(4).tolist(), "max": high.round(4).tolist()},
        "camera_sizes": [[c.width, c.height] for c in scene.cameras],
        "backend": scene.source.get("backend"),
    }


class _Think3DServer(MCPServer):
    """The SDK's server with two of think3d's rules: the agent tools advertise the agent's own
    argument schemas (one definition: :class:`~think3d.agent.toolset.ToolSet`), and a failed
    call reads as the agent's one-line text (no "Error executing tool ..." prefix, no pydantic
    dump with its URL)."""

    async def list_tools(self) -> list[Any]:
        tools = await super().list_tools()
        for tool in tools:
            if tool.name in SPATIAL_TOOLS.names:
                tool.input_schema = agent_tool_schema(tool.name)
            elif tool.name == "run_python":
                tool.input_schema = agent_tool_schema(tool.name, CODE_TOOLS)
                tool.input_schema["properties"]["kernel"] = {
                    "type": "string",
                    "description": "The kernel id an earlier call returned (its variables "
                    "persist); omit to start a new kernel.",
                }
        return tools

    async def call_tool(self, name: str, arguments: dict[str, Any], context: Any = None) -> Any:
        try:
            return await super().call_tool(name, arguments, context)
        except UnexpectedToolError:
            raise  # a crash: the SDK logs it and answers without its text
        except MCPToolError as exc:
            return _error_result(_one_line(exc))


def agent_tool_schema(name: ToolName, tools: ToolSet = SPATIAL_TOOLS) -> dict[str, Any]:
    """An agent tool's MCP input schema: the agent's argument schema for any scene (the
    camera bound is the scene's: see scene_info) with the ``scene_id`` first."""
    schema = tools.parameters(name, None)
    return {
        **schema,
        "properties": {
            "scene_id": {"type": "string", "description": "From reconstruct or open_scene."},
            **schema["properties"],
        },
        "required": ["scene_id", *schema["required"]],
    }


def _one_line(exc: MCPToolError) -> str:
    """What a client reads of a failed call: our own message, or the arguments the SDK's
    validation refused, by name (never the values or pydantic's help URL)."""
    cause = exc.__cause__
    if isinstance(cause, ValidationError):
        fields = sorted({".".join(str(p) for p in e["loc"]) for e in cause.errors()})
        return f"Error: invalid argument(s) {', '.join(fields)}; see the tool's input schema."
    return str(cause) if cause is not None and str(cause) else str(exc)


def _png_content(png: bytes) -> ImageContent:
    return ImageContent(type="image", data=base64.b64encode(png).decode(), mime_type="image/png")


def _error_result(message: str) -> CallToolResult:
    return CallToolResult(content=[TextContent(type="text", text=message)], is_error=True)


def build_mcp_server(store: SceneStore, render_size: int = RENDER_SIZE) -> MCPServer:
    """The MCP server over ``store``."""
    server = _Think3DServer(
        name="think3d",
        log_level="WARNING",  # the SDK configures logging; INFO would log every request
        instructions=(
            "Reconstruct a scene once from a few photos or a video (reconstruct, or open_scene "
            "for a saved .npz), then render novel views of it with render_view to reason about "
            "space. " + " ".join(RENDER_VIEW.sentences()) + " Geometry from the same "
            "reconstruction: camera_pose (one camera seen from another), locate (point into an "
            "input image, 0-1000 coordinates, to get a named 3D point P1, P2, ...), measure "
            "(distance and direction between points and cameras) and top_down_map."
        ),
    )

    async def run_tool(work: Any) -> Any:
        """``work()`` in a worker (:meth:`SceneStore.run`); what it refuses (bad input, a file
        it cannot read) is the tool's one-line error: the one error path of every tool."""
        try:
            return await store.run(work)
        except (Think3DError, OSError) as exc:
            raise MCPToolError(str(exc)) from None

    @server.tool()
    async def reconstruct(
        ctx: Context,
        images: list[str] | None = None,
        video: str | None = None,
        frames: int = 7,
        backend: str | None = None,
    ) -> dict[str, Any]:
        """Reconstruct a 3D scene (colored points and one camera per image) from image files in
        camera order, or from `frames` frames of a video. Returns a scene_id for render_view.
        Backends: pi3 (the paper's), da3 (fast on CPU) or colmap; default: the server's
        (THINK3D_BACKEND, else pi3). Cached: same inputs are free.
        """
        from think3d.recon import reconstruct as run_reconstruction

        # Called from the worker thread; the SDK's report is a coroutine of the event loop's.
        def progress(stage: str) -> None:
            done = STAGES.index(stage) + 1 if stage in STAGES else 0
            anyio.from_thread.run(ctx.report_progress, done, len(STAGES), stage)

        def work() -> Any:
            # Decoding, building the backend (weights, perhaps the hub) and reconstructing
            # all block: none of it on the event loop.
            inputs = store.load_inputs(images, video, frames)
            options = BackendOptions(name=backend or default_backend(), threads=store.threads)
            reconstructor = store.backends.get(options)
            return run_reconstruction(inputs, reconstructor, progress=progress)

        result = await run_tool(work)
        store.add(result.key, result.scene)
        return {**summary(result.key, result.scene), "cache_hit": result.cache_hit}

    @server.tool()
    async def open_scene(path: str) -> dict[str, Any]:
        """Open a scene file (.npz written by think3d reconstruct or demo-scene) and return its
        scene_id for render_view."""

        def work() -> tuple[str, Scene]:
            file = store.path(path)
            scene = load_scene(file)
            # The file's content address: reopening the same file (or a copy) gives the same id.
            scene_id = hashlib.sha256(file.read_bytes()).hexdigest()
            # Kept in the reconstruction cache under that id, so that another think3d mcp
            # process (a one-shot stdio client starts one per call) finds it.
            if store.cache.get(scene_id) is None:
                store.cache.put(scene_id, scene)
            return scene_id, scene

        scene_id, scene = await run_tool(work)
        return summary(store.add(scene_id, scene), scene)

    async def scene_of(scene_id: Any) -> Scene:
        """The scene an agent tool's ``scene_id`` names (read in a worker)."""
        if not isinstance(scene_id, str):
            raise MCPToolError("Error: scene_id must be the text reconstruct or open_scene gave")
        scene: Scene = await run_tool(lambda: store.get(scene_id))
        return scene

    async def agent_tool(scene_id: Any, name: ToolName, arguments: dict[str, Any]) -> Any:
        """One call of an agent tool, on the agent's one path (ToolSet.call). The caption or
        sentence as text (after the image of render_view and top_down_map), a spatial tool's
        JSON object as the structured content."""
        scene = await scene_of(scene_id)
        given = {key: value for key, value in arguments.items() if value is not None}
        session = store.session(scene_id, render_size)

        def work() -> tuple[Any, bytes | None]:
            with store.tool_lock:  # named points and images are numbered in call order
                outcome = SPATIAL_TOOLS.call(
                    name, given, session, num_cameras=scene.num_cameras, scene=scene
                )
            output = outcome.output
            # PNG, not JPEG as for the agent: an MCP client may show or keep the image, and
            # the render's exact pixels (think3d render gives the same) are worth the bytes.
            if output is None or output.image is None:
                return outcome, None
            return outcome, encode_image(output.image, "png")

        outcome, image = await store.run(work)
        if outcome.output is None:
            raise MCPToolError(outcome.text)
        text, checked = outcome.text, outcome.output.args
        if isinstance(checked, RenderArgs):
            pose = (
                f"camera={checked.camera} mode={checked.mode} azimuth={checked.azimuth:g} "
                f"elevation={checked.elevation:g}"
            )
            text = f"{text} [{pose}; scene {scene_id[:12]}]"
        content: list[Any] = [TextContent(type="text", text=text)]
        if image is not None:
            content.insert(0, _png_content(image))
        return CallToolResult(content=content, structured_content=outcome.output.data)

    for tool in SPATIAL_TOOLS.tools:
        server.tool(name=tool.name, description=tool.description + _SCENE_ID)(
            mcp_function(tool, agent_tool)
        )

    @server.tool(
        description=CODE_TOOLS.description("run_python")
        + _SCENE_ID
        + " The result's structured content names the kernel; pass it back as kernel to go on "
        "in the same kernel."
    )
    async def run_python(
        scene_id: Any = None, code: Any = None, kernel: Any = None
    ) -> CallToolResult:
        scene = await scene_of(scene_id)
        kernel_id, entry = await run_tool(lambda: store.kernel(kernel, scene_id, scene))

        def work() -> tuple[Any, list[tuple[bytes, str]]]:
            with entry.lock:  # one cell at a time per kernel; other tools go on meanwhile
                outcome = CODE_TOOLS.call(
                    "run_python", {"code": code}, entry.session,
                    num_cameras=scene.num_cameras, scene=scene,
                )  # fmt: skip
            shown = outcome.output.shown if outcome.output is not None else ()
            return outcome, [(encode_image(image, "png"), caption) for image, caption in shown]

        outcome, shown = await store.run(work)
        if outcome.output is None:
            raise MCPToolError(outcome.text)
        content: list[Any] = [TextContent(type="text", text=outcome.text)]
        for png, caption in shown:
            content += [_png_content(png), TextContent(type="text", text=caption)]
        data = {"kernel": kernel_id, **(outcome.output.data or {})}
        return CallToolResult(content=content, structured_content=data)

    @server.tool()
    async def scene_info(scene_id: str) -> dict[str, Any]:
        """Cameras, point count and bounds of a scene (also one another think3d process made:
        scenes are found in the reconstruction cache)."""
        return summary(scene_id, await run_tool(lambda: store.get(scene_id)))

    @server.tool()
    async def list_scenes() -> list[dict[str, Any]]:
        """The scenes of this session (with their size and bounds), then the scene ids the
        reconstruction cache holds from earlier sessions (usable in every tool)."""

        def work() -> list[dict[str, Any]]:
            loaded = [summary(k, v) for k, v in sorted(store.scenes.items())]
            cached = [
                {"scene_id": key, "cached": True}
                for key in store.cached_ids()
                if key not in store.scenes
            ]
            return loaded + cached

        return await store.run(work)

    return server


def mcp_function(tool: Tool, call: Any) -> Any:
    """An agent tool as an MCP tool function: ``scene_id`` and then the tool's parameters,
    each typed ``Any`` with the default ``None`` (the agent's validator checks them and says
    what is wrong in its own words; the advertised schema is the agent's,
    :meth:`_Think3DServer.list_tools`); ``call(scene_id, name, arguments)`` runs it."""
    names = ["scene_id", *(p.name for p in tool.signature())]
    signature = inspect.Signature(
        [
            inspect.Parameter(n, inspect.Parameter.KEYWORD_ONLY, default=None, annotation=Any)
            for n in names
        ],
        return_annotation=CallToolResult,
    )

    async def function(**given: Any) -> CallToolResult:
        arguments = {key: value for key, value in given.items() if key != "scene_id"}
        result: CallToolResult = await call(given.get("scene_id"), tool.name, arguments)
        return result

    # The SDK builds its argument model from the signature (inspect.signature reads this).
    function.__signature__ = signature  # type: ignore[attr-defined]
    function.__name__ = function.__qualname__ = tool.name
    function.__annotations__ = {n: Any for n in names} | {"return": CallToolResult}
    return function


def default_roots(roots: Sequence[str | os.PathLike[str]] | None) -> list[Path]:
    """The roots a client's paths must lie in: the given ones, else the working directory."""
    return [Path(r).resolve() for r in roots] if roots else [Path.cwd().resolve()]


def bearer_guard(app: Any, token: str) -> Any:
    """An ASGI wrapper that answers 401 to HTTP requests without ``Authorization: Bearer
    <token>`` (lifespan and other scopes pass through)."""
    expected = f"Bearer {token}".encode()

    async def guarded(scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] == "http":
            headers = dict(scope.get("headers") or [])
            if not hmac.compare_digest(headers.get(b"authorization", b""), expected):
                await send(
                    {
                        "type": "http.response.start",
                        "status": 401,
                        "headers": [
                            (b"content-type", b"text/plain"),
                            (b"www-authenticate", b"Bearer"),
                        ],
                    }
                )
                await send({"type": "http.response.body", "body": b"missing or wrong bearer token"})
                return
        await app(scope, receive, send)

    return guarded


# -- transports: what the SDK leaves unanswered or logs as a crash -------------------------------

_INVALID_REQUEST, _PARSE_ERROR, _INVALID_PARAMS = -32600, -32700, -32602


def malformed_request_reply(line: str) -> dict[str, Any] | None:
    """The JSON-RPC error reply for a line the SDK would drop without an answer (it validates
    each line and, on failure, logs and moves on: the client then waits forever), else
    ``None`` (the line goes to the SDK).

    * not JSON: -32700, ``id`` null; JSON that is not one object: -32600, ``id`` null;
    * a request (it has an ``id`` and a ``method``) whose ``params`` is not an object:
      -32602 with its ``id``; one whose ``id`` is not a string or an integer (the SDK takes
      it for a notification): -32600, ``id`` null; any other request the SDK's own
      validation refuses: -32600 with its ``id``;
    * a notification (no ``id``) is never answered, as JSON-RPC says.
    """
    from think3d._json import parse_json

    if not line.strip():
        return None
    return _reply_to(*parse_json(line))


def _reply_to(value: Any, problem: str | None) -> dict[str, Any] | None:
    """:func:`malformed_request_reply` of a line already parsed (``parse_json``'s result)."""
    from mcp_types import jsonrpc_message_adapter

    if problem is not None:
        return _rpc_error(None, _PARSE_ERROR, f"Parse error: the line is not JSON ({problem})")
    if not isinstance(value, dict):
        return _rpc_error(None, _INVALID_REQUEST, "Invalid Request: a message is one JSON object")
    request_id = value.get("id")
    valid_id = isinstance(request_id, str) or (
        isinstance(request_id, int) and not isinstance(request_id, bool)
    )
    if "params" in value and not isinstance(value["params"], dict) and "method" in value:
        if "id" not in value:
            return None  # a notification: never answered
        return _rpc_error(
            request_id if valid_id else None, _INVALID_PARAMS,
            "Invalid params: params must be an object (named parameters)",
        )  # fmt: skip
    if "id" in value and "method" in value and not valid_id:
        # The SDK would read it as a notification (never answered): the client waits forever.
        return _rpc_error(
            None, _INVALID_REQUEST, "Invalid Request: id must be a string or an integer"
        )
    try:
        jsonrpc_message_adapter.validate_python(value, by_name=False)
    except ValueError:  # pydantic's ValidationError
        if "result" in value or "error" in value:
            return None  # a reply of the client's that the SDK refuses: nothing to answer
        if "method" in value and "id" not in value:
            return None  # a notification
        return _rpc_error(request_id if valid_id else None, _INVALID_REQUEST,
                          "Invalid Request: not a JSON-RPC 2.0 request")  # fmt: skip
    return None


def _rpc_error(request_id: Any, code: int, message: str) -> dict[str, Any]:
    return {"jsonrpc": "2.0", "id": request_id, "error": {"code": code, "message": message}}


class _CheckedLines:
    """The client's lines for the SDK, minus the malformed requests, which are answered here
    (:func:`malformed_request_reply`) through ``stdout``, a line at a time."""

    def __init__(self, source: Any, stdout: "_LineWriter") -> None:
        self.source, self.stdout = source, stdout

    def __aiter__(self) -> Any:
        return self._lines()

    async def _lines(self) -> Any:
        import json

        from think3d._json import parse_json

        async for line in self.source:
            if not line.strip():
                yield line
                continue
            value, problem = parse_json(line)  # once, for the check and for a rewrite
            reply = _reply_to(value, problem)
            if reply is None:
                if "\\u" in line:
                    # The SDK's parser refuses a lone surrogate escape (legal JSON) and drops
                    # the request unanswered: it gets the line as our reader read it
                    # (surrogates as U+FFFD, see think3d._json.parse_json).
                    line = json.dumps(value) + "\n"
                yield line
            else:
                await self.stdout.write(json.dumps(reply) + "\n")
                await self.stdout.flush()


class _LineWriter:
    """stdout for the SDK's writer and for :class:`_CheckedLines`: each ``write`` (one whole
    line) under one lock, so that two replies never interleave."""

    def __init__(self, target: Any) -> None:
        self.target = target
        self.lock = anyio.Lock()

    async def write(self, text: str) -> None:
        async with self.lock:
            await self.target.write(text)

    async def flush(self) -> None:
        async with self.lock:
            await self.target.flush()


async def run_stdio(server: MCPServer) -> None:
    """Serve ``server`` over stdin/stdout as the SDK does (``server.run("stdio")``), with every
    malformed request answered (:func:`malformed_request_reply`). The SDK's own guard of the
    standard descriptors (stray output of a handler never reaches the wire) stays on."""
    import sys
    from contextlib import ExitStack
    from io import TextIOWrapper

    from mcp.server import stdio

    with ExitStack() as restore:
        claim = getattr(stdio, "_claim_fd", None)  # mcp 2.3 (pinned); absent: in place
        if claim is not None:
            stdin_buffer, undo_in = claim(0, sys.stdin, "rb", stdio._open_stdin_diversion)
            stdout_buffer, undo_out = claim(1, sys.stdout, "wb", stdio._open_stdout_diversion)
            for undo in (undo_in, undo_out):
                if undo is not None:
                    restore.callback(undo)
        else:
            stdin_buffer, stdout_buffer = sys.stdin.buffer, sys.stdout.buffer
        stdin = anyio.wrap_file(TextIOWrapper(stdin_buffer, encoding="utf-8", errors="replace"))
        stdout = _LineWriter(anyio.wrap_file(TextIOWrapper(stdout_buffer, encoding="utf-8")))
        lines = _CheckedLines(stdin, stdout)
        async with stdio.stdio_server(lines, stdout) as (read_stream, write_stream):  # type: ignore[arg-type]
            lowlevel = server._lowlevel_server
            await lowlevel.run(read_stream, write_stream, lowlevel.create_initialization_options())


def whole_bodies(app: Any, max_bytes: int = DEFAULT_MAX_REQUEST_BODY_SIZE) -> Any:
    """An ASGI wrapper that reads each POST body whole before ``app`` sees it: a client that
    drops its connection mid-body is let go with a debug line (the SDK logged a traceback per
    such client), and a body over ``max_bytes`` (the SDK's own limit, 4 MiB: MCP calls name
    files, they do not carry them) is answered 413 once it passes it. The rest of such a body
    is read and dropped first (up to :data:`DRAINED_BODY_FACTOR` times the limit): the server
    reads nothing after its response, and a connection closed with unread bytes is reset, so
    the client would see a reset instead of the 413."""
    import logging

    logger = logging.getLogger(__name__)

    async def wrapped(scope: dict[str, Any], receive: Any, send: Any) -> None:
        if scope["type"] != "http" or scope.get("method") != "POST":
            await app(scope, receive, send)
            return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                logger.debug("an MCP client disconnected before sending its whole request")
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > max_bytes:
                await _drain(receive, message, DRAINED_BODY_FACTOR * max_bytes - size)
                await _plain_response(send, 413, b"the body is too large")
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        replayed = False

        async def replay() -> dict[str, Any]:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()  # then what the client does next (a disconnect)

        await app(scope, replay, send)

    return wrapped


DRAINED_BODY_FACTOR = 8
"""How much of an oversized body is read before its 413 (times the limit); past it, the 413
is sent at once and the connection closed as it stands."""


async def _drain(receive: Any, message: dict[str, Any], budget: int) -> None:
    """Read and drop the rest of a request body, at most ``budget`` more bytes."""
    while message.get("more_body", False) and budget > 0:
        message = await receive()
        if message["type"] == "http.disconnect":
            return
        budget -= len(message.get("body", b""))


async def _plain_response(send: Any, status: int, text: bytes) -> None:
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"text/plain")]})  # fmt: skip
    await send({"type": "http.response.body", "body": text})
