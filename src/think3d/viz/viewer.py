"""``think3d view``: an interactive viewer of scenes and episodes, on viser.

It only reads Scene, Camera and trajectory objects and calls the renderer: the point cloud (an
even subsample), every input camera as a frustum (its image on the image plane, its number), world
axes (OpenCV, camera 1 at the origin), and a panel with the tool's own controls whose image is
exactly what ``render_view`` returns for them, with the virtual camera drawn as a frustum. With a
trajectory, each render the model asked for is a numbered frustum carrying its image, and a
slider steps through them; the spatial tools' results are drawn too (named points as labelled
markers, each ``camera_pose`` as a line from the reference camera to the camera, the map in the
panel, every call's JSON); with an eval run, every requested viewpoint of the run is drawn.
The panel's "top-down map" button runs the ``top_down_map`` tool on the scene.

What to show is read by :mod:`think3d.viz.inputs` (scene files, trajectories, runs, images
through the cache) and who may connect is decided by :mod:`think3d.viz.access`: this module
only draws, and imports neither the benchmarks nor the reconstruction.
"""

from __future__ import annotations

import html
import json
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from think3d._checks import is_loopback, is_number
from think3d._redact import redact_text
from think3d.agent.tools import (
    RENDER_SIZE,
    RENDER_VIEW,
    RenderArgs,
    ToolSpec,
    render_tool_view,
    tool_view_camera,
)
from think3d.geometry import gravity_up, make_view
from think3d.render import RenderOptions, render_scene
from think3d.scene import Camera, Scene

# Reading what to show, and guarding who may connect, live in modules of their own; their
# names stay importable from here (the viewer's public API of 0.1).
from think3d.viz.access import (
    ProgressPage,
    _viser,
    progress_server,
    serve_viewer,
    viewer_url,
)
from think3d.viz.inputs import (
    EpisodeView,
    ToolResultView,
    ViewInputs,
    episode_tool_results,
    episode_views,
    open_view_inputs,
    reconstructed_view_inputs,
    run_views,
)

if TYPE_CHECKING:
    from think3d.agent.build import AgentSettings

__all__ = [
    "INITIAL_VIEW",
    "MAX_ASKING",
    "EpisodeView",
    "ProgressPage",
    "Think3DViewer",
    "ToolPanel",
    "ToolResultView",
    "ViewInputs",
    "ViewerCamera",
    "episode_tool_results",
    "episode_views",
    "initial_camera",
    "is_loopback",
    "open_view_inputs",
    "plain",
    "progress_server",
    "reconstructed_view_inputs",
    "run_views",
    "serve_viewer",
    "viewer_url",
]

MAX_ASKING = 2
"""Episodes the viewer's Ask runs at once, over all tabs (one per tab)."""

_INPUT_COLOR = (40, 90, 200)
_ANCHOR_COLOR = (230, 140, 0)
_VIRTUAL_COLOR = (220, 30, 30)
_RENDER_COLOR = (30, 160, 60)
_POINT_COLOR = (230, 20, 20)
_POSE_COLOR = (250, 180, 0)


# Links and images need brackets, code spans backticks; emphasis is only formatting.
_MARKDOWN_SPECIAL = frozenset("\\`[]")
_HTML_SPECIAL = {"<": "&lt;", ">": "&gt;", "&": "&amp;", '"': "&quot;", "'": "&#39;"}


def _call_line(name: str, arguments: str) -> str:
    """A tool call in the panel; a run_python cell's code as code (an HTML ``<pre>`` block:
    markdown leaves it alone, and every character of the code is an HTML entity or itself)."""
    if name == "run_python":
        from think3d._json import parse_json

        parsed, problem = parse_json(arguments)
        if problem is None and isinstance(parsed, dict) and isinstance(parsed.get("code"), str):
            code = html.escape(parsed["code"][:2000], quote=True)
            return f"\n  → run_python:\n\n<pre><code>{code}</code></pre>\n"
    return f"\n  → {plain(name)}({plain(arguments[:200])})"


