"""What ``think3d view`` shows, read from outside: a scene file, an episode's trajectory (its
scene from the reconstruction cache), a run's viewpoints, or images reconstructed through the
cache. The viewer (:mod:`think3d.viz.viewer`) only draws what this gives it, so that it imports
neither the benchmarks nor the reconstruction.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from think3d.agent.tools import RenderArgs
from think3d.agent.trajectory import Trajectory, load_trajectory
from think3d.errors import InvalidInputError
from think3d.images import decode_image, load_image
from think3d.scene import Scene

if TYPE_CHECKING:
    from think3d.bench.results import ResultRow

__all__ = [
    "EpisodeView",
    "ToolResultView",
    "ViewInputs",
    "episode_tool_results",
    "episode_views",
    "open_view_inputs",
    "reconstructed_view_inputs",
    "run_views",
]


@dataclass(frozen=True)
class ToolResultView:
    """A spatial tool's result in an episode: the tool, its sentence, its JSON object and
    (for the map) its saved image."""

    tool: str
    text: str
    data: Mapping[str, Any]
    image: np.ndarray | None = None


def episode_tool_results(trajectory: Trajectory) -> list[ToolResultView]:
    """A saved episode's spatial tool results, in order."""
    return [
        ToolResultView(
            step.tool,
            step.text,
            step.result or {},
            load_image(step.image.path) if step.image and step.image.path else None,
        )
        for step in trajectory.tool_results
    ]


@dataclass(frozen=True)
class EpisodeView:
    """One render of an episode: its number, arguments, caption and saved image (if any)."""

    number: int
    args: RenderArgs
    caption: str
    image: np.ndarray | None = None


def episode_views(trajectory: Trajectory) -> list[EpisodeView]:
    """A saved episode's renders, in order (a render's image only when the trajectory's own
    folder holds it: :func:`~think3d.agent.trajectory.load_trajectory` decides)."""
    views: list[EpisodeView] = []
    for step in trajectory.renders:
        assert step.arguments is not None  # what Trajectory.renders means
        image = load_image(step.image.path) if step.image and step.image.path else None
        number = step.render_number or len(views) + 1
        views.append(EpisodeView(number, step.arguments, step.text, image))
    return views


def run_views(results: Sequence[ResultRow]) -> list[EpisodeView]:
    """Every viewpoint a run's results requested, numbered in order (captioned by sample)."""
    views: list[EpisodeView] = []
    for row in results:
        for args in row.views:
            views.append(EpisodeView(len(views) + 1, args, row.id))
    return views


@dataclass(frozen=True)
class ViewInputs:
    """What ``think3d view`` shows: a scene, its input images, renders or viewpoints."""

    scene: Scene
    images: list[np.ndarray] | None = None
    views: list[EpisodeView] = field(default_factory=list)
    title: str = "think3d"
    heatmap: np.ndarray | None = None
    tool_results: list[ToolResultView] = field(default_factory=list)


def reconstructed_view_inputs(
    images: Sequence[Any],
    reconstructor: Any,
    progress: Any = None,
    title: str = "think3d",
) -> ViewInputs:
    """``think3d view photos/*.jpg``: the images reconstructed through the cache (a second
    look is free), shown with their photos on the frustums."""
    from think3d.recon import reconstruct

    result = reconstruct(list(images), reconstructor, progress=progress)
    loaded = [np.asarray(image) for image in images]
    return ViewInputs(result.scene, loaded, title=title)


def open_view_inputs(
    scene_path: Path | None,
    trajectory: Path | None = None,
    run: Path | None = None,
    sample: str | None = None,
) -> ViewInputs:
    """Resolve ``think3d view``'s arguments: a scene file; an episode (its scene from the
    reconstruction cache, or ``scene_path``); or a run (one sample's scene, every viewpoint)."""
    from think3d._io import inside
    from think3d.recon.cache import SceneCache
    from think3d.scene import load_scene

    if run is not None:
        from think3d.bench.report import heatmap_counts, heatmap_png
        from think3d.bench.results import read_results

        rows = [r for r in read_results(run) if r.trajectory]
        if not rows:
            raise InvalidInputError(f"{run}: no results with a saved trajectory")
        chosen = next((r for r in rows if r.id == sample), None) if sample else rows[0]
        if chosen is None:
            raise InvalidInputError(f"{run}: no sample {sample!r}")
        assert chosen.trajectory is not None  # rows were filtered on it
        episode = open_view_inputs(scene_path, inside(run, chosen.trajectory))
        heatmap = decode_image(heatmap_png(heatmap_counts(rows), run.name), "heatmap")
        title = f"{run.name}: all viewpoints on {chosen.id}"
        return ViewInputs(episode.scene, episode.images, run_views(rows), title, heatmap)
    if trajectory is not None:
        saved = load_trajectory(trajectory)
        scene: Scene | None = None
        if scene_path is not None:
            scene = load_scene(scene_path)
        else:
            key = saved.reconstruction.get("key")
            try:  # the key is the trajectory's word: the cache refuses one that is not a digest
                scene = SceneCache().get(key) if isinstance(key, str) else None
            except InvalidInputError:
                scene = None
            if scene is None:
                raise InvalidInputError(
                    f"{trajectory}: its scene is not in the reconstruction cache; pass the scene "
                    "file (think3d view SCENE.npz --trajectory ...)"
                )
        paths = [image.path for image in saved.images]
        images = [load_image(p) for p in paths if p is not None]
        usable = images if len(images) == len(paths) == scene.num_cameras else None
        return ViewInputs(
            scene,
            usable,
            episode_views(saved),
            f"episode {saved.task_id}",
            tool_results=episode_tool_results(saved),
        )
    if scene_path is None:
        raise InvalidInputError(
            "give a scene file, images (or --video), --trajectory DIR or --run DIR"
        )
    return ViewInputs(load_scene(scene_path), title=scene_path.name)
