"""`think3d view` on loopback: the scene, the tool panel (exactly render_view), episodes, runs,
and a screenshot in headless Chromium (WebGL in software)."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

pytest.importorskip("viser")

from think3d.agent import SceneSource, Task, Think3DAgent
from think3d.agent.tools import RENDER_VIEW, RenderArgs, render_tool_view
from think3d.viz.viewer import Think3DViewer, open_view_inputs

from ..agent.conftest import make_model
from ..chat_server import ChatServer, error, reply
from ..test_cli import think3d

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture
def viewer(room):
    opened = Think3DViewer(room, port=free_port(), max_points=5_000)
    yield opened
    opened.stop()


def test_the_scene_the_cameras_and_the_panel_is_exactly_render_view(viewer, room):
    assert all(f"camera {k}" in viewer.handles for k in range(1, 5))
    assert room.num_points > 5_000 and len(viewer.handles["points"].points) <= 5_000
    panel = viewer.open_panel()
    assert "virtual" in panel.handles
    panel.camera.value, panel.mode.value = "3", "ego"
    panel.azimuth.value, panel.elevation.value = 60, -20  # each fires the panel's update
    expected, _ = render_tool_view(RENDER_VIEW, room, RenderArgs(3, "ego", 60.0, -20.0), 1, 512)
    assert np.array_equal(panel.panel.image, expected.image)
    call = json.loads(panel.call.value)
    assert call == {
        "name": "render_view",
        "arguments": {"camera": 3, "mode": "ego", "azimuth": 60.0, "elevation": -20.0},
    }
    assert np.allclose(panel.handles["virtual"].position, expected.camera.t, atol=1e-5)
    assert np.array_equal(panel.input.image, viewer.input_image(3))  # the chosen camera's


@pytest.fixture
def episode_folder(room, room_images, tmp_path) -> Path:
    script = [
        reply("", [{"arguments": {"camera": 2, "mode": "global", "azimuth": 45, "elevation": 30}}]),
        reply("", [{"arguments": {"camera": 1, "mode": "ego", "azimuth": -30, "elevation": 0}}]),
        reply("<answer>B</answer>"),
    ]
    task = Task.from_images(room_images, "Where?", {"A": "l", "B": "r"}, id="q7")
    with ChatServer(script) as server:
        episode = Think3DAgent(make_model(server)).run(task, SceneSource.fixed(room))
    folder = tmp_path / "run" / "trajectories" / "q7__run0"
    episode.save(folder)
    return folder


def test_an_episode_has_one_frustum_per_render_at_its_pose(episode_folder, room, tmp_path):
    scene_file = room.save(tmp_path / "room.npz")
    inputs = open_view_inputs(scene_file, episode_folder)
    assert [v.args for v in inputs.views] == [
        RenderArgs(2, "global", 45.0, 30.0),
        RenderArgs(1, "ego", -30.0, 0.0),
    ]
    assert inputs.images is not None and len(inputs.images) == 4
    viewer = Think3DViewer(inputs.scene, port=free_port(), images=inputs.images, views=inputs.views)
    try:
        for view in inputs.views:
            expected, _ = render_tool_view(RENDER_VIEW, room, view.args, view.number, 512)
            handle = viewer.handles[f"render {view.number}"]
            assert np.allclose(handle.position, expected.camera.t, atol=1e-5)
        panel = viewer.open_panel()
        panel.show_view(2)
        expected, _ = render_tool_view(RENDER_VIEW, room, inputs.views[1].args, 1, 512)
        assert np.array_equal(panel.panel.image, expected.image)
        assert panel.arguments() == inputs.views[1].args
    finally:
        viewer.stop()


def test_a_run_shows_every_requested_viewpoint_and_the_heatmap(episode_folder, room, tmp_path):
    run = episode_folder.parents[1]
    row = {
        "id": "q7", "run": 0, "benchmark": "mindcube", "category": "among", "correct": True,
        "status": "answered", "trajectory": "trajectories/q7__run0",
        "views": [
            {"camera": 2, "mode": "global", "azimuth": 45.0, "elevation": 30.0},
            {"camera": 1, "mode": "ego", "azimuth": -30.0, "elevation": 0.0},
        ],
    }  # fmt: skip
    other = {
        **row,
        "id": "q8",
        "views": [{"camera": 3, "mode": "global", "azimuth": 0, "elevation": 90}],
    }
    (run / "results.jsonl").write_text(json.dumps(row) + "\n" + json.dumps(other) + "\n")
    inputs = open_view_inputs(room.save(tmp_path / "room.npz"), run=run)
    assert [v.caption for v in inputs.views] == ["q7", "q7", "q8"]  # every row's viewpoints
    assert inputs.heatmap is not None and inputs.heatmap.ndim == 3


def test_view_without_anything_to_show_is_a_one_line_error(tmp_path):
    result = think3d("view", cwd=tmp_path)
    assert result.returncode == 2 and "scene file" in result.stderr


def shifted(scene, offset=(20.0, 0.0, 30.0)):
    """``scene`` moved away from the origin (points and cameras alike)."""
    from dataclasses import replace

    from think3d.scene import Scene

    move = np.asarray(offset, dtype=np.float32)
    cameras = tuple(replace(c, t=c.t + move) for c in scene.cameras)
    return Scene(points=scene.points + move, colors=scene.colors, cameras=cameras)


def screenshot(url: str, shot: Path, ready=lambda pixels: pixels.std() > 20) -> np.ndarray:
    """What headless Chromium shows of ``url`` (software WebGL: on two busy cores it can miss a
    short budget, and points arrive in chunks, so the budget grows until ``ready``).

    The budget is virtual time, which Chromium fast-forwards while it waits: a cold server
    (the first client of a process builds its panel) can still be sending when all budgets are
    spent in a second of real time, so each retry also waits in real time first."""
    for attempt, budget_ms in enumerate((15_000, 40_000, 90_000, 90_000, 90_000)):
        time.sleep(2.0 * attempt)
        subprocess.run(
            [
                CHROMIUM, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader", "--window-size=1280,800",
                f"--virtual-time-budget={budget_ms}", f"--screenshot={shot}", url,
            ],
            capture_output=True, timeout=240, check=False,
        )  # fmt: skip
        pixels = np.asarray(Image.open(shot).convert("RGB")).astype(np.float64)
        if ready(pixels):
            break
    return pixels


def scene_masks(pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The canvas left of the panel, its brown floor pixels and its red and blue cube pixels."""
    canvas = pixels[:, :900]
    r, g, b = canvas[..., 0], canvas[..., 1], canvas[..., 2]
    floor = (r > g) & (g > b) & (r - b > 40) & (r < 200) & (g > 40)
    cubes = ((r > 180) & (g < 80) & (b < 80)) | ((b > 150) & (r < 80) & (g < 100))
    return canvas, floor, cubes