def plain(text: object) -> str:
    """``text`` as markdown that shows it literally: viser renders raw HTML in markdown, so a
    task id or a model reply holding ``<img src=…>`` (or markdown's ``![](…)``) would make the
    browser fetch a URL. HTML's specials become entities, markdown's link, image and code
    brackets are backslash-escaped; everything from data or a model is shown through here."""
    out = []
    for character in str(text):
        if character in _HTML_SPECIAL:
            out.append(_HTML_SPECIAL[character])
        elif character in _MARKDOWN_SPECIAL:
            out.append("\\" + character)
        else:
            out.append(character)
    return "".join(out)


def _wxyz(camera: Camera) -> np.ndarray:
    viser = _viser()
    return viser.transforms.SO3.from_matrix(camera.R).wxyz


INITIAL_VIEW = RenderArgs(camera=1, mode="global", azimuth=0.0, elevation=30.0)
"""The viewer's first frame (and its "reset view"): the tool's own global view of camera 1
from 30° above, ``render_view(1, "global", 0, 30)``; it frames the whole scene (the view backs
off until most of it fits, and what lies between is cut away by the camera's near plane)."""


@dataclass(frozen=True)
class ViewerCamera:
    """A pose of the browser's camera in world coordinates: where it is, the point it looks
    at, the up direction it orbits about (the scene's gravity), its vertical field of view
    (radians) and its near plane."""

    position: np.ndarray
    look_at: np.ndarray
    up: np.ndarray
    fov: float
    near: float

    @classmethod
    def of(cls, camera: Camera, near: float | None, scene: Scene) -> ViewerCamera:
        """The browser camera that sees what ``camera`` sees (``near``: a cutaway plane)."""
        distance = max(float(np.linalg.norm(scene.center - camera.t)), 1e-3)
        return cls(
            position=np.asarray(camera.t, dtype=np.float64),
            look_at=np.asarray(camera.t + camera.forward * distance, dtype=np.float64),
            # The orbit's up, not the camera's tilt: the scene's gravity, so the floor is down.
            up=gravity_up(scene),
            fov=float(2 * np.arctan2(camera.height / 2, camera.K[1, 1])),
            near=float(near) if near else max(1e-3, 1e-3 * float(scene.radius)),
        )

    def apply(self, target: Any) -> None:
        """Set a viser camera (a client's, or the server's initial camera) to this pose."""
        target.position = self.position
        target.look_at = self.look_at
        if hasattr(target, "up_direction"):
            target.up_direction = self.up
        else:
            target.up = self.up
        target.fov = self.fov
        target.near = self.near


_FRAMED_VIEWS = 256
"""Viewpoints the first frame makes room for (a run can hold thousands: its first ones)."""


def initial_camera(
    scene: Scene,
    tool: ToolSpec = RENDER_VIEW,
    size: int = RENDER_SIZE,
    include: Sequence[np.ndarray] = (),
    margin: float = 0.0,
) -> ViewerCamera:
    """The viewer's first frame: :data:`INITIAL_VIEW` as the render tool makes it, backed off
    along its axis until every point of ``include`` (an episode's viewpoints), with ``margin``
    around it, lies in front of the camera within 90 % of its vertical half field of view in
    every direction."""
    args = INITIAL_VIEW
    view = make_view(scene, args.camera, args.mode, args.azimuth, args.elevation, size,
                     view_options=tool.view_options)  # fmt: skip
    camera = view.camera
    if len(include):
        local = camera.world_to_camera(np.asarray(include, dtype=np.float64).reshape(-1, 3))
        # Within the cone of the vertical field of view: inside the frame for any window
        # at least as wide as it is tall (the browser's aspect is not known here).
        tan_half = 0.9 * camera.height / 2 / camera.K[1, 1]
        # Moved back by d, a point's depth is z + d: it fits when r + margin <= tan * (z + d).
        needed = (np.hypot(local[:, 0], local[:, 1]) + margin) / tan_half - local[:, 2]
        needed = np.maximum(needed, margin - local[:, 2])  # and in front of the camera
        back = float(max(0.0, needed.max()))
        if back > 0:
            camera = replace(camera, t=camera.t - camera.forward * back)
            # The cutaway plane stays where it was in the world, but never cuts a viewpoint.
            nearest = float(local[:, 2].min()) + back - margin
            near = min((view.near or 0.0) + back, nearest) if view.near else None
            return ViewerCamera.of(camera, max(near, 1e-3) if near else None, scene)
    return ViewerCamera.of(camera, view.near, scene)


