"""One self-contained HTML page per episode: inputs, every message, call, render and answer."""

from __future__ import annotations

import base64
import html
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from think3d._io import atomic_write_text
from think3d._json import parse_json
from think3d.agent.trajectory import TrajectoryImage, TrajectoryStep, load_trajectory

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
pre.code { font-family: ui-monospace, monospace; background: #eef2f7; }
.answer { font-size: 18px; font-weight: bold; } table { border-collapse: collapse; }
td, th { border: 1px solid #ddd; padding: 4px 10px; font-size: 13px; text-align: left; }
"""


def _image(image: TrajectoryImage, alt: str) -> str:
    """An image of the trajectory, embedded; only image files inside its folder qualify (a
    trajectory naming ``/etc/passwd`` or ``../../key.png`` gets a note, not the file)."""
    if image.path is None:
        return (
            f"<p class='meta'>[image {_text(image.reference)} not embedded: not an image file "
            "in the trajectory's folder]</p>"
        )
    encoded = base64.b64encode(image.path.read_bytes()).decode("ascii")
    return f'<img src="data:{image.media_type};base64,{encoded}" alt="{html.escape(alt)}">'


def _text(value: object) -> str:
    """Any JSON value as escaped text (a tool call's arguments may hold anything)."""
    return html.escape(value if isinstance(value, str) else json.dumps(value))


def trajectory_html(folder: str | os.PathLike[str]) -> str:
    """The page for the trajectory saved in ``folder`` (``trajectory.json`` + images).

    Raises:
        InvalidInputError: the file is not a readable think3d trajectory (or has no task).
    """
    episode = load_trajectory(folder)
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>think3d · {_text(episode.task_id)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>Episode {_text(episode.task_id)}</h1>",
        f"<p class='meta'>model {_text(episode.model_id)} · policy {_text(episode.policy)} · "
        f"protocol {_text(episode.protocol)} · status {_text(episode.status)} · renders "
        f"{sum(s.render_number is not None for s in episode.steps if s.kind == 'observation')}"
        "</p>",
        "<h2>Question</h2>",
        f"<pre>{_text(episode.question)}</pre>",
    ]
    if episode.options:
        parts.append(
            "<ul>"
            + "".join(f"<li><b>{_text(k)}</b>. {_text(v)}</li>" for k, v in episode.options.items())
            + "</ul>"
        )
    parts.append("<h2>Input images</h2><div class='grid'>")
    for number, image in enumerate(episode.images, start=1):
        parts.append(
            f"<figure>{_image(image, f'image {number}')}"
            f"<figcaption>Image {number} (camera {number})</figcaption></figure>"
        )
    parts.append("</div><h2>Episode</h2>")
    parts.extend(_step_html(step) for step in episode.steps)
    parts.append("<h2>Answer</h2>")
    if episode.answer is not None and episode.answer.choice:
        parts.append(
            f"<p class='answer'>{_text(episode.answer.choice)} "
            f"<span class='meta'>(parsed by {_text(episode.answer.method)})</span></p>"
        )
    else:
        parts.append("<p class='answer'>no answer parsed</p>")
    if episode.error:
        parts.append(f"<div class='step error'><b>error</b><pre>{_text(episode.error)}</pre></div>")
    parts.append("<h2>Timings and tokens</h2><table><tr><th>what</th><th>value</th></tr>")
    for name, seconds in episode.seconds.items():
        parts.append(f"<tr><td>{_text(name)}</td><td>{seconds:.3f} s</td></tr>")
    parts.append(
        f"<tr><td>prompt tokens</td><td>{episode.usage.prompt_tokens}</td></tr>"
        f"<tr><td>completion tokens</td><td>{episode.usage.completion_tokens}</td>"
        "</tr></table></body></html>"
    )
    return "\n".join(parts)


def _step_html(step: TrajectoryStep) -> str:
    if step.kind == "model":
        calls = "".join(_call_html(call) for call in step.tool_calls)
        latency = "?" if step.latency_s is None else f"{step.latency_s:.2f}"
        return (
            f"<div class='step model'><b>assistant</b> <span class='meta'>{latency} s, "
            f"{step.usage.completion_tokens} tokens</span>"
            f"<pre>{_text(step.text)}</pre>{calls}</div>"
        )
    if step.kind == "observation":
        kind = "observation" if step.valid else "observation error"
        image = (
            f"<figure>{_image(step.image, step.text)}<figcaption>"
            f"{_text(step.text)}</figcaption></figure>"
            if step.image is not None
            else f"<pre>{_text(step.text)}</pre>"
        )
        if step.from_call:
            origin = f"{_text(step.tool)} result"
        else:
            origin = "injected view" if step.tool == "render_view" else f"{_text(step.tool)} image"
        data = (
            ""
            if step.result is None
            else f"<pre class='meta'>{_text(json.dumps(step.result, indent=1))}</pre>"
        )
        return f"<div class='step {kind}'><b>{origin}</b>{image}{data}</div>"
    return f"<div class='step user'><b>user</b><pre>{_text(step.text)}</pre></div>"


def _call_html(call: Mapping[str, Any]) -> str:
    """A tool call; a ``run_python`` cell's code as code, the rest as its JSON arguments."""
    name, arguments = call.get("name") or "?", call.get("arguments")
    code = None
    if name == "run_python" and isinstance(arguments, str):
        parsed, problem = parse_json(arguments)
        if problem is None and isinstance(parsed, dict) and isinstance(parsed.get("code"), str):
            code = parsed["code"]
    if code is not None:
        return (
            f"<p><b>tool call</b> <code>run_python</code></p><pre class='code'>{_text(code)}</pre>"
        )
    return f"<p><b>tool call</b> <code>{_text(name)}</code> <code>{_text(arguments)}</code></p>"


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
    atomic_write_text(target, trajectory_html(source))
    return target
