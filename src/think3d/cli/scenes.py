"""``think3d`` commands. Scenes: render, views, demo-scene, info, export, warmup and the viewer."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.table import Table

from think3d.cli._app import (
    BackendOption,
    DeviceOption,
    FramesOption,
    PresetOption,
    SceneArgument,
    WeightsOption,
    _agent_settings,
    _backend_options,
    _check_inputs,
    _progress,
    _view_mode,
    _view_options,
    app,
    console,
    output,
    styled,
)
from think3d.errors import Think3DError
from think3d.limits import MAX_RENDER_SIDE

if TYPE_CHECKING:
    from think3d.geometry import ViewMode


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
    view_preset: Annotated[
        str,
        typer.Option(
            "--views", help="'ours' (back-off, 110° ego) or 'paper' (Eq. 3 about the mean, Eq. 4)."
        ),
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
        view_options=_view_options(view_preset, zoom, back_off, fov),
        render_options=RenderOptions(splat=splat, point_size="auto"),
        glyphs=glyphs,
    )
    elapsed = time.perf_counter() - started
    save_image(result.image, output_path)
    output.print(
        styled(
            "green",
            "wrote",
            f"{output_path}  ({result.camera.width}x{result.camera.height}, camera {camera}, "
            f"{mode}, azimuth {azimuth:g}°, elevation {elevation:g}°, coverage "
            f"{result.coverage:.0%}, {elapsed * 1000:.1f} ms)",
        )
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
        styled(
            "green",
            "wrote",
            f"{output_path}  ({len(rows)} camera rows x {len(CANONICAL_VIEWS)} views)",
        )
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
        scene, photos = demo_room_views(width, height)
    scene.save(output_path)
    for number, photo in enumerate(photos, start=1):
        if images is not None:
            save_image(photo, images / f"image_{number}.png")
    output.print(
        styled(
            "green",
            "wrote",
            f"{output_path}  ({scene.num_points:,} points, {scene.num_cameras} cameras)",
        )
    )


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
        output.print(styled("green", "wrote", scene.export_ply(ply)))
    if cameras is not None:
        output.print(styled("green", "wrote", scene.export_cameras_json(cameras)))


@app.command()
def warmup() -> None:
    """Compile the render kernels once: ahead of time into an extension module (later processes
    render without importing numba), and into numba's JIT cache (the fallback). The install
    runs this."""
    import os

    import numpy as np

    from think3d import _aot
    from think3d.render import RenderOptions, render_view
    from think3d.synthetic import demo_room

    started = time.perf_counter()
    scene = demo_room(48, 36)
    # Every kernel: global views with glyphs, ego views, fixed and depth-scaled splats.
    variants: list[tuple[ViewMode, int, int]] = [
        ("global", 3, 64),
        ("ego", 1, 48),
        ("global", 1, 32),
    ]

    def render_all() -> list[np.ndarray]:
        return [
            render_view(
                scene, 1, mode, 30.0, 20.0, size,
                render_options=RenderOptions(splat=splat, point_size="auto"),
            ).image
            for mode, splat, size in variants
        ]  # fmt: skip

    previous = os.environ.get("THINK3D_KERNELS")
    os.environ["THINK3D_KERNELS"] = "jit"
    _aot.kernels.cache_clear()
    try:
        expected = render_all()
    finally:
        if previous is None:
            del os.environ["THINK3D_KERNELS"]
        else:
            os.environ["THINK3D_KERNELS"] = previous
        _aot.kernels.cache_clear()
    try:
        path = _aot.build()
    except Exception as error:  # no compiler, not Linux, a read-only install: the JIT serves
        output.print(
            styled(
                "yellow",
                "render kernels: not compiled ahead of time",
                f"({error}); renders use numba's JIT (about 0.4 s more before the first "
                "frame of a process)",
            )
        )
    else:
        if any(not np.array_equal(a, b) for a, b in zip(render_all(), expected, strict=True)):
            path.unlink(missing_ok=True)  # never keep kernels that disagree with the source
            _aot.kernels.cache_clear()
            raise Think3DError(
                "the ahead-of-time render kernels disagree with the JIT ones and were removed; "
                "please report this with `think3d --version` and your CPU"
            )
        output.print(f"compiled render kernels: {path}")
    output.print(
        styled("green", "render kernels ready", f"({time.perf_counter() - started:.1f} s)")
    )


@app.command()
def view(
    paths: Annotated[
        list[Path] | None,
        typer.Argument(
            help="A scene .npz, or images to reconstruct (camera order); or give --video, "
            "--trajectory or --run."
        ),
    ] = None,
    video: Annotated[Path | None, typer.Option(help="Reconstruct frames of this video.")] = None,
    frames: FramesOption = 7,
    backend: BackendOption = None,
    preset: PresetOption = "small",
    weights: WeightsOption = None,
    device: DeviceOption = "auto",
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
    share: Annotated[
        bool, typer.Option(help="Also make a public viser share URL (it carries a token).")
    ] = False,
    model: Annotated[
        str | None,
        typer.Option(help="The model the panel's Ask runs (a model spec, as for ask)."),
    ] = None,
    out: Annotated[
        Path, typer.Option(help="Where asked episodes are saved (one folder each).")
    ] = Path("runs/view"),
    token: Annotated[
        str | None,
        typer.Option(
            help="Require ?token=TOKEN in the page's URL (else THINK3D_VIEW_TOKEN); needed "
            "with a --host beyond loopback."
        ),
    ] = None,
) -> None:
    """Open an interactive 3D viewer of a scene, an episode or a run's viewpoints (viser)."""
    from think3d.viz.access import check_access
    from think3d.viz.inputs import open_view_inputs
    from think3d.viz.viewer import Think3DViewer

    started = time.perf_counter()
    token = token or os.environ.get("THINK3D_VIEW_TOKEN") or None
    if share and not token:  # a public URL: only pages that carry the token may connect
        import secrets

        token = secrets.token_urlsafe(16)
    check_access(host, token)  # before anything is loaded or served
    scene_path = paths[0] if paths and len(paths) == 1 and paths[0].suffix == ".npz" else None
    if video is not None or (paths and scene_path is None):
        # Images (or a video): reconstructed through the cache.
        from think3d.images import load_inputs
        from think3d.recon import create_backend
        from think3d.viz.access import progress_server, viewer_url
        from think3d.viz.inputs import reconstructed_view_inputs

        _check_inputs(paths, video)
        # The page is up before the reconstruction: it says how it goes, as the terminal does.
        page = progress_server(host, port, token)
        server = page.server
        output.print(f"think3d viewer on {viewer_url(server, token)} (reconstructing)")
        with console.status("loading images") as status:
            images = load_inputs(paths or [], video, frames)
            options = _backend_options(backend, weights, device, preset)

            def progress(stage: str) -> None:
                status.update(f"{options.name}: {stage}")
                page.update(f"{options.name}: {stage}")

            progress("preparing")
            inputs = reconstructed_view_inputs(
                images,
                create_backend(options),
                progress=progress,
                title=f"{len(images)} images ({options.name})",
            )
            page.update("done")
    else:
        server = None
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
        tool_results=inputs.tool_results,
        agent_settings=_agent_settings(model, timeout=120.0, backend=None) if model else None,
        out=out,
        server=server,
        token=token,
    )
    output.print(
        f"think3d viewer on {viewer.url} ({inputs.scene.num_points:,} points, ready in "
        f"{time.perf_counter() - started:.1f} s); Ctrl-C to stop"
    )
    if share:
        shared = viewer.server.request_share_url()
        output.print(
            f"share URL: {shared.rstrip('/')}/?token={token}" if shared else "no share URL"
        )
    try:
        while True:
            time.sleep(1.0)
    finally:
        viewer.stop()