@dataclass
class ToolPanel:
    """One browser tab's panel: the render tool's own controls, with its image on top and the
    chosen camera's input image below them, a "reset view" and a "go to camera" button. Each
    connected client gets its own (viser's per-client GUI), so tabs never share sliders."""

    viewer: Think3DViewer
    gui: Any
    scene_api: Any
    client: Any = None
    handles: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        viewer, gui = self.viewer, self.gui
        scene = viewer.scene
        gui.add_markdown(
            f"**{plain(viewer.title)}** · {scene.num_points:,} points, {scene.num_cameras} cameras"
        )
        with gui.add_folder("render_view"):
            first, _ = render_tool_view(viewer.tool, scene, INITIAL_VIEW, 1, viewer.render_size)
            # The image first, already rendered: no empty block before the first update.
            self.panel = gui.add_image(first.image, label="render_view")
            self.camera = gui.add_dropdown(
                "camera", [str(k) for k in range(1, scene.num_cameras + 1)], initial_value="1"
            )
            modes = list(viewer.tool.modes)
            self.mode = gui.add_dropdown("mode", modes, initial_value=INITIAL_VIEW.mode)
            self.azimuth = gui.add_slider("azimuth", -180, 180, 5, INITIAL_VIEW.azimuth)
            self.elevation = gui.add_slider("elevation", -90, 90, 5, INITIAL_VIEW.elevation)
            self.call = gui.add_text("tool call", "", multiline=True, disabled=True)
            copy = gui.add_button("copy tool call")
        with gui.add_folder("input image"):
            self.input = gui.add_image(viewer.input_image(1), label="camera 1")
            go = gui.add_button("go to camera")
            reset = gui.add_button("reset view")
        for handle in (self.camera, self.mode, self.azimuth, self.elevation):
            handle.on_update(lambda _event: self.update())
        self.camera.on_update(lambda _event: self._show_input())

        copy.on_click(
            lambda event: event.client.add_notification(
                "tool call", self.call.value, auto_close_seconds=8
            )
        )
        go.on_click(lambda event: self.go_to_camera(int(self.camera.value), event.client))
        reset.on_click(lambda event: self.reset_view(event.client))
        draw_map = gui.add_button("top-down map")
        draw_map.on_click(lambda _event: self.show_map())
        if viewer.views:
            self.step = gui.add_slider("render", 1, len(viewer.views), 1, 1)
            self.step.on_update(lambda _event: self.show_view(int(self.step.value)))
        self._add_ask()
        self.update()

    # -- asking a question ---------------------------------------------------------------------

    def _add_ask(self) -> None:
        gui = self.gui
        settings = self.viewer.agent_settings
        with gui.add_folder("ask"):
            # The model is the one `think3d view --model` named, shown, never typed: a field
            # that any page driving this viewer could fill would send the user's API keys to
            # whatever server it names.
            named = plain(settings.model) if settings else "none: start think3d view with --model"
            gui.add_markdown(f"model: {named}")
            self.question = gui.add_text("question", "", multiline=True)
            self.options = gui.add_text("options", "", hint="comma-separated, lettered A, B, ...")
            button = gui.add_button("Ask", disabled=settings is None)
            self.status = gui.add_markdown("")
            self.log = gui.add_markdown("")
            self.seen = gui.add_image(np.zeros((8, 8, 3), np.uint8), label="the agent's view",
                                      visible=False)  # fmt: skip
        button.on_click(lambda _event: self.ask())
        self.lines: list[str] = []
        self.asking: threading.Thread | None = None

    def ask(
        self,
        question: str | None = None,
        options: Sequence[str] | None = None,
        model: str | None = None,
    ) -> threading.Thread | None:
        """Run the agent ``think3d ask`` runs on this scene with the viewer's model
        (:attr:`Think3DViewer.agent_settings`), in a worker thread: each step shows in the panel
        as it happens (text, tool calls, renders, with their frustums in the 3D view), the
        trajectory is saved under the viewer's ``out`` like ``ask``'s. A failure shows in the
        panel; the viewer keeps serving. One episode at a time per panel and at most
        :data:`MAX_ASKING` in the whole viewer: a further click is refused in the panel
        (``None`` is returned). The thread is returned (tests wait).

        ``model`` is deprecated (the viewer asks only its configured model): set
        ``agent_settings`` instead.
        """
        from think3d.agent.build import AgentSettings, ask_question
        from think3d.viz.trajectory_page import write_trajectory_page

        viewer = self.viewer
        if model is not None:
            import warnings

            warnings.warn(
                "ToolPanel.ask(model=...) is deprecated and will be removed in 0.next+1: the "
                "viewer asks the model of Think3DViewer.agent_settings (think3d view --model)",
                DeprecationWarning,
                stacklevel=2,
            )
        settings = viewer.agent_settings
        if model is not None:
            settings = replace(settings or AgentSettings(model=model), model=model)
        if settings is None:
            self.status.content = "no model: start think3d view with --model to ask"
            return None
        if self.asking is not None and self.asking.is_alive():
            self.status.content = "an episode is running in this tab; wait for its answer"
            return None
        if not viewer.asking.acquire(blocking=False):
            self.status.content = (
                f"{MAX_ASKING} episodes are running in this viewer; ask again when one ends"
            )
            return None
        question = self.question.value if question is None else question
        if options is None:
            options = [o.strip() for o in self.options.value.split(",") if o.strip()]
        self.lines = []
        self.log.content = ""

        def work() -> None:
            try:
                chosen = replace(settings, backend=None)
                self.status.content = f"asking {plain(chosen.model)} ..."
                episode = ask_question(
                    chosen, question, list(options), images=viewer.task_images(),
                    scene=viewer.scene, on_step=self._show_step,
                )  # fmt: skip
                folder = viewer.out / f"{time.strftime('%Y%m%d-%H%M%S')}-{episode.task.id}"
                episode.save(folder)
                write_trajectory_page(folder)
                choice = episode.answer.choice if episode.answer else None
                self.status.content = (
                    f"**answer: {plain(choice or '(none)')}** ({episode.status}, "
                    f"{len(episode.renders)} renders); saved {plain(folder)}"
                )
                if episode.error:
                    self.status.content += f"\n\nerror: {plain(redact_text(episode.error))}"
                self.folder = folder
            except Exception as exc:  # a bad key, an unknown model: said here, never a crash
                self.status.content = f"error: {plain(redact_text(str(exc)))}"
            finally:
                viewer.asking.release()

        thread = threading.Thread(target=work, daemon=True, name="think3d-ask")
        self.asking = thread
        thread.start()
        return thread

    def _show_step(self, step: Any) -> None:
        """One step of the live episode, in the panel (and a render's frustum in 3D); every
        text is shown as text (:func:`plain`)."""
        from think3d.agent.episode import ModelStep, ObservationStep
        from think3d.images import decode_image

        if isinstance(step, ModelStep):
            calls = "".join(_call_line(c.name, c.arguments) for c in step.tool_calls)
            self.lines.append(f"**model**: {plain(step.reply.text[:600])}{calls}")
        elif isinstance(step, ObservationStep):
            self.lines.append(f"*{plain(step.tool)}*: {plain(step.text[:400])}")
            if step.image is not None:
                self.seen.image = decode_image(step.image.data)
                self.seen.visible = True
            if step.args is not None:
                camera = tool_view_camera(self.viewer.tool, self.viewer.scene, step.args,
                                          self.viewer.render_size)  # fmt: skip
                number = step.render_number or len(self.lines)
                self.handles[f"asked {number}"] = self.viewer._frustum(
                    f"/asked/{number}", camera, _RENDER_COLOR, None, self.scene_api
                )
        else:
            self.lines.append(f"*think3d*: {plain(getattr(step, 'text', '')[:300])}")
        self.log.content = "\n\n".join(self.lines)

    def arguments(self) -> RenderArgs:
        return RenderArgs(
            camera=int(self.camera.value),
            mode=self.mode.value,
            azimuth=float(self.azimuth.value),
            elevation=float(self.elevation.value),
        )

    def update(self) -> np.ndarray:
        """Render the panel's view (as the tool does), move its virtual frustum; the image."""
        viewer, args = self.viewer, self.arguments()
        result, caption = render_tool_view(viewer.tool, viewer.scene, args, 1, viewer.render_size)
        self.panel.image = result.image
        self.call.value = json.dumps({"name": viewer.tool.name, "arguments": args.to_json()})
        self.handles["virtual"] = viewer._frustum(
            "/virtual", result.camera, _VIRTUAL_COLOR, None, self.scene_api
        )
        self.last_caption = caption
        return result.image

    def _show_input(self) -> None:
        number = int(self.camera.value)
        self.input.image = self.viewer.input_image(number)
        self.input.label = f"camera {number}"

    def go_to_camera(self, number: int, client: Any = None) -> ViewerCamera:
        """Put the browser camera at input camera ``number``: the 3D view then matches image
        ``number``."""
        camera = self.viewer.scene.camera(number)
        pose = ViewerCamera.of(camera, None, self.viewer.scene)
        target = client if client is not None else self.client
        if target is not None:
            pose.apply(target.camera)
        return pose

    def reset_view(self, client: Any = None) -> ViewerCamera:
        """Back to the first frame (:data:`INITIAL_VIEW`)."""
        pose = self.viewer.initial
        target = client if client is not None else self.client
        if target is not None:
            pose.apply(target.camera)
        return pose

    def show_view(self, number: int) -> None:
        """Set the panel to render ``number`` of the episode (highlighted in the scene)."""
        view = self.viewer.views[number - 1]
        self.camera.value, self.mode.value = str(view.args.camera), view.args.mode
        self.azimuth.value, self.elevation.value = view.args.azimuth, view.args.elevation
        for other in self.viewer.views:
            handle = self.viewer.handles[f"render {other.number}"]
            handle.color = _VIRTUAL_COLOR if other.number == number else _RENDER_COLOR
        self.update()

    def show_map(self) -> np.ndarray:
        """Run the ``top_down_map`` tool on the scene (with the episode's named points) and
        show its image and JSON in the panel."""
        from think3d.spatial import Place, top_down_map

        viewer = self.viewer
        places = []
        for result in viewer.tool_results:  # the episode's named points, where it found them
            position = _position(result.data.get("position_world"))
            if result.tool == "locate" and position is not None:
                places.append(Place(str(result.data.get("point", "?"))[:12], tuple(position)))
        drawn = top_down_map(viewer.scene, places, size=max(64, viewer.render_size))
        if "map" not in self.handles:
            self.handles["map"] = self.gui.add_image(drawn.image, label="top_down_map")
        self.handles["map"].image = drawn.image
        self.call.value = json.dumps({"name": "top_down_map", "result": drawn.to_json()})
        return drawn.image


