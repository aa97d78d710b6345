"""The ``think3d`` command.

Every command prints progress and results through rich; an error is one line saying what is
wrong and how to fix it (exit code 2), never a traceback. ``THINK3D_DEBUG=1`` shows tracebacks.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from think3d._redact import redact_text
from think3d.errors import Think3DError
from think3d.limits import MAX_RENDER_SIDE
from think3d.threads import default_threads, limit_threads

if TYPE_CHECKING:
    from think3d.geometry import ViewMode, ViewOptions

__all__ = ["app", "main"]

app = typer.Typer(
    name="think3d",
    help="Think with space: reconstruct scenes, render novel views, reason over them.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(stderr=True)
output = Console()

# The paper's reconstructor is Pi3 (what every reproduction command uses); THINK3D_BACKEND=da3
# makes the Apache-2.0, CPU-sized Depth Anything 3 the default instead.
DEFAULT_BACKEND = os.environ.get("THINK3D_BACKEND", "pi3")

BackendOption = Annotated[
    str, typer.Option(help="Reconstruction backend: pi3 (the paper's), da3 (CPU-fast) or colmap.")
]
PresetOption = Annotated[str, typer.Option(help="da3: small (34 M) or base (135 M).")]
WeightsOption = Annotated[
    Path | None, typer.Option(help="Reconstruction weights (else the backend's variable or hub).")
]
DeviceOption = Annotated[str, typer.Option(help="Reconstruction device: auto, cpu, cuda, ...")]

SceneArgument = Annotated[Path, typer.Argument(help="A scene .npz (see `think3d demo-scene`).")]


@app.callback()
def _configure(
    threads: Annotated[
        int | None,
        typer.Option(help="CPU threads for BLAS and numba (default: THINK3D_THREADS or 1)."),
    ] = None,
) -> None:
    limit_threads(threads if threads is not None else default_threads())


@app.command()
def render(
    scene_path: SceneArgument,
    output_path: Annotated[
        Path, typer.Option("--output", "-o", help="Image to write (.png/.jpg).")
    ],
    camera: Annotated[int, typer.Option(help="Anchor camera, numbered from 1.")] = 1,
    mode: Annotated[
        str, typer.Option(help="'global' (orbit the scene) or 'ego' (turn).")
    ] = "global",
    azimuth: Annotated[float, typer.Option(help="Degrees in [-180, 180]; > 0: right.")] = 0.0,
    elevation: Annotated[float, typer.Option(help="Degrees in [-90, 90]; > 0: up/above.")] = 0.0,
    size: Annotated[
        int, typer.Option(min=16, max=MAX_RENDER_SIDE, help="Long side of the output in pixels.")
    ] = 512,
    zoom: Annotated[float, typer.Option(help="Global mode: scene scale s (> 1 zooms in).")] = 1.0,
    views: Annotated[
        str,
        typer.Option(help="'ours' (back-off, 110° ego) or 'paper' (Eq. 3 about the mean, Eq. 4)."),
    ] = "ours",
    back_off: Annotated[
        bool, typer.Option(help="Our views: back the camera off until the scene fits.")
    ] = True,
    fov: Annotated[float, typer.Option(help="Our ego views: horizontal field of view.")] = 110.0,
    splat: Annotated[int, typer.Option(help="Splat side in pixels (minimum).")] = 3,
    glyphs: Annotated[
        bool | None, typer.Option(help="Draw the input cameras (default: global views only).")
    ] = None,
) -> None:
    """Render one view of a scene, as the Think3D tool does."""
    from think3d.images import save_image
    from think3d.render import RenderOptions, render_view
    from think3d.scene import load_scene

    scene = load_scene(scene_path)
    started = time.perf_counter()
    result = render_view(
        scene,
        camera,
        _view_mode(mode),
        azimuth,
        elevation,
        size,
        view=_view_options(views, zoom, back_off, fov),
        options=RenderOptions(splat=splat, point_size="auto"),
        glyphs=glyphs,
    )
    elapsed = time.perf_counter() - started
    save_image(result.image, output_path)
    output.print(
        f"[green]wrote[/] {output_path}  ({result.camera.width}x{result.camera.height}, camera "
        f"{camera}, {mode}, azimuth {azimuth:g}°, elevation {elevation:g}°, "
        f"coverage {result.coverage:.0%}, {elapsed * 1000:.1f} ms)"
    )


@app.command()
def views(
    scene_path: SceneArgument,
    output_path: Annotated[Path, typer.Option("--output", "-o", help="Sheet image to write.")],
    tile: Annotated[
        int, typer.Option(min=16, max=MAX_RENDER_SIDE, help="Long side of each view in pixels.")
    ] = 256,
    camera: Annotated[
        list[int] | None, typer.Option(help="Camera rows to include (repeatable; default all).")
    ] = None,
) -> None:
    """Write a contact sheet: for each camera, ego left/right/up and global left/right/top-down."""
    from think3d.images import save_image
    from think3d.scene import load_scene
    from think3d.viz.sheet import CANONICAL_VIEWS, contact_sheet

    scene = load_scene(scene_path)
    rows = camera or list(range(1, scene.num_cameras + 1))
    for number in rows:
        scene.camera(number)  # a clear error for a wrong number before any rendering
    with _progress() as progress:
        task = progress.add_task("rendering views", total=len(rows) * len(CANONICAL_VIEWS))
        sheet = contact_sheet(
            scene, tile=tile, cameras=rows, on_tile=lambda: progress.advance(task)
        )
    save_image(sheet, output_path)
    output.print(
        f"[green]wrote[/] {output_path}  ({len(rows)} camera rows x {len(CANONICAL_VIEWS)} views)"
    )


@app.command("demo-scene")
def demo_scene(
    output_path: Annotated[Path, typer.Option("--output", "-o", help="Scene .npz to write.")],
    width: Annotated[int, typer.Option(help="Width of each synthetic input image.")] = 320,
    height: Annotated[int, typer.Option(help="Height of each synthetic input image.")] = 240,
    images: Annotated[
        Path | None, typer.Option(help="Also write the four camera images (image_k.png) here.")
    ] = None,
) -> None:
    """Build a small synthetic room with colored objects and four cameras (exact geometry)."""
    from think3d.images import save_image
    from think3d.synthetic import demo_room_views

    with console.status("ray-casting the demo room"):
        scene, views = demo_room_views(width, height)
    scene.save(output_path)
    for number, view in enumerate(views, start=1):
        if images is not None:
            save_image(view, images / f"image_{number}.png")
    output.print(
        f"[green]wrote[/] {output_path}  ({scene.num_points:,} points, {scene.num_cameras} cameras)"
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
    frames: Annotated[int, typer.Option(min=1, max=256, help="Frames to sample from --video.")] = 7,
    backend: BackendOption = DEFAULT_BACKEND,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
    dtype: Annotated[
        str, typer.Option(help="pi3/da3 precision: fp32 (default on CPU) or bf16 (~2x faster).")
    ] = "auto",
    conf_threshold: Annotated[float, typer.Option(help="Keep sigmoid(conf) above this.")] = 0.1,
    max_points: Annotated[int, typer.Option(help="Cap on the points kept.")] = 1_000_000,
    cache: Annotated[bool, typer.Option(help="Read and fill the reconstruction cache.")] = True,
    cache_dir: Annotated[
        Path | None, typer.Option(help="Cache folder (default THINK3D_CACHE_DIR or ~/.cache).")
    ] = None,
) -> None:
    """Reconstruct images (or video frames) into a scene: points, colors, one camera each."""
    from think3d.recon import ReconstructionSettings, SceneCache, reconstruct

    _check_inputs(images, video)
    settings = ReconstructionSettings(conf_threshold=conf_threshold, max_points=max_points)
    with console.status("loading images") as status:
        inputs = _load_inputs(images, video, frames)
        status.update("preparing the backend")
        reconstructor = _reconstructor(backend, weights, device, preset, dtype)
        result = reconstruct(
            inputs,
            reconstructor,
            settings=settings,
            cache=SceneCache(cache_dir) if cache else None,
            progress=lambda stage: status.update(f"{backend}: {stage}"),
        )
    result.scene.save(output_path)
    table = Table(
        title=f"{output_path}: {result.scene.num_points:,} points, "
        f"{result.scene.num_cameras} cameras ({backend}, cache "
        f"{'hit' if result.cache_hit else 'miss'})"
    )
    table.add_column("stage")
    table.add_column("seconds", justify="right")
    for stage, seconds in result.seconds.items():
        table.add_row(stage, f"{seconds:.3f}")
    output.print(table)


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
    frames: Annotated[int, typer.Option(min=1, max=256, help="Frames to sample from --video.")] = 7,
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
    from think3d.agent import Policy, SceneSource, Task, Think3DAgent, encode_inputs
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
    task = Task(question=question, images=encode_inputs(inputs, max_side=1024), options=options)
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


cache_app = typer.Typer(help="The reconstruction cache.", no_args_is_help=True)
app.add_typer(cache_app, name="cache")
rl_app = typer.Typer(help="Think3D-RL: data and training curves.", no_args_is_help=True)
app.add_typer(rl_app, name="rl")


@app.command()
def score(
    predictions: Annotated[
        Path, typer.Argument(help="JSONL: id, output [, answer, options, category].")
    ],
    benchmark: Annotated[str, typer.Option(help="blink, mindcube or vsibench.")],
    data_dir: Annotated[Path | None, typer.Option(help="Benchmark files (for answers).")] = None,
    output_path: Annotated[
        Path | None, typer.Option("--output", "-o", help="Scored JSONL (default: beside).")
    ] = None,
    official_only: Annotated[
        bool,
        typer.Option(help="Score with the benchmark's official extractor alone (no <answer> tag)."),
    ] = False,
    lenient: Annotated[
        bool | None,
        typer.Option(
            help="Also try our lenient fallbacks (method lenient_*; default: BLINK only)."
        ),
    ] = None,
) -> None:
    """Re-score model outputs produced anywhere, without running a model."""
    from collections import Counter

    from think3d._json import read_jsonl
    from think3d.bench.datasets import BENCHMARKS
    from think3d.bench.scoring import accuracy, normalize_options, score_answer

    if benchmark not in BENCHMARKS:
        raise Think3DError(f"--benchmark: {benchmark!r}; use one of {', '.join(BENCHMARKS)}")
    rows = read_jsonl(predictions)
    known: dict = {}
    if any("answer" not in row for row in rows):
        from think3d.bench.datasets import load_benchmark

        known = {
            s.id: s
            for s in load_benchmark(
                benchmark,
                "all" if benchmark == "vsibench" else "tiny" if benchmark == "mindcube" else "val",
                data_dir,
            )
        }
    scored_rows = []
    for number, row in enumerate(rows, start=1):
        where = f"{predictions}:{number}"
        sample_id = row.get("id")
        sample = known.get(sample_id) if isinstance(sample_id, str | int) else None
        answer = row.get("answer") or (sample.answer if sample else None)
        if answer is None:
            raise Think3DError(f"{where}: no answer in the file or the data set")
        output_text = row.get("output")
        category = row.get("category") or (sample.category if sample else "all")
        for name, value in (("answer", answer), ("output", output_text), ("category", category)):
            if value is not None and not isinstance(value, str | int | float):
                raise Think3DError(f"{where}: {name} must be text, got {type(value).__name__}")
        try:
            options = normalize_options(row.get("options")) or (sample.options if sample else {})
        except Think3DError as exc:
            raise Think3DError(f"{where}: {exc}") from None
        result = score_answer(
            str(output_text or ""),
            str(answer).strip("() "),
            benchmark,
            options,
            tag_first=not official_only,
            lenient=lenient,
        )
        scored_rows.append(
            {
                **row,
                "answer": str(answer).strip("() ").upper(),
                "category": str(category),
                "prediction": result.prediction,
                "method": result.method,
                "correct": result.correct,
            }
        )
    target = output_path or predictions.with_suffix(".scored.jsonl")
    from think3d._io import atomic_write_bytes

    atomic_write_bytes(target, "".join(json.dumps(r) + "\n" for r in scored_rows).encode())
    table = Table(title=f"{benchmark}: {len(scored_rows)} outputs")
    for column in ("category", "n", "accuracy %", "unparsed"):
        table.add_column(column)
    categories = sorted({r["category"] for r in scored_rows})
    for category in [*categories, "overall"]:
        group = [r for r in scored_rows if category in ("overall", r["category"])]
        table.add_row(
            category,
            str(len(group)),
            f"{accuracy(r['correct'] for r in group):.2f}",
            str(sum(r["method"] == "none" for r in group)),
        )
    output.print(table)
    methods = Counter(r["method"] for r in scored_rows)
    output.print(
        "read by: " + ", ".join(f"{method} {count}" for method, count in sorted(methods.items()))
    )
    if benchmark == "blink":
        from think3d.bench.scoring import BLINK_CHANCE_ALWAYS_B

        output.print(
            f"chance: always (B) scores {100 * BLINK_CHANCE_ALWAYS_B:.2f} % on BLINK Multi-view val"
        )
    output.print(f"[green]wrote[/] {target}")


@app.command("eval")
def evaluate(
    benchmark: Annotated[str, typer.Option(help="mindcube, blink or vsibench.")],
    model: Annotated[str, typer.Option(help="Model spec (see README).")],
    out: Annotated[Path, typer.Option(help="Run folder (rerun the command to resume).")],
    subset: Annotated[
        str,
        typer.Option(help="mindcube: tiny (MindCube-1K) | sample-40; blink: val; vsibench: tiny."),
    ] = "tiny",
    policy: Annotated[
        str, typer.Option(help="think3d, no-tools, self-refine, fixed, random.")
    ] = "think3d",
    runs: Annotated[int, typer.Option(min=1, help="Runs per sample.")] = 1,
    temperature: Annotated[float, typer.Option(help="Sampling temperature.")] = 0.0,
    concurrency: Annotated[int, typer.Option(min=1, max=1024, help="Episodes in flight.")] = 8,
    ablation: Annotated[
        str | None,
        typer.Option(help="A Table 3 row: table3-row1 (3D rec. only) ... table3-row4 (all)."),
    ] = None,
    views: Annotated[
        str, typer.Option(help="'ours' or 'paper' (Eq. 3 about the mean, no back-off; Eq. 4).")
    ] = "ours",
    max_renders: Annotated[
        int,
        typer.Option(
            min=0, max=64, help="Render budget K (paper: 3; 2 for GPT-4.1/Gemini on VSI/BLINK)."
        ),
    ] = 3,
    protocol: Annotated[str | None, typer.Option(help="native or text.")] = None,
    limit: Annotated[int | None, typer.Option(min=0, help="Only the first N samples.")] = None,
    data_dir: Annotated[Path | None, typer.Option(help="Benchmark files.")] = None,
    backend: BackendOption = DEFAULT_BACKEND,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
    api_key: Annotated[str | None, typer.Option(help="API key.")] = None,
    timeout: Annotated[float, typer.Option(help="Seconds per model request.")] = 120.0,
    price_in: Annotated[
        float, typer.Option(help="USD per 1M prompt tokens, for the cost estimate.")
    ] = 0.0,
    price_out: Annotated[
        float, typer.Option(help="USD per 1M completion tokens, for the cost estimate.")
    ] = 0.0,
) -> None:
    """Evaluate a model on a benchmark: concurrent, resumable, every trajectory saved."""
    from think3d.agent import Policy, SceneSource, Think3DAgent
    from think3d.bench.datasets import load_benchmark
    from think3d.bench.runner import RETRIED, failures, read_results, run_eval
    from think3d.models.spec import create_model, parse_model_spec

    _check_finite(temperature=temperature, price_in=price_in, price_out=price_out)
    _check_finite(positive=True, timeout=timeout)
    spec = parse_model_spec(model)
    chat = create_model(spec, api_key=api_key, timeout=timeout, temperature=temperature)
    tool = _tool(ablation, views)
    agent = Think3DAgent(
        chat,
        protocol=protocol or spec.default_protocol,  # type: ignore[arg-type]
        max_renders=max_renders,
        policy=Policy(policy),
        tool=tool,
    )  # type: ignore[arg-type]
    samples = load_benchmark(benchmark, subset, data_dir)[:limit]
    reconstructor = (
        None
        if policy in ("no-tools", "self-refine")
        else _reconstructor(backend, weights, device, preset)
    )

    def scene_for(sample, images):
        return SceneSource.lazy(images, reconstructor or backend)

    settings = {
        "benchmark": benchmark,
        "subset": subset,
        "model": chat.model_id,
        "policy": policy,
        "runs": runs,
        "temperature": temperature,
        "ablation": ablation,
        "views": views,
        "max_renders": max_renders,
        "protocol": agent.protocol,
        "samples": [s.id for s in samples],
    }
    with _progress() as progress:
        task = progress.add_task(f"{benchmark} · {spec.model}", total=len(samples) * runs)
        tokens = {"n": 0}

        cost = {"usd": 0.0}

        def on_result(row):
            used = row.get("tokens") or {}
            tokens["n"] += sum(used.values())
            cost["usd"] += (
                used.get("prompt", 0) * price_in + used.get("completion", 0) * price_out
            ) / 1e6
            spent = f" · ${cost['usd']:.2f}" if price_in or price_out else ""
            progress.advance(task)
            progress.update(
                task, description=f"{benchmark} · {spec.model} · {tokens['n']:,} tokens{spent}"
            )

        progress.update(
            task, completed=len([r for r in read_results(out) if r.get("status") not in RETRIED])
        )
        run_eval(
            samples,
            agent,
            out,
            runs=runs,
            concurrency=concurrency,
            scene_for=scene_for,
            settings=settings,
            on_result=on_result,
        )
    wanted = {(s.id, r) for s in samples for r in range(runs)}
    rows = [r for r in read_results(out) if (r["id"], int(r["run"])) in wanted]
    correct = sum(bool(r.get("correct")) for r in rows)
    output.print(
        f"{len(rows)} results in {out / 'results.jsonl'}: {correct} correct "
        f"({100 * correct / max(1, len(rows)):.1f} %); `think3d report {out}` for "
        "tables"
    )
    failed = failures(rows)
    if failed:
        counts = ", ".join(f"{status} {count}" for status, count in sorted(failed.items()))
        raise Think3DError(
            f"{sum(failed.values())} of {len(rows)} results failed ({counts}); the errors are in "
            f"{out / 'results.jsonl'}; rerun the same command to retry them"
        )


@app.command()
def report(
    folders: Annotated[list[Path], typer.Argument(help="Run folders (think3d eval --out).")],
    baseline: Annotated[Path | None, typer.Option(help="Run to show deltas against.")] = None,
    out: Annotated[Path | None, typer.Option(help="Report folder.")] = None,
) -> None:
    """Paper-style tables (mean ± std over runs), tool use, efficiency and view heatmaps."""
    from think3d.bench.report import write_report

    target = out or folders[0] / "report"
    write_report(folders, target, baseline)
    output.print((target / "report.md").read_text())
    output.print(f"[green]wrote[/] {target}")


@cache_app.command("build")
def cache_build(
    benchmark: Annotated[str, typer.Option(help="mindcube, blink or vsibench.")],
    subset: Annotated[str, typer.Option(help="Which subset.")] = "tiny",
    shard: Annotated[str, typer.Option(help="i/n: this process takes every n-th sample.")] = "0/1",
    data_dir: Annotated[Path | None, typer.Option(help="Benchmark files.")] = None,
    backend: BackendOption = DEFAULT_BACKEND,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
) -> None:
    """Precompute the reconstructions of a benchmark (shardable across processes/GPUs)."""
    from think3d.bench.datasets import load_benchmark
    from think3d.recon import reconstruct

    index, count = _shard(shard)
    samples = load_benchmark(benchmark, subset, data_dir)[index::count]
    reconstructor = _reconstructor(backend, weights, device, preset)
    hits = 0
    with _progress() as progress:
        task = progress.add_task(f"reconstructing {benchmark} shard {shard}", total=len(samples))
        for sample in samples:
            hits += reconstruct(sample.load_images(), reconstructor).cache_hit
            progress.advance(task)
    output.print(f"{len(samples)} scenes cached ({hits} were already there)")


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
    backend: BackendOption = DEFAULT_BACKEND,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
) -> None:
    """Sample MindCube training items (no evaluation scene) and precompute their scenes."""
    from think3d.bench.datasets import load_mindcube_table
    from think3d.bench.samples import write_ids
    from think3d.recon import ReconstructionSettings, SceneCache, cache_key
    from think3d.recon.preprocess import load_images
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
    reconstructor = _reconstructor(backend, weights, device, preset)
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


@app.command()
def mcp(
    root: Annotated[
        list[Path] | None,
        typer.Option(help="A folder clients may read images, videos and scenes from (repeat)."),
    ] = None,
    http: Annotated[bool, typer.Option(help="Streamable HTTP instead of stdio.")] = False,
    host: Annotated[str, typer.Option(help="HTTP: the address to bind.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="HTTP: the port.")] = 8765,
    token: Annotated[
        str | None,
        typer.Option(help="HTTP: require 'Authorization: Bearer TOKEN' (else THINK3D_MCP_TOKEN)."),
    ] = None,
) -> None:
    """Serve the 3D toolkit (reconstruct, render_view, ...) to MCP clients (Claude, Cursor, ...)."""
    from think3d.serve.mcp_tools import SceneStore, bearer_guard, build_mcp_server, default_roots
    from think3d.threads import current_threads

    threads = current_threads()
    store = SceneStore(
        roots=default_roots(root),
        backend_options={name: {"threads": threads} for name in ("pi3", "da3", "colmap")},
    )
    server = build_mcp_server(store)
    if not http:
        server.run("stdio")
        return
    import uvicorn

    secret = token or os.environ.get("THINK3D_MCP_TOKEN")
    loopback = host in ("127.0.0.1", "localhost", "::1")
    if not loopback and not secret:
        raise Think3DError(
            f"--host {host} exposes the server beyond this machine: set --token or "
            "THINK3D_MCP_TOKEN (clients then send 'Authorization: Bearer TOKEN')"
        )
    app = server.streamable_http_app(host=host)
    if secret:
        app = bearer_guard(app, secret)
    roots = ", ".join(map(str, store.roots))
    console.print(f"think3d MCP server on http://{host}:{port}/mcp (roots: {roots})")
    uvicorn.run(app, host=host, port=port, log_level="warning")


@app.command()
def serve(
    model: Annotated[str, typer.Option(help="The backend model spec (see README).")],
    api_key: Annotated[str | None, typer.Option(help="Backend API key.")] = None,
    max_renders: Annotated[int, typer.Option(min=0, max=64, help="Render budget K.")] = 3,
    policy: Annotated[str, typer.Option(help="think3d, no-tools, self-refine, fixed, random.")] = (
        "think3d"
    ),
    protocol: Annotated[str | None, typer.Option(help="native or text.")] = None,
    views: Annotated[str, typer.Option(help="'ours' or 'paper'.")] = "ours",
    backend: BackendOption = DEFAULT_BACKEND,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
    host: Annotated[str, typer.Option(help="Address to bind.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="Port.")] = 8100,
    out: Annotated[Path, typer.Option(help="Folder for the trajectories.")] = Path("runs/serve"),
    concurrency: Annotated[
        int, typer.Option(min=1, max=1024, help="Episodes in flight at once.")
    ] = 16,
    fetch_urls: Annotated[
        bool, typer.Option(help="Fetch http(s) image URLs (off: data URLs only).")
    ] = False,
    timeout: Annotated[float, typer.Option(help="Seconds per backend request.")] = 120.0,
) -> None:
    """Serve Think3D(model) as an OpenAI-compatible chat model (lmms-eval, VLMEvalKit, ...)."""
    from think3d.agent import Policy, Think3DAgent
    from think3d.models.spec import create_model, parse_model_spec
    from think3d.serve.chat_endpoint import ServeSettings, build_app, served_name

    _check_finite(positive=True, timeout=timeout)
    spec = parse_model_spec(model)
    chat = create_model(spec, api_key=api_key, timeout=timeout)
    agent = Think3DAgent(
        chat,
        protocol=protocol or spec.default_protocol,  # type: ignore[arg-type]
        max_renders=max_renders,
        policy=Policy(policy),  # type: ignore[arg-type]
        tool=_tool(None, views),
    )
    reconstructor = (
        None
        if policy in ("no-tools", "self-refine")
        else _reconstructor(backend, weights, device, preset)
    )
    settings = ServeSettings(
        name=served_name(model), out=out, concurrency=concurrency, fetch_urls=fetch_urls
    )
    import uvicorn

    console.print(
        f"Think3D({spec.model}) as {settings.name} on http://{host}:{port}/v1 "
        f"(trajectories in {out})"
    )
    uvicorn.run(
        build_app(agent, reconstructor or backend, settings),
        host=host,
        port=port,
        log_level="warning",
    )


@app.command()
def view(
    scene_path: Annotated[
        Path | None, typer.Argument(help="A scene .npz (or give --trajectory / --run).")
    ] = None,
    trajectory: Annotated[
        Path | None, typer.Option(help="An episode folder (think3d ask/eval) to step through.")
    ] = None,
    run: Annotated[
        Path | None, typer.Option(help="An eval run: every requested viewpoint on one sample.")
    ] = None,
    sample: Annotated[
        str | None, typer.Option(help="--run: the sample id (default: first).")
    ] = None,
    host: Annotated[str, typer.Option(help="Address to bind.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="Port.")] = 8080,
    max_points: Annotated[
        int, typer.Option(min=1000, help="Points sent to the browser (an even subsample).")
    ] = 300_000,
    share: Annotated[bool, typer.Option(help="Also make a public viser share URL.")] = False,
) -> None:
    """Open an interactive 3D viewer of a scene, an episode or a run's viewpoints (viser)."""
    from think3d.viz.viewer import Think3DViewer, open_view_inputs

    started = time.perf_counter()
    inputs = open_view_inputs(scene_path, trajectory, run, sample)
    viewer = Think3DViewer(
        inputs.scene,
        host=host,
        port=port,
        images=inputs.images,
        views=inputs.views,
        max_points=max_points,
        title=inputs.title,
        heatmap=inputs.heatmap,
    )
    output.print(
        f"think3d viewer on [bold]{viewer.url}[/] ({inputs.scene.num_points:,} points, ready in "
        f"{time.perf_counter() - started:.1f} s); Ctrl-C to stop"
    )
    if share:
        output.print(f"share URL: {viewer.server.request_share_url()}")
    try:
        while True:
            time.sleep(1.0)
    finally:
        viewer.stop()


