"""One episode's Python kernel, from think3d's side: started once (in the sandbox), given the
scene once, then one cell at a time; killed at the episode's end.

Everything the kernel writes is untrusted: think3d reads it in bounded frames, with a deadline
per cell, and never blocks on it. A cell past its wall-clock limit, a kernel that dies (a
memory or process limit, a crash) or one that sends what is not a frame is killed; the next
cell starts a fresh kernel, and the result says that the state is gone. While a cell runs, its
tool calls and ``show`` images are answered by the callbacks given to :meth:`Kernel.run`.
"""

from __future__ import annotations

import base64
import contextlib
import json
import logging
import os
import selectors
import shutil
import signal
import struct
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from think3d.errors import InvalidInputError, MissingDependencyError, Think3DError
from think3d.geometry import gravity_up
from think3d.sandbox.bubblewrap import (
    KernelLimits,
    PidsCgroup,
    SandboxName,
    kernel_command,
    pids_cgroup,
)
from think3d.sandbox.seccomp import filter_program
from think3d.scene import Scene

__all__ = ["MAX_FRAME_BYTES", "CellResult", "Kernel", "KernelError", "check_sandbox"]

logger = logging.getLogger(__name__)

MAX_FRAME_BYTES = 24 * 1024**2
"""The largest message a kernel may send (a shown 2,048² image, base64, and its JSON fit)."""
MAX_SHOWN_SIDE = 2048
"""The longest side of an image a cell may show."""
START_SECONDS = 30.0

ToolCall = Callable[[str, dict[str, Any]], dict[str, Any]]
"""``(tool, arguments) → the tool's JSON object`` (``"image"``: an array), or raises
:class:`~think3d.errors.InvalidInputError` with the text the cell's code receives."""
Show = Callable[[np.ndarray, str], str | None]
"""``(image, caption) → None`` when shown, else the refusal the cell's code receives."""


class KernelError(Think3DError):
    """The kernel could not be started (the sandbox refused, the interpreter failed)."""


@dataclass(frozen=True)
class CellResult:
    """What one cell gave: ``output`` (printed text), ``value`` (its last expression's
    ``repr``), ``error`` (the traceback of its own code, or what stopped it), ``cut`` (output
    was cut at the bound), ``restarted`` (the kernel was killed: its state is gone) and the
    images it showed, with their captions."""

    output: str = ""
    value: str | None = None
    error: str | None = None
    cut: bool = False
    restarted: bool = False
    images: tuple[tuple[np.ndarray, str], ...] = field(default=())


