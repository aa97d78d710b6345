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
        f"[green]done[/]: {trainer.state.global_step} steps; logs in "
        f"{settings.output_dir}/log_history.json (`think3d rl plot "
        f"{settings.output_dir}`)"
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
    from think3d.bench.datasets import load_mindcube_table
    from think3d.bench.samples import write_ids
    from think3d.images import load_images
    from think3d.recon import ReconstructionSettings, SceneCache, cache_key, create_backend
    from think3d.rl.data import build_training_set, missing_scenes, write_rows

    index, count = _shard(shard)
    train_items = load_mindcube_table("MindCube_train.jsonl", data_dir)
    # Every tinybench scene is held out, counted settings or not.
    evaluation = load_mindcube_table("MindCube_tinybench.jsonl", data_dir, counted_only=False)
    chosen = build_training_set(train_items, evaluation, size=size, seed=seed)
    write_ids(
        out / "train_ids.json",
        chosen.samples,
        seed=seed,
        description=f"MindCube_train items without tinybench scenes ({chosen.excluded} "
        f"of {chosen.pool} excluded)",
    )
    cache = SceneCache()
    reconstructor = create_backend(_backend_options(backend, weights, device, preset))
    paths: dict[str, str | None] = {}
    mine = chosen.samples[index::count]
    with _progress() as progress:
        task = progress.add_task("scenes", total=len(chosen.samples))
        for sample in chosen.samples:
            images = load_images(list(sample.images))
            key = cache_key(
                images,
                reconstructor.name,
                reconstructor.weights_id,
                ReconstructionSettings().to_json(),
            )
            if reconstruct_scenes and sample in mine and cache.get(key) is None:
                from think3d.recon import reconstruct

                reconstruct(images, reconstructor, cache=cache)
            path = cache.path(key)
            paths[sample.id] = str(path)
            progress.advance(task)
    rows = write_rows(out / "train.jsonl", chosen.samples, lambda s: paths[s.id])
    missing = missing_scenes(rows)
    output.print(
        f"{len(rows)} training items ({chosen.excluded} excluded for sharing a scene "
        f"with the evaluation pool) → {out / 'train.jsonl'}"
    )
    if missing:
        output.print(
            f"[yellow]{len(missing)} scenes are not cached yet[/] (e.g. {missing[0]}): "
            "run the other shards, or drop --no-reconstruct, before training"
        )


@rl_app.command("plot")
def rl_plot(
    run: Annotated[Path, typer.Argument(help="A training output_dir (log_history.json).")],
    output_path: Annotated[Path | None, typer.Option("--output", "-o", help="PNG.")] = None,
) -> None:
    """Reward and turns-per-trajectory curves (the paper's RL dynamics figure)."""
    from think3d.rl.plot import plot_dynamics

    target = plot_dynamics(run / "log_history.json", output_path or run / "dynamics.png")
    output.print(f"[green]wrote[/] {target}")