def scene_drawn(pixels: np.ndarray) -> bool:
    _, floor, cubes = scene_masks(pixels)
    return floor.sum() > 500 and cubes.sum() > 500


def first_frame_shows_the_scene_upright(pixels: np.ndarray) -> None:
    canvas, floor, cubes = scene_masks(pixels)
    # The scene's colours, not only axes: at least 5 % of the canvas is not background.
    assert (np.abs(canvas - 255).max(axis=-1) > 30).mean() > 0.05
    assert floor.sum() > 500 and cubes.sum() > 500
    rows = np.arange(canvas.shape[0])[:, None]
    # Upright: the floor lies below the red and blue cubes in the picture.
    assert (rows * floor).sum() / floor.sum() > (rows * cubes).sum() / cubes.sum()


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (apt install chromium)")
def test_headless_chromium_shows_the_whole_scene_upright_on_open(room, tmp_path):
    # Objects far from the origin: viser's default camera would show the axes and nothing else.
    moved = shifted(room)
    viewer = Think3DViewer(moved, port=free_port(), max_points=20_000)
    try:
        pixels = screenshot(viewer.url, tmp_path / "scene.png", scene_drawn)
    finally:
        viewer.stop()
    assert pixels.std() > 20 and len(np.unique(pixels.reshape(-1, 3), axis=0)) > 1_000
    first_frame_shows_the_scene_upright(pixels)


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (apt install chromium)")
def test_headless_chromium_shows_an_episode_upright_on_open(episode_folder, room, tmp_path):
    inputs = open_view_inputs(room.save(tmp_path / "room.npz"), episode_folder)
    viewer = Think3DViewer(inputs.scene, port=free_port(), images=inputs.images,
                           views=inputs.views, max_points=20_000)  # fmt: skip
    try:
        pixels = screenshot(viewer.url, tmp_path / "episode.png", scene_drawn)
    finally:
        viewer.stop()
    first_frame_shows_the_scene_upright(pixels)