class Kernel:
    """A kernel over ``scene``.

    Args:
        scene: the episode's scene (written once, read-only in the sandbox).
        images: the input images, in camera order (``scene.cameras[k].image``).
        sandbox: ``"bubblewrap"`` (default) or ``"none"`` (a plain subprocess, for code the
            user trusts).
        limits: resource limits per kernel and the wall-clock limit per cell.
        tools: the names of the tool functions the kernel offers (answered by ``on_call``).
    """

    def __init__(
        self,
        scene: Scene,
        images: Sequence[np.ndarray] = (),
        *,
        sandbox: SandboxName = "bubblewrap",
        limits: KernelLimits | None = None,
        tools: tuple[str, ...] = (),
    ) -> None:
        if sandbox not in ("bubblewrap", "none"):
            raise InvalidInputError(f"sandbox: {sandbox!r}; use 'bubblewrap' or 'none'")
        self.sandbox = sandbox
        self.limits = limits or KernelLimits()
        self.tools = tools
        self._scene = scene
        self._images = tuple(images)
        self._folder: Path | None = None
        self._process: subprocess.Popen[bytes] | None = None
        self._cgroup: PidsCgroup | None = None
        self._requests = -1  # our end of the kernel's input
        self._replies = -1  # our end of its output
        self._buffer = b""

    # ---- life -------------------------------------------------------------------------

    def start(self) -> None:
        """Start the kernel (done by the first :meth:`run` when not called).

        Raises:
            KernelError: the sandbox or the interpreter did not start (the message says why
                and what to do).
        """
        if self._process is not None:
            return
        if self.sandbox == "none":
            logger.warning(
                "run_python: --code-sandbox none: the model's code runs unsandboxed, with your "
                "permissions (use it for code you trust)"
            )
        if self._folder is None:
            self._folder = Path(tempfile.mkdtemp(prefix="think3d-kernel-"))
            _write_scene(self._scene, self._images, self._folder / "scene.npz")
        requests_read, requests_write = os.pipe()
        replies_read, replies_write = os.pipe()
        seccomp_read = -1
        passed = [requests_read, replies_write]
        try:
            if self.sandbox == "bubblewrap":
                seccomp_read = _filter_fd()
                passed.append(seccomp_read)
                self._cgroup = None
                if os.geteuid() == 0:
                    # As root RLIMIT_NPROC binds nothing: a pids cgroup holds the count.
                    self._cgroup = pids_cgroup(self.limits.processes)
                    if self._cgroup is None:
                        raise KernelError(
                            "run_python: think3d runs as root and no pids cgroup can be made "
                            "(a writable cgroupfs with the pids controller), so a kernel's "
                            "processes cannot be limited; run think3d as another user"
                        )
            settings = {
                "scene": "/scene/scene.npz"
                if self.sandbox == "bubblewrap"
                else str(self._folder / "scene.npz"),
                "limits": self.limits.rlimits(),
                "tools": list(self.tools),
                "requests": requests_read,
                "replies": replies_write,
            }
            command = kernel_command(
                self.sandbox,
                self._folder,
                json.dumps(settings),
                self.limits,
                seccomp_read if seccomp_read >= 0 else None,
                self._cgroup,
            )
            self._process = subprocess.Popen(
                command,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.PIPE,
                pass_fds=passed,
                env={"PATH": "/usr/bin:/bin"},  # nothing of ours, not even bwrap's own
                start_new_session=True,
                cwd=str(self._folder),
            )
        except (OSError, MissingDependencyError) as exc:
            for fd in (requests_read, requests_write, replies_read, replies_write):
                os.close(fd)
            self._remove_cgroup()
            raise KernelError(f"run_python: the kernel could not start ({exc})") from None
        finally:
            if seccomp_read >= 0:
                os.close(seccomp_read)
        os.close(requests_read)
        os.close(replies_write)
        self._requests, self._replies = requests_write, replies_read
        os.set_blocking(self._replies, False)
        self._buffer = b""
        try:
            ready = self._receive(time.monotonic() + START_SECONDS)
        except _KernelGone:
            ready = None
        if ready != {"ready": True}:
            detail = self._stderr_tail()
            self.stop()
            raise KernelError(
                "run_python: the sandboxed kernel did not start"
                + (f" ({detail})" if detail else "")
                + "; where user namespaces are refused, bubblewrap cannot run (--code-sandbox "
                "none runs code unsandboxed, for code you trust)"
            )

    def stop(self) -> None:
        """Kill the kernel and everything it started; the scene file stays for a restart."""
        process, self._process = self._process, None
        if process is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGKILL)
            process.wait()
            if process.stderr is not None:
                process.stderr.close()
        for fd in (self._requests, self._replies):
            if fd >= 0:
                os.close(fd)
        self._requests = self._replies = -1
        self._remove_cgroup()

    def close(self) -> None:
        """:meth:`stop`, and remove the scene file: the episode is over."""
        self.stop()
        if self._folder is not None:
            shutil.rmtree(self._folder, ignore_errors=True)
            self._folder = None

    def __enter__(self) -> Kernel:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- cells --------------------------------------------------------------------------

    def run(
        self,
        code: str,
        on_call: ToolCall | None = None,
        on_show: Show | None = None,
    ) -> CellResult:
        """Run one cell; never raises for what the cell does (its errors, a limit it hits,
        a kernel it kills are the result's ``error``)."""
        restarted = self._process is None and self._folder is not None
        self.start()
        deadline = time.monotonic() + self.limits.cell_seconds
        images: list[tuple[np.ndarray, str]] = []
        try:
            self._send({"cell": code})
            while True:
                message = self._receive(deadline)
                if message is None:
                    return self._killed(
                        f"the cell ran past its limit of {self.limits.cell_seconds:g} s",
                        images,
                    )
                if "done" in message:
                    return _cell_result(message["done"], restarted, images)
                if "call" in message:
                    self._send(_answer_call(message, on_call))
                elif "show" in message:
                    self._send(_answer_show(message, on_show, images))
                else:
                    return self._killed("the kernel sent a message think3d does not read", images)
        except _KernelGone as gone:
            return self._killed(str(gone), images)

    def _killed(self, why: str, images: list[tuple[np.ndarray, str]]) -> CellResult:
        self.stop()
        return CellResult(
            error=f"{why}; the kernel was restarted and its state (variables, imports) is gone",
            restarted=True,
            images=tuple(images),
        )

    # ---- framing ------------------------------------------------------------------------

    def _send(self, message: dict[str, Any]) -> None:
        data = json.dumps(message).encode()
        try:
            _write_all(self._requests, struct.pack(">I", len(data)) + data)
        except OSError:
            raise _KernelGone("the kernel stopped") from None

    def _receive(self, deadline: float) -> dict[str, Any] | None:
        """The next frame, or ``None`` past ``deadline``; at most :data:`MAX_FRAME_BYTES`."""
        with selectors.DefaultSelector() as selector:
            selector.register(self._replies, selectors.EVENT_READ)
            while True:
                frame = self._frame()
                if frame is not None:
                    return frame
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                if not selector.select(timeout=left):
                    continue
                try:
                    chunk = os.read(self._replies, 1 << 20)
                except BlockingIOError:
                    continue
                if not chunk:
                    raise _KernelGone(self._why_gone())
                self._buffer += chunk

    def _frame(self) -> dict[str, Any] | None:
        if len(self._buffer) < 4:
            return None
        (length,) = struct.unpack(">I", self._buffer[:4])
        if length > MAX_FRAME_BYTES:
            raise _KernelGone(f"the kernel sent a message of {length:,} bytes")
        if len(self._buffer) < 4 + length:
            return None
        data, self._buffer = self._buffer[4 : 4 + length], self._buffer[4 + length :]
        try:
            message = json.loads(data)
        except ValueError:
            raise _KernelGone("the kernel sent a message that is not JSON") from None
        if not isinstance(message, dict):
            raise _KernelGone("the kernel sent a message that is not an object")
        return message

    def _why_gone(self) -> str:
        process = self._process
        code = process.poll() if process is not None else None
        if code is not None and code < 0:
            name = signal.Signals(-code).name
            if name == "SIGXCPU":
                return "the kernel used up its CPU time"
            return f"the kernel was killed ({name}: a resource limit, or it crashed)"
        return "the kernel stopped" + (f" (exit status {code})" if code is not None else "")

    def _stderr_tail(self) -> str:
        process = self._process
        if process is None or process.stderr is None:
            return ""
        try:
            process.kill()
            _, error = process.communicate(timeout=5)
        except (OSError, subprocess.SubprocessError):
            return ""
        return error.decode(errors="replace").strip()[-300:]

    def _remove_cgroup(self) -> None:
        if self._cgroup is not None:
            self._cgroup.remove()
            self._cgroup = None