@app.command()
def warmup() -> None:
    """Compile the render kernels once (numba caches them on disk), so that the first render of
    every later process takes milliseconds instead of seconds."""
    from think3d.render import RenderOptions, render_view
    from think3d.synthetic import demo_room

    started = time.perf_counter()
    scene = demo_room(48, 36)
    # Every kernel variant: global views with glyphs, ego views, fixed and depth-scaled splats.
    for mode, splat, size in (("global", 3, 64), ("ego", 1, 48), ("global", 1, 32)):
        render_view(
            scene, 1, mode, 30.0, 20.0, size, options=RenderOptions(splat=splat, point_size="auto")
        )
    output.print(f"[green]render kernels ready[/] ({time.perf_counter() - started:.1f} s)")


@app.command()
def info(scene_path: SceneArgument) -> None:
    """Summarise a scene: points, cameras, bounds, source."""
    from think3d.scene import load_scene

    scene = load_scene(scene_path)
    table = Table(title=f"{scene_path}  ·  {scene.num_points:,} points")
    for column in ("camera", "size", "center (world)", "forward", "fx, fy"):
        table.add_column(column)
    for number, camera in enumerate(scene.cameras, start=1):
        table.add_row(
            str(number),
            f"{camera.width}x{camera.height}",
            "  ".join(f"{v:+.3f}" for v in camera.t),
            "  ".join(f"{v:+.2f}" for v in camera.forward),
            f"{camera.K[0, 0]:.1f}, {camera.K[1, 1]:.1f}",
        )
    output.print(table)
    low, high = scene.points.min(axis=0), scene.points.max(axis=0)
    output.print(
        f"bounds {low.round(3).tolist()} .. {high.round(3).tolist()}; robust center "
        f"{scene.center.round(3).tolist()}, radius {scene.radius:.3f}"
    )
    output.print(f"source {dict(scene.source)}")


