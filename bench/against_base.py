"""The hot paths of this tree against an earlier commit's, measured in the same run.

Run: ``.venv/bin/python bench/against_base.py [--base REV] [--rounds 3]`` (default: this tree
against HEAD, i.e. the uncommitted change). The earlier commit is
checked out into a temporary git worktree; each round times both trees in fresh processes, one
after the other (base, then this tree), so that both see the same machine load. Cases:

* ``render_view``: a global and an ego view of the demo room (about 1M points) at 512 px, the
  median of 15 after a warm-up;
* ``agent turn``: the loop's own time per model turn (validation, render, JPEG, messages; the
  model's time subtracted) over episodes of three renders against a loopback server that
  answers at once.

Prints each side's median over rounds and the ratio this tree / base (1.00: the same).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CASES = {
    "render_view global (ms)": """
from think3d.render import render_view
from think3d.synthetic import demo_room
scene = demo_room(620, 465)
render_view(scene, 2, "global", 30.0, 20.0, 512)
times = []
for _ in range(15):
    started = time.perf_counter()
    render_view(scene, 2, "global", 30.0, 20.0, 512)
    times.append(1000 * (time.perf_counter() - started))
result = statistics.median(times)
""",
    "render_view ego (ms)": """
from think3d.render import render_view
from think3d.synthetic import demo_room
scene = demo_room(620, 465)
render_view(scene, 1, "ego", -30.0, 10.0, 512)
times = []
for _ in range(15):
    started = time.perf_counter()
    render_view(scene, 1, "ego", -30.0, 10.0, 512)
    times.append(1000 * (time.perf_counter() - started))
result = statistics.median(times)
""",
    "agent turn, loop's own (ms)": """
import openai
from tests.chat_server import ChatServer, reply
from think3d.agent import SceneSource, Task, Think3DAgent
from think3d.models.openai_chat import OpenAIChatModel
from think3d.render import RenderOptions, render_points
from think3d.synthetic import demo_room
room = demo_room(620, 465)
images = [render_points(room.points, room.colors, c.resized(320, 240),
                        render_options=RenderOptions(splat=1)).image for c in room.cameras]
task = Task.from_images(images, "Left or right?", {"A": "left", "B": "right"}, id="t")
calls = [{"arguments": {"camera": k, "mode": m, "azimuth": 30 * k, "elevation": 20}}
         for k, m in ((1, "global"), (2, "ego"), (3, "global"))]
per_turn = []
for episode_number in range(6):
    script = [reply("", [c]) for c in calls] + [reply("<answer>B</answer>")]
    with ChatServer(script) as server:
        client = openai.OpenAI(api_key="bench", base_url=server.base_url, max_retries=0)
        agent = Think3DAgent(OpenAIChatModel(client, "instant"))
        started = time.perf_counter()
        episode = agent.run(task, SceneSource.fixed(room))
        total = time.perf_counter() - started
    turns = sum(1 for step in episode.steps if type(step).__name__ == "ModelStep")
    if episode_number:  # the first episode warms up
        per_turn.append(1000 * (total - episode.seconds["model"]) / turns)
result = statistics.median(per_turn)
""",
}

RUNNER = """
import json, statistics, sys, time
sys.path.insert(0, {root!r})
{code}
print(json.dumps(result))
"""


def environment(source: Path, kernels: Path) -> dict[str, str]:
    """A process whose think3d is ``source``'s, one thread, kernels compiled into ``kernels``
    (both trees' warm-ups build there: neither side falls back to the JIT)."""
    return {
        **os.environ,
        "PYTHONPATH": str(source / "src"),
        "NUMBA_CACHE_DIR": str(kernels),
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
        "NUMBA_NUM_THREADS": "1",
    }


def warm_up(source: Path, kernels: Path) -> None:
    subprocess.run(
        [sys.executable, "-m", "think3d", "warmup"],
        env=environment(source, kernels),
        capture_output=True,
        check=True,
        timeout=600,
    )


def measure(source: Path, kernels: Path, code: str) -> float:
    """One case in a fresh process whose think3d is ``source``'s."""
    program = RUNNER.format(root=str(source), code=code)
    done = subprocess.run(
        [sys.executable, "-c", program],
        env=environment(source, kernels),
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    if done.returncode != 0:
        raise SystemExit(f"{source}: the case failed:\n{done.stderr[-2000:]}")
    return float(json.loads(done.stdout.strip().splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--base", default="HEAD", help="The commit to compare with (default: HEAD, the last one)."
    )
    parser.add_argument("--rounds", type=int, default=3)
    arguments = parser.parse_args()
    with tempfile.TemporaryDirectory() as temporary:
        base = Path(temporary) / "base"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base), arguments.base],
            check=True,
            capture_output=True,
        )
        kernels = Path(temporary) / "kernels"
        try:
            for source in (base, ROOT):
                warm_up(source, kernels)
            print(f"this tree ({ROOT}) against {arguments.base}, {arguments.rounds} rounds")
            for name, code in CASES.items():
                times: dict[str, list[float]] = {"base": [], "head": []}
                for _ in range(arguments.rounds):
                    times["base"].append(measure(base, kernels, code))
                    times["head"].append(measure(ROOT, kernels, code))
                old, new = (statistics.median(times[k]) for k in ("base", "head"))
                spread = max(times["base"]) - min(times["base"])
                print(
                    f"{name:30s} base {old:7.2f}  head {new:7.2f}  head/base {new / old:5.2f}"
                    f"  (base's own spread {spread:.2f})"
                )
        finally:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                check=False,
                capture_output=True,
            )


if __name__ == "__main__":
    main()
