"""The kernel: the program that runs model-written cells, inside the sandbox.

It is a script, not a module of the package: it imports only the standard library and NumPy
(the sandbox holds nothing else), and is started as ``python -I main.py SETTINGS_JSON``: the
scene file, the resource limits, the tools' names and the two file descriptors it talks to
think3d over (requests in, replies out), with length-framed JSON (4-byte big-endian length,
then UTF-8). File descriptors 0, 1 and 2 are ``/dev/null``: what a cell prints is captured,
bounded, and returned with the cell's result.

Per cell: ``{"cell": code}`` in; while it runs, ``{"call": tool, "arguments": {...}}`` or
``{"show": image, "caption": text}`` out, each answered by think3d before the cell goes on;
then ``{"done": {"output", "value", "error", "cut"}}`` out.
"""

import ast
import base64
import io
import json
import os
import resource
import struct
import sys
import traceback
import types

REQUESTS, REPLIES = -1, -1  # set from the settings by main()
OUTPUT_CHARS = 4000  # printed text plus the last expression's repr, per cell
MAX_SHOWN_SIDE = 2048  # think3d's own bound (kernel.py), said before anything is sent
CELL_FILE = "<cell>"


def read_exactly(fd, count):
    data = b""
    while len(data) < count:
        chunk = os.read(fd, count - len(data))
        if not chunk:
            raise EOFError("think3d closed the kernel's input")
        data += chunk
    return data


def receive():
    (length,) = struct.unpack(">I", read_exactly(REQUESTS, 4))
    return json.loads(read_exactly(REQUESTS, length))


def send(message):
    data = json.dumps(message).encode()
    os.write(REPLIES, struct.pack(">I", len(data)))
    view = memoryview(data)
    while view:
        written = os.write(REPLIES, view)
        view = view[written:]


def encode_array(image):
    image = __import__("numpy").ascontiguousarray(image)
    return {
        "shape": list(image.shape),
        "dtype": str(image.dtype),
        "data": base64.b64encode(image.tobytes()).decode(),
    }


def decode_array(value):
    np = __import__("numpy")
    data = base64.b64decode(value["data"])
    return np.frombuffer(data, dtype=value["dtype"]).reshape(value["shape"]).copy()


class BoundedText(io.TextIOBase):
    """What a cell prints, kept up to a bound (the rest counted, not stored)."""

    def __init__(self, limit):
        self.parts, self.kept, self.limit, self.dropped = [], 0, limit, 0

    def write(self, text):
        text = str(text)
        room = self.limit - self.kept
        if room > 0:
            self.parts.append(text[:room])
            self.kept += min(room, len(text))
        self.dropped += max(0, len(text) - max(room, 0))
        return len(text)

    def text(self):
        return "".join(self.parts)


class ToolError(Exception):
    """A tool call of a cell that think3d refused (its message is think3d's)."""


def tool_function(name):
    def call(*args, **arguments):
        if args:
            raise TypeError(f"{name}() takes keyword arguments only, as the tool call does")
        send({"call": name, "arguments": arguments})
        reply = receive()
        if "error" in reply:
            raise ToolError(reply["error"])
        result = reply["result"]
        if isinstance(result, dict) and isinstance(result.get("image"), dict):
            result["image"] = decode_array(result["image"])
        return result

    call.__name__ = call.__qualname__ = name
    return call


def show(image, caption=""):
    """Return an image to the model (it counts against the render budget K)."""
    np = __import__("numpy")
    array = np.asarray(image)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] != 3:
        raise ValueError("show() takes an H x W x 3 uint8 array")
    if max(array.shape[:2]) > MAX_SHOWN_SIDE or min(array.shape[:2]) < 1:
        raise ValueError(f"show() takes images of 1 to {MAX_SHOWN_SIDE} pixels a side")
    send({"show": encode_array(array), "caption": str(caption)})
    reply = receive()
    if "error" in reply:
        raise ToolError(reply["error"])
    return None


def load_scene(path):
    np = __import__("numpy")
    with np.load(path, allow_pickle=False) as data:
        cameras = {}
        for k in range(int(data["K"].shape[0])):
            c2w = data["c2w"][k]
            cameras[k + 1] = types.SimpleNamespace(
                K=data["K"][k],
                R=c2w[:3, :3],
                t=c2w[:3, 3],
                center=c2w[:3, 3],
                width=int(data["image_size"][k][0]),
                height=int(data["image_size"][k][1]),
                image=data.get(f"image_{k + 1}"),
            )
        return types.SimpleNamespace(
            points=data["points"],
            colors=data["colors"],
            cameras=cameras,
            gravity_up=data["gravity_up"],
        )


def own_traceback(error):
    """The traceback of the cell's own code only (no kernel frames, no paths)."""
    frames = [f for f in traceback.extract_tb(error.__traceback__) if f.filename == CELL_FILE]
    lines = ["Traceback (most recent call last):\n"] if frames else []
    lines += traceback.format_list(frames)
    lines += traceback.format_exception_only(type(error), error)
    return "".join(lines)


def run_cell(code, namespace):
    printed = BoundedText(OUTPUT_CHARS)
    value, error = None, None
    stdout, stderr = sys.stdout, sys.stderr
    sys.stdout = sys.stderr = printed
    try:
        tree = ast.parse(code, CELL_FILE)
        last = tree.body.pop() if tree.body and isinstance(tree.body[-1], ast.Expr) else None
        exec(compile(tree, CELL_FILE, "exec"), namespace)
        if last is not None:
            result = eval(compile(ast.Expression(last.value), CELL_FILE, "eval"), namespace)
            if result is not None:
                value = repr(result)
    except BaseException as exc:  # the cell's own failure, SystemExit included
        error = own_traceback(exc)
    finally:
        sys.stdout, sys.stderr = stdout, stderr
    output = printed.text()
    cut = printed.dropped > 0
    if value is not None and len(output) + len(value) > OUTPUT_CHARS:
        value = value[: max(0, OUTPUT_CHARS - len(output))]
        cut = True
    return {"output": output, "value": value, "error": error, "cut": cut}


def apply_limits(limits):
    for name, value in limits.items():
        resource.setrlimit(getattr(resource, name), (value, value))


def main():
    global REQUESTS, REPLIES
    settings = json.loads(sys.argv[1])
    REQUESTS, REPLIES = settings["requests"], settings["replies"]
    apply_limits(settings["limits"])
    np = __import__("numpy")
    namespace = {"__name__": "__cell__", "np": np, "show": show, "ToolError": ToolError}
    namespace["scene"] = load_scene(settings["scene"])
    for name in settings["tools"]:
        namespace[name] = tool_function(name)
    send({"ready": True})
    while True:
        try:
            message = receive()
        except EOFError:
            return
        send({"done": run_cell(str(message["cell"]), namespace)})


if __name__ == "__main__":
    main()
