"""One self-contained HTML page per episode: inputs, every message, call, render and answer."""

from __future__ import annotations

import base64
import html
import json
import os
from pathlib import Path
from typing import Any

from think3d._io import atomic_write_bytes, inside
from think3d._json import read_json
from think3d.errors import InvalidInputError

__all__ = ["trajectory_html", "write_trajectory_page"]

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 24px auto; max-width: 1100px; color: #222; }
h1 { font-size: 20px; } h2 { font-size: 16px; margin-top: 28px; }
.meta { color: #555; font-size: 13px; } .grid { display: flex; flex-wrap: wrap; gap: 12px; }
figure { margin: 0; } figcaption { font-size: 13px; color: #333; margin-top: 4px; }
img { max-width: 512px; border: 1px solid #ccc; border-radius: 4px; }
.step { border-left: 4px solid #ccc; padding: 8px 14px; margin: 14px 0; }
.model { border-color: #3b7ddd; } .observation { border-color: #2a9d58; }
.user { border-color: #999; } .error { border-color: #d1453b; background: #fff4f3; }
pre { white-space: pre-wrap; background: #f6f6f6; padding: 8px; border-radius: 4px; }
.answer { font-size: 18px; font-weight: bold; } table { border-collapse: collapse; }
td, th { border: 1px solid #ddd; padding: 4px 10px; font-size: 13px; text-align: left; }
"""


_IMAGE_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}


def _image(folder: Path, reference: object, alt: str) -> str:
    """An image of the trajectory, embedded; only image files inside ``folder`` qualify (a
    trajectory naming ``/etc/passwd`` or ``../../key.png`` gets a note, not the file)."""
    media = _IMAGE_TYPES.get(Path(reference).suffix.lower()) if isinstance(reference, str) else None
    try:
        path = inside(folder, reference) if media and reference else None
    except InvalidInputError:
        path = None
    if path is None or not path.is_file():
        return (
            f"<p class='meta'>[image {_text(reference)} not embedded: not an image file in "
            "the trajectory's folder]</p>"
        )
    encoded = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<img src="data:{media};base64,{encoded}" alt="{html.escape(alt)}">'


def _text(value: object) -> str:
    """Any JSON value as escaped text (a trajectory file may hold anything anywhere)."""
    return html.escape(value if isinstance(value, str) else json.dumps(value))


def _number(value: object, format_spec: str = "") -> str:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return format(value, format_spec)
    return _text(value)


def _dict(value: object) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


def _list(value: object) -> list[Any]:
    return value if isinstance(value, list) else []


def trajectory_html(folder: str | os.PathLike[str]) -> str:
    """The page for the trajectory saved in ``folder`` (``trajectory.json`` + images).

    Raises:
        InvalidInputError: the file is not a readable think3d trajectory (or has no task).
    """
    folder = Path(folder)
    path = folder / "trajectory.json" if folder.is_dir() else folder
    folder = path.parent
    document = read_json(path, "trajectory")
    if document.get("format") != "think3d-trajectory-v1":
        raise InvalidInputError(f"{path}: not a think3d trajectory")
    task = document.get("task")
    if not isinstance(task, dict):
        raise InvalidInputError(f"{path}: the trajectory has no task (question and images)")
    answer = _dict(document.get("answer"))
    model = _dict(document.get("model"))
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>think3d · {_text(task.get('id'))}</title><style>{_STYLE}</style></head><body>",
        f"<h1>Episode {_text(task.get('id'))}</h1>",
        f"<p class='meta'>model {_text(model.get('id'))} · policy "
        f"{_text(document.get('policy'))} · protocol {_text(document.get('protocol'))} · status "
        f"{_text(document.get('status'))} · renders {_number(document.get('renders'))}</p>",
        "<h2>Question</h2>",
        f"<pre>{_text(task.get('question'))}</pre>",
    ]
    options = _dict(task.get("options"))
    if options:
        parts.append(
            "<ul>"
            + "".join(f"<li><b>{_text(k)}</b>. {_text(v)}</li>" for k, v in options.items())
            + "</ul>"
        )
    parts.append("<h2>Input images</h2><div class='grid'>")
    for number, reference in enumerate(_list(task.get("images")), start=1):
        parts.append(
            f"<figure>{_image(folder, reference, f'image {number}')}"
            f"<figcaption>Image {number} (camera {number})</figcaption></figure>"
        )
    parts.append("</div><h2>Episode</h2>")
    for step in _list(document.get("steps")):
        parts.append(_step_html(folder, _dict(step)))
    parts.append("<h2>Answer</h2>")
    if answer.get("choice"):
        parts.append(
            f"<p class='answer'>{_text(answer['choice'])} "
            f"<span class='meta'>(parsed by {_text(answer.get('method'))})</span></p>"
        )
    else:
        parts.append("<p class='answer'>no answer parsed</p>")
    if document.get("error"):
        parts.append(
            f"<div class='step error'><b>error</b><pre>{_text(document['error'])}</pre></div>"
        )
    parts.append("<h2>Timings and tokens</h2><table><tr><th>what</th><th>value</th></tr>")
    for name, seconds in _dict(document.get("seconds")).items():
        parts.append(f"<tr><td>{_text(name)}</td><td>{_number(seconds, '.3f')} s</td></tr>")
    usage = _dict(document.get("usage"))
    parts.append(
        f"<tr><td>prompt tokens</td><td>{_number(usage.get('prompt_tokens', 0))}</td></tr>"
        f"<tr><td>completion tokens</td><td>{_number(usage.get('completion_tokens', 0))}</td>"
        "</tr></table></body></html>"
    )
    return "\n".join(parts)


def _step_html(folder: Path, step: dict[str, Any]) -> str:
    if step.get("type") == "model":
        calls = "".join(
            f"<p><b>tool call</b> <code>{_text(call.get('name') or '?')}</code> "
            f"<code>{_text(call.get('arguments'))}</code></p>"
            for call in map(_dict, _list(step.get("tool_calls")))
        )
        return (
            f"<div class='step model'><b>assistant</b> <span class='meta'>"
            f"{_number(step.get('latency_s'), '.2f')} s, "
            f"{_number(_dict(step.get('usage')).get('completion_tokens'))} tokens</span>"
            f"<pre>{_text(step.get('text'))}</pre>{calls}</div>"
        )
    if step.get("type") == "observation":
        kind = "observation" if step.get("valid") else "observation error"
        caption = str(step.get("text"))
        image = (
            f"<figure>{_image(folder, step['image'], caption)}<figcaption>"
            f"{_text(step.get('text'))}</figcaption></figure>"
            if step.get("image")
            else f"<pre>{_text(step.get('text'))}</pre>"
        )
        origin = "tool result" if step.get("call") else "injected view"
        return f"<div class='step {kind}'><b>{origin}</b>{image}</div>"
    return f"<div class='step user'><b>user</b><pre>{_text(step.get('text'))}</pre></div>"


def write_trajectory_page(
    folder: str | os.PathLike[str], output: str | os.PathLike[str] | None = None
) -> Path:
    """Write the page (default ``folder/trajectory.html``) atomically; returns its path."""
    source = Path(folder)
    target = (
        Path(output)
        if output
        else (source if source.is_dir() else source.parent) / ("trajectory.html")
    )
    atomic_write_bytes(target, trajectory_html(source).encode("utf-8"))
    return target
