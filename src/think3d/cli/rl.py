"""``think3d`` commands. Think3D-RL: train and the rl sub-commands."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from think3d.cli._app import (
    BackendOption,
    DeviceOption,
    PresetOption,
    WeightsOption,
    _backend_options,
    _progress,
    _shard,
    app,
    output,
    rl_app,
    styled,
)


@app.command("train")
def train_command(
    config: Annotated[Path, typer.Option(help="YAML settings (see configs/).")],
    max_steps: Annotated[int | None, typer.Option(help="Stop after N steps.")] = None,
    output_dir: Annotated[str | None, typer.Option(help="Override output_dir.")] = None,
) -> None:
    """Train the exploration policy with GRPO (in-process or under `accelerate launch`)."""
    from think3d.rl.config import load_config
    from think3d.rl.train import train

    settings = load_config(config, max_steps=max_steps, output_dir=output_dir)
    trainer = train(settings)
    output.print(
        styled(
            "green",
            "done:",
            f"{trainer.state.global_step} steps; logs in {settings.output_dir}/log_history.json "
            f"(`think3d rl plot {settings.output_dir}`)",
        )
    )


@rl_app.command("build-data")
def rl_build_data(
    out: Annotated[Path, typer.Option(help="Folder for train.jsonl and train_ids.json.")],
    data_dir: Annotated[Path | None, typer.Option(help="MindCube files.")] = None,
    size: Annotated[int, typer.Option(help="Training items.")] = 977,
    seed: Annotated[int, typer.Option(help="Sampling seed.")] = 0,
    reconstruct_scenes: Annotated[
        bool, typer.Option("--reconstruct/--no-reconstruct", help="Fill the scene cache.")
    ] = True,
    shard: Annotated[str, typer.Option(help="i/n: reconstruct every n-th item only.")] = "0/1",
    backend: BackendOption = None,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
) -> None:
    """Sample MindCube training items (no evaluation scene) and precompute their scenes."""
    from think3d.recon import create_backend
    from think3d.rl.data import build_data

    reconstructor = create_backend(_backend_options(backend, weights, device, preset))
    with _progress() as progress:
        bar = progress.add_task("scenes", total=size)
        built = build_data(
            out,
            reconstructor,
            data_dir=data_dir,
            size=size,
            seed=seed,
            reconstruct=reconstruct_scenes,
            shard=_shard(shard),
            on_item=lambda: progress.advance(bar),
        )
    output.print(
        f"{len(built.rows)} training items ({built.training.excluded} excluded for sharing a "
        f"scene with the evaluation pool) → {out / 'train.jsonl'}"
    )
    if built.missing:
        output.print(
            styled(
                "yellow",
                f"{len(built.missing)} scenes are not cached yet",
                f"(e.g. {built.missing[0]}): run the other shards, or drop --no-reconstruct, "
                "before training",
            )
        )


@rl_app.command("plot")
def rl_plot(
    run: Annotated[Path, typer.Argument(help="A training output_dir (log_history.json).")],
    output_path: Annotated[Path | None, typer.Option("--output", "-o", help="PNG.")] = None,
) -> None:
    """Reward and turns-per-trajectory curves (the paper's RL dynamics figure)."""
    from think3d.rl.plot import plot_dynamics

    target = plot_dynamics(run / "log_history.json", output_path or run / "dynamics.png")
    output.print(styled("green", "wrote", target))