def test_a_trajectorys_cache_key_or_image_never_reaches_outside_its_folder(
    episode_folder, tmp_path, monkeypatch
):
    import json

    from think3d.errors import InvalidInputError

    monkeypatch.setenv("THINK3D_CACHE_DIR", str(tmp_path / "cache"))
    victim = tmp_path / "victim.npz"
    victim.write_bytes(b"keep me")
    secret = tmp_path / "secret.png"
    Image.fromarray(np.full((8, 8, 3), 7, np.uint8)).save(secret)
    path = episode_folder / "trajectory.json"
    document = json.loads(path.read_text())
    document["reconstruction"] = {"key": str(victim)[: -len(".npz")]}  # the cache adds .npz
    for step in document["steps"]:
        if step.get("image"):
            step["image"] = str(secret)
    path.write_text(json.dumps(document))
    with pytest.raises(InvalidInputError, match="not in the reconstruction cache"):
        open_view_inputs(None, episode_folder)
    assert victim.read_bytes() == b"keep me"
    room_file = tmp_path / "room.npz"
    from think3d.synthetic import demo_room

    demo_room(64, 48).save(room_file)
    inputs = open_view_inputs(room_file, episode_folder)
    assert inputs.views and all(view.image is None for view in inputs.views)  # not the secret


def test_an_episodes_spatial_tools_are_drawn_and_the_panel_draws_the_map(room, room_images,
                                                                          tmp_path):  # fmt: skip
    from think3d.agent.toolset import ToolSet
    from think3d.viz.trajectory_page import trajectory_html

    table = {"camera": 1, "box": [400, 400, 600, 700], "label": "table"}
    calls = [
        {"name": "camera_pose", "arguments": {"camera": 3, "relative_to": 1}},
        {"name": "locate", "arguments": table},
        {"name": "top_down_map", "arguments": {}},
    ]
    task = Task.from_images(room_images, "Where?", {"A": "l", "B": "r"}, id="q9")
    with ChatServer([reply("", calls), reply("<answer>A</answer>")]) as server:
        agent = Think3DAgent(make_model(server), tools=ToolSet.parse("spatial").names)
        episode = agent.run(task, SceneSource.fixed(room))
    folder = tmp_path / "episode"
    episode.save(folder)
    page = trajectory_html(folder)
    assert "locate result" in page and "&quot;point&quot;: &quot;P1&quot;" in page
    inputs = open_view_inputs(room.save(tmp_path / "room.npz"), folder)
    assert [r.tool for r in inputs.tool_results] == ["camera_pose", "locate", "top_down_map"]
    viewer = Think3DViewer(inputs.scene, port=free_port(), tool_results=inputs.tool_results)
    try:
        located = episode.steps[2].data
        assert np.allclose(viewer.handles["point 2"].position, located["position_world"])
        line = viewer.handles["pose 1"].points[0]
        assert np.allclose(line, [room.camera(1).t, room.camera(3).t], atol=1e-6)
        assert viewer.handles["map 3"].image.shape == inputs.tool_results[2].image.shape
        assert '"tool": "locate"' in viewer.handles["tool results"].value
        panel = viewer.open_panel()
        drawn = panel.show_map()  # the panel's button: the tool on the scene, P1 marked
        assert drawn.shape == (512, 512, 3)
        assert json.loads(panel.call.value)["name"] == "top_down_map"
    finally:
        viewer.stop()


def test_the_first_frame_is_the_documented_view_with_the_scenes_up(viewer, room):
    from think3d.geometry import gravity_up, make_view
    from think3d.viz.viewer import INITIAL_VIEW, ViewerCamera

    from .conftest import browser_tab

    view = make_view(room, 1, "global", 0.0, 30.0, 512)
    assert (INITIAL_VIEW.mode, INITIAL_VIEW.azimuth, INITIAL_VIEW.elevation) == ("global", 0, 30)
    expected = ViewerCamera.of(view.camera, view.near, room)
    assert np.allclose(viewer.initial.position, view.camera.t)
    assert np.allclose(viewer.server.initial_camera.position, expected.position)
    assert np.allclose(viewer.server.initial_camera.look_at, expected.look_at)
    # Up is the scene's (gravity: -y for these level cameras), so the floor is down.
    assert np.allclose(expected.up, gravity_up(room), atol=0.1)
    with browser_tab(viewer) as panel:
        client = panel.client
        assert np.allclose(client.camera.position, expected.position, atol=1e-6)
        pose = panel.go_to_camera(3, client)  # the 3D view then matches input image 3
        assert np.allclose(client.camera.position, room.camera(3).t, atol=1e-6)
        assert np.allclose(pose.look_at - pose.position, room.camera(3).forward * np.linalg.norm(
            room.center - room.camera(3).t), atol=1e-6)  # fmt: skip
        panel.reset_view(client)
        assert np.allclose(client.camera.position, expected.position, atol=1e-6)


def test_two_tabs_have_their_own_panels(viewer, room):
    from .conftest import browser_tab

    with browser_tab(viewer) as first, browser_tab(viewer) as second:
        assert first.client.client_id != second.client.client_id
        first.azimuth.value = 90
        second.camera.value, second.mode.value = "2", "ego"
        for panel, args in ((first, RenderArgs(1, "global", 90.0, 30.0)),
                            (second, RenderArgs(2, "ego", 0.0, 30.0))):  # fmt: skip
            assert panel.arguments() == args
            expected, _ = render_tool_view(RENDER_VIEW, room, args, 1, 512)
            assert np.array_equal(panel.panel.image, expected.image)
        assert not np.array_equal(first.panel.image, second.panel.image)


