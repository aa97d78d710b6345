"""``think3d`` commands. Asking a model: ask and show."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from think3d.cli._app import (
    AgentFlags,
    FramesOption,
    _check_inputs,
    _model_name,
    agent_flags,
    app,
    console,
    output,
    styled,
)
from think3d.errors import Think3DError


@app.command()
@agent_flags
def ask(
    agent: AgentFlags,
    images: Annotated[
        list[Path] | None, typer.Argument(help="Input images, in camera order (camera 1 first).")
    ] = None,
    question: Annotated[str, typer.Option(help="The question (options may be inline).")] = "",
    option: Annotated[
        list[str] | None, typer.Option(help="An answer option (repeat; lettered A, B, ...).")
    ] = None,
    video: Annotated[Path | None, typer.Option(help="Sample frames from this video.")] = None,
    frames: FramesOption = 7,
    scene: Annotated[
        Path | None, typer.Option(help="A precomputed scene (think3d reconstruct) to explore.")
    ] = None,
    out: Annotated[Path | None, typer.Option(help="Folder for the trajectory.")] = None,
) -> None:
    """Ask a question about images; the model may explore the reconstructed scene."""
    from think3d.agent.build import ask_question
    from think3d.scene import load_scene
    from think3d.viz.trajectory_page import write_trajectory_page

    settings = agent.settings()
    if not question:
        raise Think3DError("--question is required")
    _check_inputs(images, video)
    with console.status(f"asking {_model_name(agent.model)}"):
        episode = ask_question(
            settings,
            question,
            option or [],
            images=images or [],
            video=video,
            frames=frames,
            scene=load_scene(scene) if scene is not None else None,
        )
    folder = out or Path("runs") / "ask" / time.strftime("%Y%m%d-%H%M%S")
    episode.save(folder)
    page = write_trajectory_page(folder)
    choice = episode.answer.choice if episode.answer else None
    output.print(
        f"answer: {choice or '(none)'}  ({episode.status}, "
        f"{len(episode.renders)} renders, {episode.usage.total_tokens} tokens)"
    )
    output.print(f"trajectory: {folder / 'trajectory.json'}  page: {page}")
    if episode.status == "model_error":
        raise Think3DError(f"the model failed: {episode.error}")
    if episode.status == "error":
        raise Think3DError(f"the episode failed: {episode.error}")


@app.command()
def show(
    trajectory: Annotated[Path, typer.Argument(help="A trajectory folder or trajectory.json.")],
    output_path: Annotated[
        Path | None, typer.Option("--output", "-o", help="HTML file (default beside it).")
    ] = None,
) -> None:
    """Write one self-contained HTML page showing a whole episode."""
    from think3d.viz.trajectory_page import write_trajectory_page

    output.print(styled("green", "wrote", write_trajectory_page(trajectory, output_path)))
