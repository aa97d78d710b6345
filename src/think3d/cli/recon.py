"""``think3d`` commands. Reconstruction: reconstruct and the cache."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from think3d.cli._app import (
    BackendOption,
    BenchmarkOption,
    DeviceOption,
    Dtype,
    FramesOption,
    PresetOption,
    WeightsOption,
    _backend_options,
    _check_inputs,
    _progress,
    _shard,
    app,
    cache_app,
    console,
    output,
)


@app.command("reconstruct")
def reconstruct_command(
    images: Annotated[
        list[Path] | None, typer.Argument(help="Input images, in camera order (camera 1 first).")
    ] = None,
    output_path: Annotated[
        Path, typer.Option("--output", "-o", help="Scene .npz to write.")
    ] = Path("scene.npz"),
    video: Annotated[Path | None, typer.Option(help="Sample frames from this video.")] = None,
    frames: FramesOption = 7,
    backend: BackendOption = None,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
    dtype: Annotated[
        Dtype,
        typer.Option(
            help="pi3/da3 precision: fp32 (default) or bf16 (faster on GPUs with bf16 tensor "
            "cores; 3-4x slower on a CPU, see bench/da3.py)."
        ),
    ] = "auto",
    conf_threshold: Annotated[float, typer.Option(help="Keep sigmoid(conf) above this.")] = 0.1,
    max_points: Annotated[int, typer.Option(help="Cap on the points kept.")] = 1_000_000,
    cache: Annotated[bool, typer.Option(help="Read and fill the reconstruction cache.")] = True,
    cache_dir: Annotated[
        Path | None, typer.Option(help="Cache folder (default THINK3D_CACHE_DIR or ~/.cache).")
    ] = None,
) -> None:
    """Reconstruct images (or video frames) into a scene: points, colors, one camera each."""
    from think3d.images import load_inputs
    from think3d.recon import ReconstructionSettings, SceneCache, create_backend, reconstruct

    _check_inputs(images, video)
    settings = ReconstructionSettings(conf_threshold=conf_threshold, max_points=max_points)
    with console.status("loading images") as status:
        inputs = load_inputs(images or [], video, frames)
        status.update("preparing the backend")
        options = _backend_options(backend, weights, device, preset, dtype)
        reconstructor = create_backend(options)
        result = reconstruct(
            inputs,
            reconstructor,
            settings=settings,
            cache=SceneCache(cache_dir) if cache else None,
            progress=lambda stage: status.update(f"{options.name}: {stage}"),
        )
    result.scene.save(output_path)
    table = Table(
        title=f"{output_path}: {result.scene.num_points:,} points, "
        f"{result.scene.num_cameras} cameras ({options.name}, cache "
        f"{'hit' if result.cache_hit else 'miss'})"
    )
    table.add_column("stage")
    table.add_column("seconds", justify="right")
    for stage, seconds in result.seconds.items():
        table.add_row(stage, f"{seconds:.3f}")
    output.print(table)


@cache_app.command("build")
def cache_build(
    benchmark: BenchmarkOption,
    subset: Annotated[str, typer.Option(help="Which subset.")] = "tiny",
    shard: Annotated[str, typer.Option(help="i/n: this process takes every n-th sample.")] = "0/1",
    data_dir: Annotated[Path | None, typer.Option(help="Benchmark files.")] = None,
    backend: BackendOption = None,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
) -> None:
    """Precompute the reconstructions of a benchmark (shardable across processes/GPUs)."""
    from think3d.bench.datasets import load_benchmark
    from think3d.recon import create_backend, reconstruct

    index, count = _shard(shard)
    samples = load_benchmark(benchmark, subset, data_dir)[index::count]
    reconstructor = create_backend(_backend_options(backend, weights, device, preset))
    hits = 0
    with _progress() as progress:
        task = progress.add_task(f"reconstructing {benchmark} shard {shard}", total=len(samples))
        for sample in samples:
            hits += reconstruct(sample.load_images(), reconstructor).cache_hit
            progress.advance(task)
    output.print(f"{len(samples)} scenes cached ({hits} were already there)")