def test_view_opens_images_reconstructed_through_the_cache(tmp_path, monkeypatch):
    from think3d.recon import BackendOptions, create_backend
    from think3d.viz.viewer import reconstructed_view_inputs

    from ..recon.tiny_da3 import write_tiny

    monkeypatch.setenv("THINK3D_CACHE_DIR", str(tmp_path / "cache"))
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (60, 80, 3), dtype=np.uint8) for _ in range(3)]
    backend = create_backend(
        BackendOptions(name="da3", weights=write_tiny(tmp_path / "da3.safetensors"))
    )
    stages: list[str] = []
    first = reconstructed_view_inputs(images, backend, progress=stages.append)
    assert first.scene.num_cameras == 3 and stages  # progress reported while it runs
    assert all(np.array_equal(a, b) for a, b in zip(first.images, images, strict=True))
    stages.clear()
    again = reconstructed_view_inputs(images, backend, progress=stages.append)  # the cache
    assert np.array_equal(again.scene.points, first.scene.points)
    # The page serves before the scene exists and says how the reconstruction goes.
    from think3d.viz.viewer import progress_server

    page = progress_server("127.0.0.1", free_port())
    page.update("da3: forward")
    assert page.line.content == "**think3d**: reconstructing the scene: da3: forward ..."
    page.update("done")
    server = page.server
    viewer = Think3DViewer(again.scene, images=again.images, server=server)
    try:
        assert viewer.server is server
        assert np.array_equal(viewer.input_image(2).shape[:2], (60, 80))  # the photo itself
    finally:
        viewer.stop()


def _comparable(document: dict) -> dict:
    """A trajectory without what differs run to run (times, ids, the loopback server's port)."""
    document = json.loads(json.dumps(document))
    document.pop("seconds", None)
    document["model"].pop("id", None)
    document["model"]["settings"].pop("base_url", None)
    document["task"].pop("id", None)
    for step in document["steps"]:
        step.pop("seconds", None)
        step.pop("latency_s", None)
        for call in step.get("tool_calls") or []:
            call.pop("id", None)
        if step.get("call"):
            step["call"].pop("id", None)
    return document


def test_ask_from_the_viewer_shows_each_step_and_saves_what_ask_saves(room, room_images,
                                                                      tmp_path):  # fmt: skip
    from think3d.agent.build import AgentSettings, ask_question

    def script():
        return [
            reply("Let me look from the right.", [{"arguments": {"camera": 2, "mode": "global",
                                                                 "azimuth": 45, "elevation": 30}}]),
            reply("The red cube is on the right. <answer>B</answer>"),
        ]  # fmt: skip

    viewer = Think3DViewer(room, port=free_port(), images=room_images, out=tmp_path / "view")
    try:
        panel = viewer.open_panel()
        with ChatServer(script()) as server:
            viewer.agent_settings = AgentSettings(model=f"openai:scripted@{server.base_url}")
            panel.ask("Where is the red cube?", ["left", "right"]).join(60)
        assert panel.lines[0].startswith("**model**: Let me look from the right.")
        assert "render_view" in panel.lines[0] and panel.lines[1].startswith(
            "*render_view*: Render 1"
        )
        assert panel.lines[-1].startswith("**model**: The red cube is on the right.")
        assert "answer: B" in panel.status.content and panel.seen.visible
        assert "asked 1" in panel.handles  # the render's frustum in the 3D view
        viewed = json.loads((panel.folder / "trajectory.json").read_text())
        # What `think3d ask` saves for the same replies: the same episode.
        with ChatServer(script()) as server:
            settings = AgentSettings(model=f"openai:scripted@{server.base_url}", backend=None)
            asked = ask_question(settings, "Where is the red cube?", ["left", "right"],
                                 images=room_images, scene=room)  # fmt: skip
        asked.save(tmp_path / "ask")
        expected = json.loads((tmp_path / "ask" / "trajectory.json").read_text())
        assert _comparable(viewed) == _comparable(expected)
        # A model that fails: said in the panel, and the viewer goes on serving.
        with ChatServer([error(401)] * 3) as server:
            viewer.agent_settings = AgentSettings(model=f"openai:x@{server.base_url}")
            panel.ask("Where?", ["left", "right"]).join(60)
        assert panel.status.content.startswith("**answer: (none)** (model_error") or (
            "error" in panel.status.content
        )
        panel.azimuth.value = 45  # still serving: the panel renders
        assert panel.arguments().azimuth == 45.0
    finally:
        viewer.stop()
