"""The agent loop's own overhead per turn, against a model server that answers instantly.

Run: ``.venv/bin/python bench/agent_overhead.py``. A loopback Chat Completions server replies
at once with scripted tool calls; the scene (about 1M points) is already loaded, as it is when
the reconstruction is cached. Per model turn we report the total wall time, the time spent
inside the model client (HTTP round trip on loopback, JSON), and what the loop adds on top:
validation, rendering, JPEG encoding and message building. Budget: < 100 ms per turn. The
baseline, measured in the same run, is a bare client request with the same messages.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import openai  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.chat_server import ChatServer, reply  # noqa: E402

from think3d.agent import SceneSource, Task, Think3DAgent  # noqa: E402
from think3d.agent.protocols import build_messages  # noqa: E402
from think3d.models.openai_chat import OpenAIChatModel  # noqa: E402
from think3d.render import RenderOptions, render_points  # noqa: E402
from think3d.synthetic import demo_room  # noqa: E402


def main(episodes: int = 5) -> None:
    room = demo_room(620, 465)  # about 1M points
    images = [
        render_points(
            room.points,
            room.colors,
            camera.resized(640, 480),
            render_options=RenderOptions(splat=1),
        ).image
        for camera in room.cameras
    ]
    task = Task.from_images(
        images, "Where is the red cube relative to camera 1?", {"A": "left", "B": "right"}
    )
    calls = [
        {"arguments": {"camera": k, "mode": mode, "azimuth": 30 * k, "elevation": 20}}
        for k, mode in ((1, "global"), (2, "ego"), (3, "global"))
    ]
    per_turn, model_time = [], []
    for _ in range(episodes):
        script = [reply("", [c]) for c in calls] + [reply("<answer>B</answer>")]
        with ChatServer(script) as server:
            client = openai.OpenAI(api_key="bench", base_url=server.base_url, max_retries=0)
            agent = Think3DAgent(OpenAIChatModel(client, "instant"))
            source = SceneSource.fixed(room)
            source.get()  # the cached scene is loaded before the episode
            started = time.perf_counter()
            episode = agent.run(task, source)
            total = time.perf_counter() - started
        turns = sum(1 for s in episode.steps if type(s).__name__ == "ModelStep")
        per_turn.append(total / turns)
        model_time.append(episode.seconds["model"] / turns)
        messages = build_messages(episode, "native")
    with ChatServer([reply("<answer>B</answer>") for _ in range(5)]) as server:
        client = openai.OpenAI(api_key="bench", base_url=server.base_url, max_retries=0)
        model = OpenAIChatModel(client, "instant")
        model.generate(messages, None)
        bare = []
        for _ in range(4):
            started = time.perf_counter()
            model.generate(messages, None)
            bare.append(time.perf_counter() - started)
    turn, inside = statistics.median(per_turn), statistics.median(model_time)
    print(
        f"scene: {room.num_points:,} points; {len(calls)} renders + 1 answer per episode; "
        f"median of {episodes} episodes"
    )
    print(f"wall time per turn:                 {turn * 1000:7.1f} ms")
    print(
        f"  inside the model client:          {inside * 1000:7.1f} ms "
        f"(bare request with the final messages: {statistics.median(bare) * 1000:.1f} ms)"
    )
    print(
        f"  loop overhead (validate, render, encode, build): {(turn - inside) * 1000:7.1f} ms"
        f"  (budget 100 ms: {100 / max((turn - inside) * 1000, 1e-9):.0f}x under)"
    )


if __name__ == "__main__":
    main()
