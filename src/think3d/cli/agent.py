"""``think3d`` commands. Asking a model: ask and show."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from think3d.cli._app import (
    DEFAULT_BACKEND,
    BackendOption,
    DeviceOption,
    FramesOption,
    PresetOption,
    WeightsOption,
    _check_finite,
    _check_inputs,
    _load_inputs,
    _reconstructor,
    _tool,
    app,
    console,
    output,
)
from think3d.errors import Think3DError


@app.command()
def ask(
    images: Annotated[
        list[Path] | None, typer.Argument(help="Input images, in camera order (camera 1 first).")
    ] = None,
    question: Annotated[str, typer.Option(help="The question (options may be inline).")] = "",
    option: Annotated[
        list[str] | None, typer.Option(help="An answer option (repeat; lettered A, B, ...).")
    ] = None,
    model: Annotated[
        str, typer.Option(help="openai:MODEL[@URL], gemini:MODEL or hf:REPO (see README).")
    ] = "",
    api_key: Annotated[
        str | None, typer.Option(help="API key (else OPENAI_API_KEY / GEMINI_API_KEY).")
    ] = None,
    video: Annotated[Path | None, typer.Option(help="Sample frames from this video.")] = None,
    frames: FramesOption = 7,
    scene: Annotated[
        Path | None, typer.Option(help="A precomputed scene (think3d reconstruct) to explore.")
    ] = None,
    max_renders: Annotated[int, typer.Option(min=0, max=64, help="Render budget K.")] = 3,
    policy: Annotated[
        str, typer.Option(help="think3d, no-tools, self-refine, fixed or random.")
    ] = "think3d",
    views: Annotated[
        str, typer.Option(help="'ours' or 'paper' (Eq. 3 about the mean, no back-off; Eq. 4).")
    ] = "ours",
    protocol: Annotated[
        str | None, typer.Option(help="'native' tool calls or 'text' <tool_call> tags.")
    ] = None,
    backend: BackendOption = DEFAULT_BACKEND,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
    timeout: Annotated[float, typer.Option(help="Seconds per model request.")] = 120.0,
    out: Annotated[Path | None, typer.Option(help="Folder for the trajectory.")] = None,
) -> None:
    """Ask a question about images; the model may explore the reconstructed scene."""
    from think3d.agent import Policy, SceneSource, Task, Think3DAgent
    from think3d.models.spec import create_model, parse_model_spec

    if not model:
        raise Think3DError(
            "--model is required, e.g. --model openai:gpt-4.1 or "
            "--model openai:Qwen/Qwen3-VL-4B-Instruct@http://localhost:8000/v1"
        )
    if not question:
        raise Think3DError("--question is required")
    _check_inputs(images, video)
    spec = parse_model_spec(model)
    _check_finite(positive=True, timeout=timeout)
    chat = create_model(spec, api_key=api_key, timeout=timeout)  # fails now without a key
    chosen = Policy(policy)  # type: ignore[arg-type]
    inputs = _load_inputs(images, video, frames)
    options = {chr(ord("A") + k): text for k, text in enumerate(option or [])}
    task = Task.from_images(inputs, question, options)
    if scene is not None:
        from think3d.scene import load_scene

        loaded = load_scene(scene)
        if loaded.num_cameras != len(inputs):
            raise Think3DError(
                f"--scene has {loaded.num_cameras} cameras but {len(inputs)} "
                "images were given; they must match one to one"
            )
        source = SceneSource.fixed(loaded)
    else:
        source = SceneSource.lazy(inputs, _reconstructor(backend, weights, device, preset))
    agent = Think3DAgent(
        chat,
        protocol=protocol or spec.default_protocol,  # type: ignore[arg-type]
        max_renders=max_renders,
        policy=chosen,
        tool=_tool(None, views),
    )
    with console.status(f"asking {spec.model}"):
        episode = agent.run(task, source)
    folder = out or Path("runs") / "ask" / time.strftime("%Y%m%d-%H%M%S")
    episode.save(folder)
    from think3d.viz.trajectory_page import write_trajectory_page

    page = write_trajectory_page(folder)
    choice = episode.answer.choice if episode.answer else None
    output.print(
        f"answer: [bold]{choice or '(none)'}[/]  ({episode.status}, "
        f"{len(episode.renders)} renders, {episode.usage.total_tokens} tokens)"
    )
    output.print(f"trajectory: {folder / 'trajectory.json'}  page: {page}")
    if episode.status == "model_error":
        raise Think3DError(f"the model failed: {episode.error}")


@app.command()
def show(
    trajectory: Annotated[Path, typer.Argument(help="A trajectory folder or trajectory.json.")],
    output_path: Annotated[
        Path | None, typer.Option("--output", "-o", help="HTML file (default beside it).")
    ] = None,
) -> None:
    """Write one self-contained HTML page showing a whole episode."""
    from think3d.viz.trajectory_page import write_trajectory_page

    output.print(f"[green]wrote[/] {write_trajectory_page(trajectory, output_path)}")