def check_sandbox(sandbox: SandboxName) -> None:
    """Start and stop a kernel over a one-point scene: where ``sandbox`` cannot run here, the
    :class:`KernelError` says why now (``run_python`` is refused at start, not mid-episode)."""
    from think3d.scene import Camera

    camera = Camera(K=np.diag([10.0, 10.0, 1.0]), R=np.eye(3), t=np.zeros(3), width=8, height=8)
    scene = Scene(
        points=np.array([[0.0, 0.0, 1.0]], np.float32),
        colors=np.zeros((1, 3), np.uint8),
        cameras=(camera,),
    )
    with Kernel(scene, sandbox=sandbox, limits=KernelLimits(cell_seconds=10)) as kernel:
        kernel.start()


class _KernelGone(Exception):
    """The kernel stopped talking (it died, or sent what is not a frame)."""


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def _filter_fd() -> int:
    """A pipe's read end holding the compiled seccomp filter (bubblewrap reads it once)."""
    program = filter_program()
    read, write = os.pipe()
    try:
        _write_all(write, program)  # a few hundred bytes: fits in the pipe's buffer
    finally:
        os.close(write)
    return read


def _write_scene(scene: Scene, images: Sequence[np.ndarray], path: Path) -> None:
    """The scene as the kernel reads it: plain arrays (points, colors, K, c2w, image sizes,
    gravity up, the input images), never pickled."""
    arrays: dict[str, Any] = {  # Any: numpy's stubs reserve allow_pickle among **kwds
        f"image_{k}": np.asarray(image) for k, image in enumerate(images, start=1)
    }
    arrays.update(
        points=scene.points,
        colors=scene.colors,
        K=np.stack([camera.K for camera in scene.cameras]),
        c2w=np.stack([camera.c2w for camera in scene.cameras]),
        image_size=np.asarray([[c.width, c.height] for c in scene.cameras], dtype=np.int32),
        gravity_up=gravity_up(scene),
    )
    np.savez(path, **arrays)


