"""`think3d ask` and `think3d show` end to end, against the loopback model server."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from PIL import Image

from ..chat_server import ChatServer, reply
from ..test_cli import think3d


@pytest.fixture
def inputs(room, room_images, tmp_path: Path):
    paths = []
    for k, image in enumerate(room_images, start=1):
        paths.append(tmp_path / f"view_{k}.png")
        Image.fromarray(image).save(paths[-1])
    scene = room.save(tmp_path / "room.npz")
    return [str(p) for p in paths], scene


def test_ask_with_a_precomputed_scene(inputs, tmp_path: Path, monkeypatch):
    paths, scene = inputs
    script = [
        reply(
            "Look from above.",
            [{"arguments": {"camera": 1, "mode": "global", "azimuth": 0, "elevation": 90}}],
        ),
        reply("The red cube is right of camera 1. <answer>B</answer>"),
    ]
    with ChatServer(script) as server:
        result = think3d(
            "ask",
            *paths,
            "--question",
            "Where is the red cube?",
            "--option",
            "left",
            "--option",
            "right",
            "--model",
            f"openai:scripted@{server.base_url}",
            "--scene",
            str(scene),
            "--out",
            str(tmp_path / "run"),
            cwd=tmp_path,
        )
    assert result.returncode == 0, result.stderr
    assert "answer: B" in result.stdout
    saved = json.loads((tmp_path / "run" / "trajectory.json").read_text())
    assert saved["answer"]["choice"] == "B" and saved["renders"] == 1
    assert saved["task"]["options"] == {"A": "left", "B": "right"}
    assert (tmp_path / "run" / "trajectory.html").is_file()
    assert len(server.requests) == 2


def test_ask_without_a_key_fails_before_any_work(tmp_path: Path, monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    # The images do not even exist: the key check comes first.
    result = think3d(
        "ask",
        "missing_1.png",
        "missing_2.png",
        "--question",
        "q?",
        "--model",
        "openai:gpt-4.1",
        cwd=tmp_path,
    )
    assert result.returncode == 2
    assert "OPENAI_API_KEY" in result.stderr and "--api-key" in result.stderr
    assert "Traceback" not in result.stderr
    gemini = think3d(
        "ask", "x.png", "--question", "q?", "--model", "gemini:gemini-2.5-pro", cwd=tmp_path
    )
    assert gemini.returncode == 2 and "GEMINI_API_KEY" in gemini.stderr


def test_show_writes_a_self_contained_page(inputs, tmp_path: Path):
    paths, scene = inputs
    script = [
        reply("", [{"arguments": {"camera": 2, "mode": "ego", "azimuth": 30, "elevation": 0}}]),
        reply("<answer>A</answer>"),
    ]
    with ChatServer(script) as server:
        think3d(
            "ask",
            *paths,
            "--question",
            "Which way?",
            "--model",
            f"openai:scripted@{server.base_url}",
            "--scene",
            str(scene),
            "--out",
            str(tmp_path / "run"),
            cwd=tmp_path,
        )
    result = think3d("show", str(tmp_path / "run"), "-o", str(tmp_path / "page.html"), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    page = (tmp_path / "page.html").read_text()
    assert page.count("data:image/jpeg;base64,") == 5  # 4 inputs + 1 render, embedded
    assert "Render 1: camera 2, ego, azimuth 30°, elevation 0°" in page
    assert "Image 4 (camera 4)" in page and "Which way?" in page
    assert 'src="images/' not in page  # nothing refers outside the page


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.mark.skipif(CHROMIUM is None, reason="Chromium is not installed (apt install chromium)")
def test_page_renders_in_headless_chromium(inputs, tmp_path: Path):
    paths, scene = inputs
    script = [
        reply(
            "Top-down view please.",
            [{"arguments": {"camera": 1, "mode": "global", "azimuth": 0, "elevation": 90}}],
        ),
        reply("<answer>B</answer>"),
    ]
    with ChatServer(script) as server:
        think3d(
            "ask",
            *paths,
            "--question",
            "Where is the red cube?",
            "--model",
            f"openai:scripted@{server.base_url}",
            "--scene",
            str(scene),
            "--out",
            str(tmp_path / "run"),
            cwd=tmp_path,
        )
    shot = tmp_path / "shot.png"
    subprocess.run(
        [
            CHROMIUM,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={tmp_path / 'profile'}",
            f"--screenshot={shot}",
            "--window-size=1200,2400",
            (tmp_path / "run" / "trajectory.html").as_uri(),
        ],
        check=True,
        capture_output=True,
        timeout=120,
        env={**os.environ, "HOME": str(tmp_path)},
    )
    with Image.open(shot) as image:
        assert image.size == (1200, 2400)
        pixels = image.convert("RGB")
        colors = pixels.getcolors(maxcolors=1 << 20)
    # A real page: text and images, not a blank or error screen.
    assert colors is not None and len(colors) > 500


def test_ask_takes_the_agent_options_eval_takes(inputs, tmp_path: Path):
    """--ablation, --max-images and --max-tokens reach the requests (one option type each,
    shared with eval and serve)."""
    paths, scene = inputs
    calls = [
        {"arguments": {"mode": "global", "azimuth": a, "elevation": 10}}  # row 2: no camera
        for a in (20, 40)
    ]
    script = [reply("", [calls[0]]), reply("", [calls[1]]), reply("<answer>A</answer>")]
    with ChatServer(script) as server:
        result = think3d(
            "ask", *paths, "--question", "Where?", "--option", "left", "--option", "right",
            "--model", f"openai:scripted@{server.base_url}", "--scene", str(scene),
            "--ablation", "table3-row2", "--max-images", "5", "--max-tokens", "77",
            "--out", str(tmp_path / "run"), cwd=tmp_path,
        )  # fmt: skip
    assert result.returncode == 0, result.stderr
    first, last = server.requests[0], server.requests[-1]
    assert first["max_tokens"] == 77
    assert "anchored at camera 1" in first["messages"][0]["content"]  # Table 3 row 2
    images = sum(
        part.get("type") == "image_url"
        for message in last["messages"]
        if isinstance(message.get("content"), list)
        for part in message["content"]
    )
    assert images == 5 and "The image of render 1 was removed" in json.dumps(last)


def test_ask_video_frames_are_called_frames_of_one_video(tmp_path: Path, shared_copy):
    video = shared_copy("video/house.mp4")
    with ChatServer([reply("<answer>A</answer>")]) as server:
        result = think3d(
            "ask", "--video", str(video), "--frames", "3", "--question", "Which came first?",
            "--option", "sofa", "--option", "table", "--policy", "no-tools",
            "--model", f"openai:scripted@{server.base_url}", "--out", str(tmp_path / "run"),
            cwd=tmp_path,
        )  # fmt: skip
    assert result.returncode == 0, result.stderr
    system = server.requests[0]["messages"][0]["content"]
    assert "3 frames of one video, in the order they were recorded" in system


def test_ask_tools_spatial_reaches_the_model_and_the_trajectory(inputs, tmp_path: Path):
    paths, scene = inputs
    calls = [{"name": "camera_pose", "arguments": {"camera": 2}}]
    script = [reply("", calls), reply("<answer>B</answer>")]
    with ChatServer(script) as server:
        result = think3d(
            "ask", *paths, "--question", "Where?", "--option", "left", "--option", "right",
            "--model", f"openai:scripted@{server.base_url}", "--scene", str(scene),
            "--tools", "spatial", "--max-tool-calls", "3", "--out", str(tmp_path / "run"),
            cwd=tmp_path,
        )  # fmt: skip
        wrong = think3d(
            "ask", *paths, "--question", "Where?", "--model",
            f"openai:scripted@{server.base_url}", "--tools", "render_view,zoom", cwd=tmp_path,
        )  # fmt: skip
    assert result.returncode == 0, result.stderr
    names = [tool["function"]["name"] for tool in server.requests[0]["tools"]]
    assert names == ["render_view", "camera_pose", "locate", "measure", "top_down_map"]
    assert "at most 3 calls" in server.requests[0]["messages"][0]["content"]
    saved = json.loads((tmp_path / "run" / "trajectory.json").read_text())
    assert saved["steps"][1]["result"]["camera"] == 2
    assert saved["model"]["settings"]["tools"] == "spatial"
    assert wrong.returncode != 0 and "'render_view,zoom' is not a tool set" in wrong.stderr
    assert "Traceback" not in wrong.stderr and len(server.requests) == 2