@dataclass
class Think3DViewer:
    """A running viewer of ``scene``.

    Args:
        scene: what to show.
        images: the input images (camera k's image on its frustum); default: the scene seen from
            each camera, rendered.
        views: an episode's renders (``episode_views``) or a run's requested viewpoints.
        max_points: points sent to the browser (an even subsample).
        tool: the render tool whose controls the panel offers.
        agent_settings: the agent the panel's "Ask" runs (``--model``; the model field may
            name another); ``None``: only the model field says which.
        out: where asked episodes are saved (one folder each, as ``think3d ask --out``).
        server: a viser server already serving (:func:`progress_server`: the page showed the
            reconstruction's progress); ``None``: a new one on ``host``:``port``.

    The scene's up is its estimated gravity (:func:`~think3d.geometry.gravity_up`), so the floor
    is down; every new tab opens on :func:`initial_camera` and gets its own :class:`ToolPanel`
    (``panels``, by client id); :meth:`open_panel` makes one without a browser (tests, scripts).
    """

    scene: Scene
    host: str = "127.0.0.1"
    port: int = 8080
    images: Sequence[np.ndarray] | None = None
    views: Sequence[EpisodeView] = ()
    max_points: int = 300_000
    tool: ToolSpec = RENDER_VIEW
    render_size: int = RENDER_SIZE
    title: str = "think3d"
    heatmap: np.ndarray | None = None
    tool_results: Sequence[ToolResultView] = ()
    agent_settings: AgentSettings | None = None
    out: Path = Path("runs/view")
    server: Any = None
    token: str | None = None
    handles: dict[str, Any] = field(default_factory=dict)
    panels: dict[int, ToolPanel] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.server is None:  # else one already serving (a reconstruction's progress)
            self.server = serve_viewer(self.host, self.port, self.token)
        self.asking = threading.BoundedSemaphore(MAX_ASKING)
        self.size = max(float(self.scene.radius) * 0.08, 1e-3)
        self.server.scene.set_up_direction(tuple(float(v) for v in gravity_up(self.scene)))
        # With an episode, the first frame holds every viewpoint the agent used too.
        centers = [
            tool_view_camera(self.tool, self.scene, view.args, self.render_size).t
            for view in self.views[:_FRAMED_VIEWS]
        ]
        self.initial = initial_camera(
            self.scene, self.tool, self.render_size, include=centers, margin=2 * self.size
        )
        self.initial.apply(self.server.initial_camera)
        self._thumbnails: dict[int, np.ndarray] = {}
        self._add_scene()
        if self.views:
            self._add_views()
        if self.tool_results:
            self._add_tool_results()
        if self.heatmap is not None:
            self.server.gui.add_image(self.heatmap, label="azimuth x elevation of the requests")
        self.server.on_client_connect(self._connect)
        self.server.on_client_disconnect(lambda client: self.panels.pop(client.client_id, None))

    def _connect(self, client: Any) -> None:
        if client.client_id in getattr(self.server, "_think3d_refused", ()):
            return  # refused at the handshake (foreign origin, no token): no panel, no scene
        self.initial.apply(client.camera)
        self.panels[client.client_id] = ToolPanel(self, client.gui, client.scene, client)

    def open_panel(self) -> ToolPanel:
        """A panel on the server's shared GUI (every tab sees it): for scripts and tests."""
        return ToolPanel(self, self.server.gui, self.server.scene)

    @property
    def url(self) -> str:
        """The page's address (with ``?token=…`` when the viewer needs one)."""
        return viewer_url(self.server, self.token)

    def task_images(self) -> list[np.ndarray]:
        """The images a question is asked about: the input photos, else each camera's view of
        the scene rendered at its own resolution."""
        if self.images:
            return [np.asarray(image) for image in self.images]
        return [render_scene(self.scene, camera).image for camera in self.scene.cameras]

    def input_image(self, number: int) -> np.ndarray:
        """Input image ``number`` as a panel thumbnail."""
        if number not in self._thumbnails:
            camera = self.scene.camera(number)
            if self.images:
                from PIL import Image

                image = Image.fromarray(np.asarray(self.images[number - 1]))
                image.thumbnail((320, 320))
                self._thumbnails[number] = np.asarray(image)
            else:
                self._thumbnails[number] = self._camera_image(camera)
        return self._thumbnails[number]

    # -- the 3D scene --------------------------------------------------------------------------

    def _add_scene(self) -> None:
        scene = self.scene
        step = max(1, -(-scene.num_points // self.max_points))  # ceil: at most max_points
        self.handles["points"] = self.server.scene.add_point_cloud(
            "/points",
            scene.points[::step],
            scene.colors[::step],
            point_size=float(scene.point_spacing) * 1.5 * max(1.0, step**0.5),
            point_shape="square",
        )
        self.server.scene.add_frame(
            "/world", axes_length=self.size * 4, axes_radius=self.size * 0.1
        )
        for number, camera in enumerate(scene.cameras, start=1):
            image = self.images[number - 1] if self.images else self._camera_image(camera)
            self.handles[f"camera {number}"] = self._frustum(
                f"/cameras/{number}", camera, _INPUT_COLOR, image
            )
            self.server.scene.add_label(f"/cameras/{number}/label", str(number), position=camera.t)

    def _camera_image(self, camera: Camera) -> np.ndarray:
        small = camera.resized(*_thumbnail(camera.width, camera.height))
        return render_scene(self.scene, small, render_options=RenderOptions(splat=2)).image

    def _frustum(
        self,
        name: str,
        camera: Camera,
        color: tuple[int, int, int],
        image: np.ndarray | None,
        scene_api: Any = None,
    ) -> Any:
        fov = 2 * np.arctan2(camera.height / 2, camera.K[1, 1])
        return (scene_api or self.server.scene).add_camera_frustum(
            name,
            fov=float(fov),
            aspect=camera.width / camera.height,
            scale=self.size,
            color=color,
            image=image,
            wxyz=_wxyz(camera),
            position=camera.t,
        )

    # -- episodes and runs ---------------------------------------------------------------------

    def _add_views(self) -> None:
        for view in self.views:  # a run can hold thousands: cameras only, no renders
            camera = tool_view_camera(self.tool, self.scene, view.args, self.render_size)
            self.handles[f"render {view.number}"] = self._frustum(
                f"/renders/{view.number}", camera, _RENDER_COLOR, view.image
            )
            self.server.scene.add_label(
                f"/renders/{view.number}/label", f"R{view.number}", position=camera.t
            )

    def _add_tool_results(self) -> None:
        """Named points as labelled markers, camera poses as lines between frustums, maps and
        every call's JSON in the panel. The values come from a file: only well-formed ones are
        drawn."""
        lines: list[str] = []
        for number, result in enumerate(self.tool_results, start=1):
            lines.append(json.dumps({"tool": result.tool, "result": dict(result.data)}))
            data = result.data
            if result.tool == "locate" and _position(data.get("position_world")) is not None:
                position = _position(data["position_world"])
                name = f"{data.get('point', '?')}" + (
                    f" ({data['label']})" if isinstance(data.get("label"), str) else ""
                )
                self.handles[f"point {number}"] = self.server.scene.add_icosphere(
                    f"/points_named/{number}", radius=self.size * 0.12, color=_POINT_COLOR,
                    position=position,
                )  # fmt: skip
                self.server.scene.add_label(
                    f"/points_named/{number}/label", name[:60], position=position
                )
            elif result.tool == "camera_pose":
                ends = [
                    _camera_number(data.get(key), self.scene) for key in ("relative_to", "camera")
                ]
                if None not in ends:
                    start, end = (self.scene.camera(k).t for k in ends if k is not None)
                    self.handles[f"pose {number}"] = self.server.scene.add_line_segments(
                        f"/poses/{number}", np.array([[start, end]], dtype=np.float32),
                        colors=_POSE_COLOR, thickness=self.size * 0.05,
                    )  # fmt: skip
            elif result.image is not None:
                self.handles[f"map {number}"] = self.server.gui.add_image(
                    result.image, label=f"{result.tool} ({number})"
                )
        self.handles["tool results"] = self.server.gui.add_text(
            "spatial tool results", "\n".join(lines), multiline=True, disabled=True
        )

    def stop(self) -> None:
        self.server.stop()


def _position(value: object) -> np.ndarray | None:
    """Three finite numbers from a file, or ``None``."""
    if not isinstance(value, list) or len(value) != 3 or not all(is_number(v) for v in value):
        return None
    return np.asarray(value, dtype=np.float64)


def _camera_number(value: object, scene: Scene) -> int | None:
    if isinstance(value, bool) or not isinstance(value, int):
        return None
    return value if 1 <= value <= scene.num_cameras else None


def _thumbnail(width: int, height: int, long_side: int = 160) -> tuple[int, int]:
    scale = long_side / max(width, height)
    return max(1, round(width * scale)), max(1, round(height * scale))