@app.command()
def export(
    scene_path: SceneArgument,
    ply: Annotated[Path | None, typer.Option(help="Write the points as binary PLY.")] = None,
    cameras: Annotated[Path | None, typer.Option(help="Write the cameras as JSON.")] = None,
) -> None:
    """Export a scene's points (PLY, for Open3D/MeshLab) and cameras (JSON)."""
    from think3d.scene import load_scene

    if ply is None and cameras is None:
        raise Think3DError("nothing to export; pass --ply FILE and/or --cameras FILE")
    scene = load_scene(scene_path)
    if ply is not None:
        output.print(f"[green]wrote[/] {scene.export_ply(ply)}")
    if cameras is not None:
        output.print(f"[green]wrote[/] {scene.export_cameras_json(cameras)}")


def _shard(shard: str) -> tuple[int, int]:
    """``"i/n"`` → ``(i, n)``: this process takes every n-th item, starting at i."""
    index, _, count = shard.partition("/")
    if not (index.isdigit() and count.isdigit() and int(index) < int(count)):
        raise Think3DError(f"--shard {shard!r}: use i/n with 0 <= i < n, e.g. 0/4")
    return int(index), int(count)


def _check_inputs(images: list[Path] | None, video: Path | None) -> None:
    if bool(images) == (video is not None):
        raise Think3DError("pass either IMAGES... or --video FILE (with --frames N)")


