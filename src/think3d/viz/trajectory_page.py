"""One self-contained HTML page per episode: inputs, every message, call, render and answer."""

from __future__ import annotations

import base64
import html
import json
import os
from pathlib import Path
from typing import Any

from think3d._io import atomic_write_bytes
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


def _image(folder: Path, reference: str, alt: str) -> str:
    data = (folder / reference).read_bytes()
    media = "image/png" if reference.endswith(".png") else "image/jpeg"
    encoded = base64.b64encode(data).decode("ascii")
    return f'<img src="data:{media};base64,{encoded}" alt="{html.escape(alt)}">'


def trajectory_html(folder: str | os.PathLike[str]) -> str:
    """The page for the trajectory saved in ``folder`` (``trajectory.json`` + images)."""
    folder = Path(folder)
    path = folder / "trajectory.json" if folder.is_dir() else folder
    folder = path.parent
    try:
        document: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise InvalidInputError(f"{path}: not a readable trajectory ({exc})") from exc
    if document.get("format") != "think3d-trajectory-v1":
        raise InvalidInputError(f"{path}: not a think3d trajectory")
    escape = html.escape
    task = document["task"]
    answer = document.get("answer") or {}
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>think3d · {escape(task['id'])}</title><style>{_STYLE}</style></head><body>",
        f"<h1>Episode {escape(task['id'])}</h1>",
        f"<p class='meta'>model {escape(document['model']['id'])} · policy "
        f"{escape(document['policy'])} · protocol {escape(document['protocol'])} · status "
        f"{escape(document['status'])} · renders {document['renders']}</p>",
        "<h2>Question</h2>",
        f"<pre>{escape(task['question'])}</pre>",
    ]
    if task.get("options"):
        parts.append(
            "<ul>"
            + "".join(
                f"<li><b>{escape(k)}</b>. {escape(v)}</li>" for k, v in task["options"].items()
            )
            + "</ul>"
        )
    parts.append("<h2>Input images</h2><div class='grid'>")
    for number, reference in enumerate(task["images"], start=1):
        parts.append(
            f"<figure>{_image(folder, reference, f'image {number}')}"
            f"<figcaption>Image {number} (camera {number})</figcaption></figure>"
        )
    parts.append("</div><h2>Episode</h2>")
    for step in document["steps"]:
        parts.append(_step_html(folder, step))
    parts.append("<h2>Answer</h2>")
    if answer.get("choice"):
        parts.append(
            f"<p class='answer'>{escape(answer['choice'])} "
            f"<span class='meta'>(parsed by {escape(answer['method'])})</span></p>"
        )
    else:
        parts.append("<p class='answer'>no answer parsed</p>")
    if document.get("error"):
        parts.append(
            f"<div class='step error'><b>error</b><pre>{escape(document['error'])}</pre></div>"
        )
    parts.append("<h2>Timings and tokens</h2><table><tr><th>what</th><th>value</th></tr>")
    for name, seconds in document.get("seconds", {}).items():
        parts.append(f"<tr><td>{escape(name)}</td><td>{seconds:.3f} s</td></tr>")
    usage = document.get("usage", {})
    parts.append(
        f"<tr><td>prompt tokens</td><td>{usage.get('prompt_tokens', 0)}</td></tr>"
        f"<tr><td>completion tokens</td><td>{usage.get('completion_tokens', 0)}</td>"
        "</tr></table></body></html>"
    )
    return "\n".join(parts)


def _step_html(folder: Path, step: dict[str, Any]) -> str:
    escape = html.escape
    if step["type"] == "model":
        calls = "".join(
            f"<p><b>tool call</b> <code>{escape(call['name'] or '?')}</code> "
            f"<code>{escape(call['arguments'])}</code></p>"
            for call in step["tool_calls"]
        )
        return (
            f"<div class='step model'><b>assistant</b> <span class='meta'>"
            f"{step['latency_s']:.2f} s, {step['usage']['completion_tokens']} tokens</span>"
            f"<pre>{escape(step['text'])}</pre>{calls}</div>"
        )
    if step["type"] == "observation":
        kind = "observation" if step["valid"] else "observation error"
        image = (
            f"<figure>{_image(folder, step['image'], step['text'])}<figcaption>"
            f"{escape(step['text'])}</figcaption></figure>"
            if step.get("image")
            else f"<pre>{escape(step['text'])}</pre>"
        )
        origin = "tool result" if step.get("call") else "injected view"
        return f"<div class='step {kind}'><b>{origin}</b>{image}</div>"
    return f"<div class='step user'><b>user</b><pre>{escape(step['text'])}</pre></div>"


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