def _encode_array(image: np.ndarray) -> dict[str, Any]:
    image = np.ascontiguousarray(image)
    return {
        "shape": list(image.shape),
        "dtype": str(image.dtype),
        "data": base64.b64encode(image.tobytes()).decode(),
    }


def _decode_image(value: Any) -> np.ndarray | None:
    """A shown image from the kernel: ``H x W x 3`` uint8 within the frame, else ``None``."""
    if not isinstance(value, dict):
        return None
    shape, data = value.get("shape"), value.get("data")
    if (
        value.get("dtype") != "uint8"
        or not isinstance(shape, list)
        or len(shape) != 3
        or not all(isinstance(n, int) and 0 < n <= MAX_SHOWN_SIDE for n in shape[:2])
        or shape[2] != 3
        or not isinstance(data, str)
    ):
        return None
    try:
        raw = base64.b64decode(data, validate=True)
    except ValueError:
        return None
    if len(raw) != shape[0] * shape[1] * 3:
        return None
    return np.frombuffer(raw, dtype=np.uint8).reshape(shape).copy()


def _answer_call(message: dict[str, Any], on_call: ToolCall | None) -> dict[str, Any]:
    name, arguments = message.get("call"), message.get("arguments")
    if on_call is None or not isinstance(name, str) or not isinstance(arguments, dict):
        return {"error": "tool calls are not available in this kernel"}
    try:
        result = on_call(name, arguments)
    except InvalidInputError as exc:
        return {"error": str(exc)}
    if isinstance(result.get("image"), np.ndarray):
        result = {**result, "image": _encode_array(result["image"])}
    return {"result": result}


def _answer_show(
    message: dict[str, Any], on_show: Show | None, images: list[tuple[np.ndarray, str]]
) -> dict[str, Any]:
    image = _decode_image(message.get("show"))
    caption = message.get("caption")
    if image is None or not isinstance(caption, str):
        return {
            "error": f"show() takes an H x W x 3 uint8 image of at most {MAX_SHOWN_SIDE} pixels "
            "a side"
        }
    caption = caption[:200]
    refused = on_show(image, caption) if on_show is not None else None
    if refused is not None:
        return {"error": refused}
    images.append((image, caption))
    return {"shown": True}


def _cell_result(done: Any, restarted: bool, images: list[tuple[np.ndarray, str]]) -> CellResult:
    if not isinstance(done, dict):
        return CellResult(error="the kernel sent a result think3d does not read")

    def text(key: str) -> str | None:
        value = done.get(key)
        return value[:8000] if isinstance(value, str) else None

    return CellResult(
        output=text("output") or "",
        value=text("value"),
        error=text("error"),
        cut=bool(done.get("cut")),
        restarted=restarted,
        images=tuple(images),
    )