def _load_inputs(images: list[Path] | None, video: Path | None, frames: int) -> list:
    """The input images as RGB arrays: the given files, or frames sampled from the video."""
    from think3d.recon.preprocess import load_images, sample_video_frames

    return sample_video_frames(video, frames) if video else load_images(images or [])


def _reconstructor(
    backend: str, weights: Path | None, device: str, preset: str = "small", dtype: str = "auto"
):
    """A reconstruction backend from the command-line options."""
    from think3d.recon import create_backend
    from think3d.threads import current_threads

    options: dict[str, object] = {"threads": current_threads()}
    if backend in ("pi3", "da3"):
        options |= {"weights": weights, "device": device}
        if dtype != "auto":
            import torch

            precisions = {"fp32": torch.float32, "bf16": torch.bfloat16}
            if dtype not in precisions:
                raise Think3DError(f"--dtype: {dtype!r}; use fp32 or bf16")
            options["dtype"] = precisions[dtype]
    if backend == "da3":
        options["preset"] = preset
    return create_backend(backend, **options)


def _view_options(views: str, zoom: float, back_off: bool, fov: float) -> ViewOptions:
    """``--views paper`` is the paper's Eq. 3/4 exactly; ``ours`` takes the fine options."""
    from think3d.geometry import ViewOptions

    if views == "paper":
        if fov != 110.0:
            raise Think3DError("--views paper keeps the anchor's intrinsics; drop --fov")
        return ViewOptions.paper(zoom=zoom)  # no back-off, whatever --back-off says
    if views != "ours":
        raise Think3DError(f"--views: {views!r}; use 'ours' or 'paper'")
    return ViewOptions(zoom=zoom, back_off=back_off, ego_fov_deg=fov)


def _tool(ablation: str | None, views: str):
    """The render tool of ``--ablation`` (a Table 3 row) and ``--views`` (both validated by
    ``ToolSpec``: an unknown name is a one-line error)."""
    from think3d.agent.tool import RENDER_VIEW

    return RENDER_VIEW.ablated(ablation).with_views(views)


def _check_finite(*, positive: bool = False, **values: float) -> None:
    """Numbers from the command line that typer reads as floats but nothing can use (``nan``,
    ``inf``, negative prices; with ``positive``, also 0, as for a timeout)."""
    for name, value in values.items():
        if not math.isfinite(value) or value < 0 or (positive and value == 0):
            flag = "--" + name.replace("_", "-")
            bound = "> 0" if positive else "≥ 0"
            raise Think3DError(f"{flag}: must be a finite number {bound}, got {value}")


def _view_mode(mode: str) -> ViewMode:
    if mode == "global":
        return "global"
    if mode == "ego":
        return "ego"
    raise Think3DError(f"--mode: {mode!r} is not a view mode; use 'global' or 'ego'")


def _progress() -> Progress:
    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    )


def main() -> None:
    """Entry point of the ``think3d`` console script.

    Exit codes: 0 success; 2 a one-line error (bad input, missing file or key, usage, failed
    samples); 1 an internal error (a bug: one line too, ``THINK3D_DEBUG=1`` for the traceback).
    """
    debug = bool(os.environ.get("THINK3D_DEBUG"))
    try:
        code = app(standalone_mode=False)
    except typer.Exit as exc:  # a command that chose its code
        raise SystemExit(exc.exit_code) from None
    except (typer.Abort, KeyboardInterrupt):
        _error("interrupted; rerun the same command to resume an evaluation")
        raise SystemExit(130) from None
    except typer.exceptions.TyperException as exc:  # usage: unknown option, value out of range
        if debug:
            raise
        context = getattr(exc, "ctx", None)
        command = f"{context.command_path} --help" if context else "think3d --help"
        message = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        if not message.strip():  # no arguments at all: the help was printed
            raise SystemExit(2) from None
        _error(f"{redact_text(message)} (see `{command}`)")
        raise SystemExit(2) from None
    except (Think3DError, OSError) as exc:
        if debug:
            raise
        _error(redact_text(str(exc)))
        raise SystemExit(2) from None
    except Exception as exc:  # a bug: still one line, never a traceback
        if debug:
            raise
        _error(
            f"internal error ({type(exc).__name__}: {redact_text(str(exc))[:300]}); rerun with "
            "THINK3D_DEBUG=1 for the traceback and report it"
        )
        raise SystemExit(1) from None
    if isinstance(code, int) and code:  # standalone_mode=False returns --help's and Exit's code
        raise SystemExit(code)


def _error(message: str) -> None:
    """One line on stderr: newlines in a message (from a file, a server) are flattened."""
    flat = " ".join(message.split())
    console.print(f"[bold red]error:[/] {flat}", highlight=False, soft_wrap=True, markup=True)


if __name__ == "__main__":
    main()
